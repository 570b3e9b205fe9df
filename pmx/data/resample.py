"""Resampling a ``HumanMotion`` to another frame rate, rotation-correctly.

Joint rotations (``global_orient``, ``body_pose``) are slerped as quaternions, ``transl`` and the
continuous signals (``foot_load``, ``pressure`` maps) are interpolated linearly, and discrete ones
(``contact``, ``pressure_offset``, which jumps to k = 2 in flight) take the nearest source frame. The
time grid is ``pmx.resample``'s: target frames ``j / fps`` within the source duration. Joints
and world rotations are recomputed by forward kinematics with the motion's own skeleton (recovered
from its joints by ``kinematics.rest_from_posed``) or a given ``body_model``.
"""

from __future__ import annotations

import numpy as np

from pmx import resample as rs, rotations
from pmx.body import kinematics
from pmx.data.human import HumanMotion


def resample_human(motion: HumanMotion, fps: float, body_model=None) -> HumanMotion:
    """``motion`` at ``fps`` frames per second (a copy when the rate already matches)."""
    src = float(motion.fps)
    where = motion.source or "<human motion>"
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"{where}: target frame rate must be positive, got {fps!r}")
    if abs(src - float(fps)) < 1e-9:
        return motion.replace(metadata=dict(motion.metadata))
    if motion.num_frames < 2:
        raise ValueError(f"{where}: cannot resample a motion of {motion.num_frames} frame(s)")
    aa = np.concatenate([motion.global_orient[:, None], motion.body_pose], axis=1)   # (T, 24, 3)
    q = rotations.axis_angle_to_quat(np.asarray(aa, dtype=np.float64))
    q_new = rs.resample_slerp(q, src, fps)
    aa_new = rotations.quat_to_axis_angle(q_new)
    transl = rs.resample_linear(motion.transl, src, fps)
    if body_model is None:
        rest = kinematics.rest_from_posed(motion.joints, motion.joint_rot, motion.transl)
        posed = kinematics.forward_kinematics(aa_new[:, 0], aa_new[:, 1:], transl, rest)
    else:
        posed = body_model.forward(aa_new[:, 0], aa_new[:, 1:], transl, motion.betas)

    def opt(x, how):
        if x is None:
            return None
        return how(np.asarray(x), src, fps)

    meta = dict(motion.metadata)
    meta["resampled_from_fps"] = src
    return motion.replace(
        fps=float(fps), global_orient=aa_new[:, 0], body_pose=aa_new[:, 1:], transl=transl,
        joints=np.asarray(posed.joints), joint_rot=np.asarray(posed.rotations),
        contact=opt(motion.contact, rs.resample_nearest),
        foot_load=opt(motion.foot_load, rs.resample_linear),
        pressure_offset=opt(motion.pressure_offset, rs.resample_nearest),
        pressure=opt(motion.pressure, rs.resample_linear),
        metadata=meta,
    )
