"""Building full ``Motion``s from root + joint trajectories (resample, FK, velocities, contacts)."""

from __future__ import annotations

import numpy as np

from pmx import finite_diff, resample
from pmx.control_rate import CONTROL_FPS
from pmx.motion import contacts as contacts_lib
from pmx.motion import kinematics
from pmx.motion.format import Motion
from pmx.g1 import constants as g1


def motion_from_trajectory(root_pos, root_quat, joint_pos, fps: float,
                           target_fps: float | None = CONTROL_FPS,
                           pressure_offset=None, foot_contact=None, metadata: dict | None = None,
                           contact_cfg: contacts_lib.ContactConfig = contacts_lib.ContactConfig(),
                           model=None) -> Motion:
    """A full ``Motion`` from a root trajectory and joint angles.

    Args:
      root_pos: (T, 3) pelvis position, world frame, m.
      root_quat: (T, 4) pelvis orientation, w x y z (normalised here).
      joint_pos: (T, 29) joint angles in ``pmx.g1.constants.JOINT_NAMES`` order, rad.
      fps: frame rate of the inputs.
      target_fps: output frame rate (default the 50 Hz control rate); None keeps ``fps``.
      pressure_offset, foot_contact: optional (T,) / (T, 2) reference pressure (e.g. the human
        mat's); resampled by nearest frame. What is missing is derived from the foot geometry.
      metadata: merged into the motion's metadata.
    """
    root_pos = np.asarray(root_pos, dtype=np.float64)
    root_quat = np.asarray(root_quat, dtype=np.float64)
    joint_pos = np.asarray(joint_pos, dtype=np.float64)
    t = joint_pos.shape[0]
    if root_pos.shape != (t, 3) or root_quat.shape != (t, 4) or joint_pos.shape != (t, g1.NUM_JOINTS):
        raise ValueError(f"expected root_pos (T,3), root_quat (T,4), joint_pos (T,{g1.NUM_JOINTS}); got "
                         f"{root_pos.shape}, {root_quat.shape}, {joint_pos.shape}")
    if t < 1:
        raise ValueError("empty trajectory")
    if not fps or fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    meta = dict(metadata or {})
    out_fps = float(fps if target_fps is None else target_fps)
    if out_fps != fps:
        root_pos, root_quat, joint_pos = resample.resample_trajectory(root_pos, root_quat, joint_pos, fps, out_fps)
        if pressure_offset is not None:
            pressure_offset = resample.resample_nearest(pressure_offset, fps, out_fps)
        if foot_contact is not None:
            foot_contact = resample.resample_nearest(foot_contact, fps, out_fps)
        meta["resampled_from_fps"] = float(fps)
    qpos = kinematics.make_qpos(root_pos, root_quat, joint_pos, model)
    kin = kinematics.forward_kinematics(qpos, model)
    contact, offset, contact_meta = contacts_lib.derive_contacts(kin.sole_pos_w, kin.com_w, out_fps,
                                                                 contact_cfg, foot_contact)
    if pressure_offset is None:
        meta.update(contact_meta)
        pressure_offset = offset
    else:
        meta.setdefault("pressure_source", "human")
        if foot_contact is None:
            meta.update({k: v for k, v in contact_meta.items() if k.startswith("contact_")})
    if foot_contact is None:
        foot_contact = contact
    return Motion(
        fps=out_fps, joint_names=g1.JOINT_NAMES, body_names=g1.BODY_NAMES,
        joint_pos=joint_pos, joint_vel=finite_diff.velocity(joint_pos, out_fps),
        body_pos_w=kin.body_pos_w, body_quat_w=kin.body_quat_w,
        body_lin_vel_w=finite_diff.velocity(kin.body_pos_w, out_fps),
        body_ang_vel_w=finite_diff.angular_velocity(kin.body_quat_w, out_fps),
        pressure_offset=pressure_offset, foot_contact=foot_contact, metadata=meta,
    )


def root_trajectory(motion: Motion):
    """(root_pos (T,3), root_quat (T,4), joint_pos (T,29) in JOINT_NAMES order) of a motion."""
    b = motion.body_index(g1.ROOT_BODY)
    order = [motion.joint_names.index(n) for n in g1.JOINT_NAMES]
    return (motion.body_pos_w[:, b].astype(np.float64), motion.body_quat_w[:, b].astype(np.float64),
            motion.joint_pos[:, order].astype(np.float64))


def motion_kinematics(motion: Motion, model=None) -> kinematics.Kinematics:
    """FK of a motion's root + joints on the pmx model (what the simulator will see)."""
    return kinematics.forward_kinematics(kinematics.make_qpos(*root_trajectory(motion), model=model), model)


def resample_motion(motion: Motion, target_fps: float = CONTROL_FPS, model=None) -> Motion:
    """``motion`` at ``target_fps``: root and joints interpolated, FK and velocities recomputed;
    contacts and pressure offset by nearest frame."""
    if float(target_fps) == motion.fps:
        return motion
    return motion_from_trajectory(*root_trajectory(motion), fps=motion.fps, target_fps=target_fps,
                                  pressure_offset=motion.pressure_offset, foot_contact=motion.foot_contact,
                                  metadata=motion.metadata, model=model)
