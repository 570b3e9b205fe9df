"""Temporal smoothing of retargeted trajectories against per-frame IK jitter (zero phase).

A Savitzky-Golay filter (``scipy.signal.savgol_filter``: a local polynomial of ``order`` fitted
over ``window`` frames, applied forwards so it has no lag) runs along time on the joint angles,
the root position and the root quaternion (made sign-continuous first, renormalised after); the
joint limits and the velocity limit are re-applied afterwards. A planted foot is constant over its contact run in the IK
output, so the filter leaves it in place except within half a window of the run's ends; the
quality report measures what is left (``pmx.retarget.quality``).
"""

from __future__ import annotations

import numpy as np
from scipy.signal import savgol_filter

from pmx import rotations


def window_frames(window_s: float, fps: float, order: int) -> int:
    """Odd window length (frames) closest to ``window_s`` seconds, at least ``order + 2``; 0 = off."""
    if window_s <= 0:
        return 0
    n = int(round(window_s * fps))
    n = max(n, order + 2)
    return n + 1 if n % 2 == 0 else n


def savgol(x, window: int, order: int) -> np.ndarray:
    """Zero-phase Savitzky-Golay along axis 0; identity when the clip is shorter than the window."""
    x = np.asarray(x, dtype=np.float64)
    if window <= 0 or x.shape[0] < window:
        return x.copy()
    return savgol_filter(x, window, order, axis=0, mode="interp")


def continuous_quats(q) -> np.ndarray:
    """Flip signs so consecutive quaternions (T, 4) lie in the same hemisphere."""
    q = np.array(q, dtype=np.float64)
    flip = np.sum(q[1:] * q[:-1], axis=-1) < 0
    sign = np.cumprod(np.concatenate([[1.0], np.where(flip, -1.0, 1.0)]))
    return q * sign[:, None]


def limit_velocity(joint_pos, max_speed: float, fps: float) -> np.ndarray:
    """Joint trajectory (T, J) whose frame-to-frame change never exceeds ``max_speed / fps``
    (a forward pass that lets each frame trail the previous one by at most that much)."""
    q = np.array(joint_pos, dtype=np.float64)
    step = float(max_speed) / float(fps)
    dq = np.diff(q, axis=0)
    if q.shape[0] < 2 or np.abs(dq).max() <= step:
        return q
    for i in range(1, q.shape[0]):
        q[i] = q[i - 1] + np.clip(q[i] - q[i - 1], -step, step)
    return q


def smooth_trajectory(root_pos, root_quat, joint_pos, fps: float, window_s: float, order: int,
                      lower, upper, max_speed: float | None = None):
    """Smoothed (root_pos, root_quat, joint_pos); joints then clipped to [lower, upper] and, when
    ``max_speed`` (rad/s) is given, to that speed."""
    n = window_frames(window_s, fps, order)
    rp = savgol(root_pos, n, order)
    rq = rotations.quat_normalize(savgol(continuous_quats(root_quat), n, order))
    jp = np.clip(savgol(joint_pos, n, order), lower, upper)
    if max_speed is not None:
        jp = np.clip(limit_velocity(jp, max_speed, fps), lower, upper)
    return rp, rq, jp
