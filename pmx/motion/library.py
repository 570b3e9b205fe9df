"""Motion libraries: several clips trained and evaluated as one (issue 13).

This file holds only ``clip_sha256`` on the eval branch; the io part writes the full module
(``MotionLibrary``, ``motion_files``, ``load_library``) and its version is the one kept at the merge.
"""

from __future__ import annotations

import hashlib

import numpy as np


def clip_sha256(motion) -> str:
    """Hex SHA-256 of a clip's content: the float32 bytes of ``joint_pos``, ``body_pos_w`` and
    ``body_quat_w`` and its frame rate as text. The same clip loaded twice hashes the same; it
    identifies a clip in checkpoints and bundles."""
    h = hashlib.sha256()
    for name in ("joint_pos", "body_pos_w", "body_quat_w"):
        h.update(np.ascontiguousarray(getattr(motion, name), dtype=np.float32).tobytes())
    h.update(repr(float(motion.fps)).encode())
    return h.hexdigest()
