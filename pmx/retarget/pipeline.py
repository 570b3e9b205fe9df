"""The retargeting pipeline: ``HumanMotion`` -> G1 ``pmx.motion.Motion`` (+ its quality report).

Steps (each in its own module):

1. resample the human to ``cfg.fps`` (``pmx.data.resample.resample_human``: slerp on rotations);
2. calibrate and build robot-frame targets (``targets``): scaling, rest-pose offsets;
3. feet (``ground``): contact runs from the human's labels (mat or geometry; the robot's geometric
   rule on the targets when the human has none), the clip shifted onto the floor, one still
   footprint per run (flat, or pitching about the toe / heel spheres where the human's heel / toes
   are off the floor), no target corner below z = 0;
4. IK (``ik``): placo, two passes per frame, warm start, joint and velocity limits; planted feet
   get ``cfg.contact_pos_weight`` / ``cfg.contact_rot_weight``;
5. smoothing (``smooth``), then the root moved vertically frame by frame so the planted foot's
   lowest sole point is on z = 0 (``ground.ground_correction``) and the clip starts at x = y = 0
   (``ground.place_on_ground``);
6. ``pmx.motion.build.motion_from_trajectory`` with the human's ``pressure_offset`` and the foot
   contacts of step 3, and the quality report (``quality``) in ``metadata["retarget_quality"]``.
"""

from __future__ import annotations

import time

import numpy as np

from pmx.data.contacts import foot_contact_from_joints
from pmx.data.human import HumanMotion
from pmx.data.resample import resample_human
from pmx.g1 import constants as g1
from pmx.motion import build, kinematics
from pmx.motion.format import Motion
from pmx.retarget import ground, ik, quality, smooth, targets
from pmx.retarget.config import RetargetConfig
from pmx.retarget.robot import G1Robot

BLEND_S = 0.1  # s over which a swing foot's target blends into / out of its planted pose


def _foot_tasks(cfg: RetargetConfig) -> list[int]:
    idx = []
    for foot in g1.FEET:
        ks = [k for k, t in enumerate(cfg.tasks) if t.robot_frame == foot]
        if len(ks) != 1:
            raise ValueError(f"the task table must hold exactly one task on {foot!r} (the foot), found {len(ks)}")
        idx.append(ks[0])
    return idx


def retarget(human: HumanMotion, cfg: RetargetConfig = RetargetConfig(), robot: G1Robot | None = None,
             human_rest=None, progress=None) -> tuple[Motion, dict]:
    """Retarget ``human`` to the G1. Returns ``(motion, report)``; ``report`` is also stored in
    ``motion.metadata["retarget_quality"]``. ``human_rest`` (24, 3) overrides the rest skeleton
    recovered from the clip; ``progress(i, T)`` is called during IK."""
    cfg.validate()
    human.validate()
    where = human.source or "<human motion>"
    if human.num_frames < 2:
        raise ValueError(f"{where}: {human.num_frames} frame(s); retargeting needs at least 2")
    t0 = time.perf_counter()
    fps = float(cfg.fps)
    src_fps = float(human.fps)
    if abs(src_fps - fps) > 1e-9:

        human = resample_human(human, fps)
    robot = robot or G1Robot()
    calib = targets.calibrate(human.joints, human.joint_rot, robot, cfg, human.height, human_rest)
    pos, rot = targets.frame_targets(human.joints, human.joint_rot, calib)
    T = pos.shape[0]
    feet = _foot_tasks(cfg)

    if human.contact is not None and human.contact_source != "none":
        contact_source = human.contact_source
        fc_raw = foot_contact_from_joints(human.contact)
    else:
        contact_source = "robot geometry of the targets"
        fc_raw = ground.contacts_from_targets(pos[:, feet], rot[:, feet], fps)
    fc = ground.debounce(fc_raw, cfg.min_contact_frames)
    if human.contact is not None and human.contact_source != "none" and cfg.foot_pitch_in_contact:
        modes = ground.contact_modes(human.contact, fc)
    else:
        modes = np.where(fc, ground.FLAT, ground.SWING)
    bias = ground.pitch_bias(rot[:, feet], modes) if cfg.level_feet else np.zeros(2)
    rot[:, feet] = ground.unpitch(rot[:, feet], bias)
    dz = ground.ground_shift(pos[:, feet], rot[:, feet], fc)
    pos[..., 2] += dz
    pos[:, feet], rot[:, feet], planting = ground.plan_feet(
        pos[:, feet], rot[:, feet], fc, blend_frames=int(round(BLEND_S * fps)), modes=modes,
        ease_frames=int(round(ground.PITCH_EASE_S * fps)))
    w_pos, w_rot = ik.task_weights(cfg, T)
    for f, k in enumerate(feet):
        a = planting[:, f, None]
        w_pos[:, :, k] = (1 - a) * w_pos[:, :, k] + a * cfg.contact_pos_weight
        w_rot[:, :, k] = (1 - a) * w_rot[:, :, k] + a * cfg.contact_rot_weight
    t_ik = time.perf_counter()
    res = ik.solve_trajectory(robot, cfg, fps, pos, rot, w_pos, w_rot, progress=progress)
    ik_seconds = time.perf_counter() - t_ik

    rp, rq, jp = smooth.smooth_trajectory(res.root_pos, res.root_quat, res.joint_pos, fps,
                                          cfg.smooth_window_s, cfg.smooth_order, robot.lower, robot.upper,
                                          cfg.velocity_limit)
    kin = kinematics.forward_kinematics(kinematics.make_qpos(rp, rq, jp))
    rp, shift = ground.place_on_ground(rp, kinematics.sole_bottom_height(kin.sole_pos_w), fc)

    rep = quality.report(rp, rq, jp, fps, fc, robot.lower, robot.upper, cfg.velocity_limit,
                         cfg.tasks, res.pos_error, res.rot_error)
    rep.update({
        "ik_frames_per_s": float(T / max(ik_seconds, 1e-9)),
        "total_seconds": float(time.perf_counter() - t0),
        "ik_iterations_mean": float(res.iterations.mean()),
    })
    offset = None if human.pressure_offset is None else np.clip(human.pressure_offset, 0.0, 2.0)
    meta = {
        "source": human.source, "source_fps": src_fps, "human_height_m": float(human.height),
        "retarget": {
            "tool": "pmx.retarget (placo)", "scale_mode": cfg.scale_mode,
            "scale": {k: float(v) for k, v in calib.scale.items()},
            "contact_source": contact_source,
            "contact_frames_dropped_by_debounce": int(np.sum(fc_raw & ~fc)),
            "ground_shift_before_ik_m": float(dz),
            "root_shift_after_ik_m": [float(shift[0, 0]), float(shift[0, 1]), float(np.median(shift[:, 2]))],
            "ground_correction_m": {"min": float(shift[:, 2].min()), "max": float(shift[:, 2].max())},
            "contact_mode_fraction": {ground.MODE_NAMES[k]: [float(v) for v in (modes == k).mean(0)]
                                      for k in (ground.FLAT, ground.TOE, ground.HEEL)},
            "foot_pitch_bias_rad": [float(v) for v in bias],
            "velocity_limit_radps": float(cfg.velocity_limit), "smooth_window_s": float(cfg.smooth_window_s),
        },
        "retarget_quality": rep,
    }
    if offset is not None:
        meta["pressure_source"] = f"human ({human.contact_source})"
    motion = build.motion_from_trajectory(rp, rq, jp, fps=fps, target_fps=None, pressure_offset=offset,
                                          foot_contact=fc, metadata=meta)
    return motion, rep
