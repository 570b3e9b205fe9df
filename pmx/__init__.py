"""pmx: PressMimic in JAX/MJX (FRAPPE++, placo retargeting, PSP training, CPU MuJoCo evaluation)."""

import os as _os
import sys as _sys

# Offscreen rendering (videos, synthetic RGB) on a headless Linux machine: MuJoCo picks its OpenGL
# backend from MUJOCO_GL when it is first imported; without a display, EGL (Mesa's software driver
# where there is no GPU) is the one that works. An explicit MUJOCO_GL is left alone.
if _sys.platform.startswith("linux") and not _os.environ.get("DISPLAY"):
    _os.environ.setdefault("MUJOCO_GL", "egl")

# mujoco-mjx prints "Failed to import warp: No module named 'warp'" (and the same for mujoco_warp)
# on every import when the optional Warp backend is absent, which only --impl warp needs (pmx/warp_notice.py).
from pmx import warp_notice as _warp_notice  # noqa: E402

_warp_notice.install()
