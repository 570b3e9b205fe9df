"""Resampling sampled trajectories to another frame rate (pure numpy; the human and the robot side
share it: ``pmx.data.resample``, ``pmx.motion.build``; imports no pmx stage).

Frame ``i`` of a clip at ``fps`` is at ``t = i / fps``. The resampled clip keeps every target time
``j / target_fps`` that lies within the source duration ``(T - 1) / fps`` (so its last frame never
extrapolates). Positions and joint angles are interpolated linearly, rotations with
``pmx.rotations.quat_slerp``, and discrete signals (contacts, the pressure offset, which jumps to 2
in flight) take the nearest source frame so no value between regimes is invented.
"""

from __future__ import annotations

import numpy as np

from pmx import rotations
from pmx.control_rate import CONTROL_FPS  # the 50 Hz control rate, the default target_fps
_TIME_TOL = 1e-9


def frame_times(num_frames: int, fps: float) -> np.ndarray:
    return np.arange(num_frames, dtype=np.float64) / fps


def target_frame_count(num_frames: int, fps: float, target_fps: float) -> int:
    """Number of frames at ``target_fps`` whose times lie within the source duration."""
    if fps <= 0 or target_fps <= 0:
        raise ValueError(f"frame rates must be positive, got {fps} and {target_fps}")
    duration = (num_frames - 1) / fps
    return int(np.floor(duration * target_fps + _TIME_TOL)) + 1


def _bracket(num_frames: int, fps: float, target_fps: float):
    """Source indices ``i0, i1`` and weights ``a`` in [0, 1] with ``t = (1-a) t[i0] + a t[i1]``."""
    n = target_frame_count(num_frames, fps, target_fps)
    x = frame_times(n, target_fps) * fps  # fractional source index
    i0 = np.clip(np.floor(x + _TIME_TOL).astype(int), 0, num_frames - 1)
    i1 = np.minimum(i0 + 1, num_frames - 1)
    a = np.clip(x - i0, 0.0, 1.0)
    a[i0 == i1] = 0.0
    return i0, i1, a


def resample_linear(x, fps: float, target_fps: float) -> np.ndarray:
    """Linear interpolation along axis 0 of ``x`` (T, ...)."""
    x = np.asarray(x, dtype=np.float64)
    i0, i1, a = _bracket(x.shape[0], fps, target_fps)
    a = a.reshape((-1,) + (1,) * (x.ndim - 1))
    return (1.0 - a) * x[i0] + a * x[i1]


def resample_slerp(quat, fps: float, target_fps: float) -> np.ndarray:
    """Spherical interpolation along axis 0 of unit quaternions ``quat`` (T, ..., 4, w first)."""
    q = np.asarray(quat, dtype=np.float64)
    i0, i1, a = _bracket(q.shape[0], fps, target_fps)
    a = a.reshape((-1,) + (1,) * (q.ndim - 1))
    return rotations.quat_slerp(q[i0], q[i1], np.broadcast_to(a, q[i0].shape[:-1] + (1,)))


def resample_nearest(x, fps: float, target_fps: float) -> np.ndarray:
    """Nearest source frame (ties go to the later frame) along axis 0; keeps the dtype."""
    x = np.asarray(x)
    n = target_frame_count(x.shape[0], fps, target_fps)
    idx = np.floor(frame_times(n, target_fps) * fps + 0.5 + _TIME_TOL).astype(int)
    return x[np.clip(idx, 0, x.shape[0] - 1)]


def resample_trajectory(root_pos, root_quat, joint_pos, fps: float, target_fps: float = CONTROL_FPS):
    """Root position (linear), root quaternion (slerp) and joints (linear) at ``target_fps``."""
    return (resample_linear(root_pos, fps, target_fps), resample_slerp(root_quat, fps, target_fps),
            resample_linear(joint_pos, fps, target_fps))
