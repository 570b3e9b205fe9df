"""pmx.retarget: placo IK of human motion onto the G1 (synthetic known retargets, ground, limits, CMU)."""

from __future__ import annotations

import numpy as np
import pytest

from pmx import rotations
from pmx.body import kinematics as body_fk
from pmx.body import skeleton
from pmx.body.smpl_tree import NUM_BODY_JOINTS, SMPL_TO_ZUP
from pmx.data.human import HumanMotion
from pmx.motion import build, kinematics
from pmx.motion import synthetic as motion_synthetic
from pmx.retarget import ground, ik, quality, synthetic, targets
from pmx.retarget.config import RetargetConfig, TaskSpec
from pmx.retarget.pipeline import retarget
from pmx.sim import g1_constants as g1

UNIT = RetargetConfig(scale_mode="fixed", scale={"legs": 1.0, "spine": 1.0, "arms": 1.0})


@pytest.fixture(scope="module")
def robot():
    pytest.importorskip("placo")
    from pmx.retarget.robot import G1Robot

    return G1Robot()


def _known_trajectory(robot, T=60, fps=50.0, seed=0):
    """A smooth G1 trajectory inside the joint limits, root walking forward and turning."""
    t = np.arange(T) / fps
    base = np.asarray([g1.DEFAULT_JOINT_POS[n] for n in g1.JOINT_NAMES])
    rng = np.random.default_rng(seed)
    amp = 0.1 * (robot.upper - robot.lower) / 2
    q = base + amp * np.sin(2 * np.pi * rng.uniform(0.3, 1.0, 29) * t[:, None] + rng.uniform(0, 6.3, 29))
    q = np.clip(q, robot.lower + 0.05, robot.upper - 0.05)
    rp = np.stack([0.3 * t, 0.05 * np.sin(t), 0.75 + 0.02 * np.sin(2 * t)], 1)
    rq = rotations.axis_angle_to_quat(np.stack([0.05 * np.sin(t), 0.1 * np.sin(1.3 * t), 0.4 * t], 1))
    return rp, rq, q


def test_placo_model_matches_mujoco_fk(robot):
    rng = np.random.default_rng(1)
    jp = rng.uniform(robot.lower, robot.upper, size=(4, 29))
    rp = rng.normal(size=(4, 3))
    rq = rotations.quat_normalize(rng.normal(size=(4, 4)))
    poses = robot.trajectory_poses(rp, rq, jp, list(g1.BODY_NAMES))
    kin = kinematics.forward_kinematics(kinematics.make_qpos(rp, rq, jp))
    np.testing.assert_allclose(poses[..., :3, 3], kin.body_pos_w, atol=1e-9)
    np.testing.assert_allclose(poses[..., :3, :3], rotations.quat_to_mat(kin.body_quat_w), atol=1e-9)
    # Round trip of the configuration through placo's x y z w root quaternion.
    robot.set_configuration(rp[0], rq[0], jp[0])
    p, q, j = robot.configuration()
    np.testing.assert_allclose(p, rp[0])
    np.testing.assert_allclose(rotations.quat_canonical(q), rotations.quat_canonical(rq[0]), atol=1e-12)
    np.testing.assert_allclose(j, jp[0])


def test_human_tpose_maps_to_robot_rest(robot):
    """SMPL's T-pose (built-in skeleton, any height) gives rotation targets equal to the robot's rest
    frames, and the rest pose's position targets equal the robot's rest frame positions."""
    rest = skeleton.rest_joints(1.75)
    go = rotations.mat_to_axis_angle(SMPL_TO_ZUP)[None]
    posed = body_fk.forward_kinematics(go, np.zeros((1, NUM_BODY_JOINTS, 3)), np.zeros((1, 3)), rest)
    cal = targets.calibrate(posed.joints, posed.rotations, robot, RetargetConfig(), 1.75)
    pos, rot = targets.frame_targets(posed.joints, posed.rotations, cal)
    np.testing.assert_allclose(rot[0], cal.rest_rot, atol=1e-12)
    robot.set_configuration(np.zeros(3), np.array([1.0, 0, 0, 0]), targets.ROBOT_REST)
    frames = robot.frame_poses([t.robot_frame for t in cal.tasks])[:, :3, 3]
    root = pos[0, 0] - frames[0]                     # pelvis target vs the robot's pelvis at the origin
    np.testing.assert_allclose(pos[0] - root, frames, atol=1e-9)
    # Auto scale: the G1 (about 1.3 m) is smaller than a 1.75 m human in every part.
    assert all(0.4 < s < 0.95 for s in cal.scale.values()), cal.scale


def test_scale_modes(robot):
    human, _ = synthetic.human_from_robot(robot, *_known_trajectory(robot, T=5), 50.0)
    gmr = targets.calibrate(human.joints, human.joint_rot, robot, RetargetConfig(scale_mode="gmr"), 1.62)
    assert gmr.scale == pytest.approx({"legs": 0.9 * 0.9, "spine": 0.9 * 0.9, "arms": 0.8 * 0.9})
    auto = targets.calibrate(human.joints, human.joint_rot, robot, RetargetConfig(), 1.32)
    # A human made from the robot's own links has the robot's proportions.
    assert auto.scale == pytest.approx({"legs": 1.0, "spine": 1.0, "arms": 1.0}, abs=0.01)


def test_known_retarget_is_recovered(robot):
    """G1 FK -> SMPL joints -> targets -> IK gives back the G1 trajectory."""
    rp, rq, q = _known_trajectory(robot)
    human, rest = synthetic.human_from_robot(robot, rp, rq, q, 50.0)
    T = human.num_frames
    for human_rest, tol_max, tol_mean in ((rest, 0.01, 0.002), (None, 0.05, 0.01)):
        cal = targets.calibrate(human.joints, human.joint_rot, robot, UNIT, 1.32, human_rest)
        pos, rot = targets.frame_targets(human.joints, human.joint_rot, cal)
        res = ik.solve_trajectory(robot, UNIT, 50.0, pos, rot, *ik.task_weights(UNIT, T))
        err = np.abs(res.joint_pos - q)
        assert err.max() < tol_max and err.mean() < tol_mean, (err.max(), err.mean())
        got = robot.trajectory_poses(res.root_pos, res.root_quat, res.joint_pos, list(g1.BODY_NAMES))
        want = robot.trajectory_poses(rp, rq, q, list(g1.BODY_NAMES))
        assert np.abs(got[..., :3, 3] - want[..., :3, 3]).max() < 5 * tol_max   # m
        assert res.iterations[1:].max() <= 2 * UNIT.max_iterations      # two passes per frame


def test_pipeline_on_default_motion(robot, tmp_path):
    """Full pipeline on pmx's default G1 motion turned into a human: planted feet stay put, on the
    floor; limits hold; the motion file loads and drives the tracking environment."""
    m = motion_synthetic.default_motion(duration=3.0)
    rp, rq, jp = build.root_trajectory(m)
    human, _ = synthetic.human_from_robot(robot, rp, rq, jp, m.fps, foot_contact=m.foot_contact)
    human = human.replace(pressure_offset=m.pressure_offset.astype(np.float64))
    motion, rep = retarget(human, RetargetConfig(), robot=robot)
    assert rep["max_penetration_m"] < 1e-3
    assert rep["foot_sliding_mps"] < 0.01 and rep["foot_sliding_max_m"] < 2e-3
    assert rep["contact_float_mean_m"] < 3e-3
    assert rep["joint_limit_violations"] == 0 and rep["velocity_limit_violations"] == 0
    np.testing.assert_array_equal(motion.foot_contact, m.foot_contact)      # taken from the human
    np.testing.assert_allclose(motion.pressure_offset, m.pressure_offset, atol=1e-6)
    assert np.abs(motion.joint_pos - jp).mean() < 0.01
    # Ground: lowest sole point at z = 0, clip starts at the origin.
    kin = build.motion_kinematics(motion)
    assert abs(kinematics.sole_bottom_height(kin.sole_pos_w).min()) < 1e-6
    np.testing.assert_allclose(motion.body_pos_w[0, 0, :2], 0.0, atol=1e-6)
    from pmx import motion as motion_lib

    loaded = motion_lib.load(motion.save(tmp_path / "g1.npz"))
    assert loaded.metadata["retarget_quality"]["joint_limit_violations"] == 0
    assert "foot sliding" in quality.format_report(rep)


def test_plan_feet_pins_contact_runs():
    T = 30
    rng = np.random.default_rng(3)
    pos = np.cumsum(rng.normal(scale=0.01, size=(T, 2, 3)), axis=0) + [0.0, 0.0, 0.2]
    rot = rotations.axis_angle_to_mat(rng.normal(scale=0.3, size=(T, 2, 3)))
    c = np.zeros((T, 2), dtype=bool)
    c[5:15, 0] = True
    c[10:25, 1] = True
    p, r, w = ground.plan_feet(pos, rot, c, blend_frames=3)
    np.testing.assert_array_equal(w[c], 1.0)
    assert 0 < w[4, 0] < 1 and w[0, 0] == 0
    for f, (a, b) in ((0, (5, 15)), (1, (10, 25))):
        np.testing.assert_allclose(p[a:b, f], p[a, f][None].repeat(b - a, 0), atol=1e-12)
        np.testing.assert_allclose(p[a:b, f, 2], ground.ANKLE_HEIGHT_FLAT)
        np.testing.assert_allclose(p[a, f, :2], pos[a:b, f, :2].mean(0))
        np.testing.assert_allclose(r[a:b, f, 2], [[0.0, 0.0, 1.0]] * (b - a), atol=1e-12)  # flat
        np.testing.assert_allclose(ground.sole_points(p[a:b, f], r[a:b, f])[..., 2], 0.0, atol=1e-12)
    assert ground.sole_points(p, r)[..., 2].min() >= -1e-12           # nothing below the floor
    # Far from the runs the targets are untouched (unless they dipped below the floor).
    np.testing.assert_allclose(p[0, 0], pos[0, 0])
    assert ground.debounce(c, 12)[:, 0].sum() == 0 and ground.debounce(c, 12)[:, 1].sum() == 15


def test_quality_counts_violations(robot):
    rp, rq, q = _known_trajectory(robot, T=10)
    q = q.copy()
    q[3, 0] = robot.upper[0] + 0.1
    rep = quality.report(rp, rq, q, 50.0, np.zeros((10, 2), bool), robot.lower, robot.upper, 20.0)
    assert rep["joint_limit_violations"] == 1
    assert rep["joint_limit_max_excess_rad"] == pytest.approx(0.1)
    assert rep["velocity_limit_violations"] >= 1


def test_bad_inputs(robot):
    human, _ = synthetic.human_from_robot(robot, *_known_trajectory(robot, T=4), 50.0)
    with pytest.raises(ValueError, match="empty"):
        RetargetConfig(tasks=()).validate()
    with pytest.raises(ValueError, match="not an SMPL joint"):
        RetargetConfig(tasks=(TaskSpec("tail", "pelvis", (1.0, 1.0)),)).validate()
    with pytest.raises(ValueError, match="no frames"):
        targets.calibrate(human.joints, human.joint_rot, robot,
                          RetargetConfig(tasks=(TaskSpec("pelvis", "nose_link", (1.0, 1.0)),)), 1.3)
    with pytest.raises(ValueError, match="exactly one task"):
        retarget(human, RetargetConfig(tasks=(TaskSpec("pelvis", "pelvis", (1.0, 1.0)),)), robot=robot)
    with pytest.raises(ValueError, match="at least 2"):
        retarget(human.replace(**{k: getattr(human, k)[:1] for k in
                                  ("global_orient", "body_pose", "transl", "joints", "joint_rot")}),
                 robot=robot)
    bad = human.joints.copy()
    bad[1, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        retarget(human.replace(joints=bad, source="clip.npz"), robot=robot)
    with pytest.raises(ValueError, match="NaN or inf"):
        cfg = UNIT
        ik.solve_trajectory(robot, cfg, 50.0, np.full((2, len(cfg.tasks), 3), np.nan),
                            np.tile(np.eye(3), (2, len(cfg.tasks), 1, 1)), *ik.task_weights(cfg, 2))


CMU_SLICE_S = (2.0, 4.0)  # 4 s of walking from 2 s in


def test_cmu_clip(robot, shared):
    path = shared("cmu/01_01.bvh")
    load = pytest.importorskip("pmx.data.load")
    human = load.load_human(path, format="bvh")
    from pmx.retarget.__main__ import slice_human

    human = slice_human(human, *CMU_SLICE_S)
    motion, rep = retarget(human, RetargetConfig(), robot=robot)
    assert rep["max_penetration_m"] < 3e-3
    assert rep["foot_sliding_mps"] < 0.02            # 2 cm/s mean during contact
    assert rep["joint_limit_violations"] == 0
    assert rep["velocity_limit_violations"] == 0
    assert motion.fps == 50.0 and motion.num_frames >= int(CMU_SLICE_S[1] * 50) - 2
    from pmx import motion as motion_lib
    from pmx.sim import config
    from pmx.sim.tracking_env import TrackingEnv

    loaded = motion_lib.load(motion.save(_tmp(path)))
    TrackingEnv(loaded, config.default())             # constructs (no jit step)


def _tmp(path):
    import tempfile
    from pathlib import Path

    return Path(tempfile.mkdtemp()) / (Path(path).stem + "_g1.npz")


def test_synthetic_human_is_consistent(robot):
    human, rest = synthetic.human_from_robot(robot, *_known_trajectory(robot, T=6), 50.0)
    assert isinstance(human, HumanMotion)
    # Rest skeleton recovered from the clip matches the robot's rest where bones are rigid.
    est = targets.human_rest_skeleton(human.joints, human.joint_rot)
    for name in ("left_knee", "left_ankle", "left_elbow", "right_wrist"):
        from pmx.body.smpl_tree import JOINT_INDEX

        i = JOINT_INDEX[name]
        assert np.linalg.norm(est[i] - rest[i]) < 0.03, name


def test_package_names_do_not_shadow_modules():
    """``pmx.retarget.retarget`` is the function; the pipeline module has its own name."""
    import importlib

    import pmx.retarget as pkg

    mod = importlib.import_module("pmx.retarget.pipeline")
    assert callable(pkg.retarget) and pkg.retarget is mod.retarget
    assert all(not callable(getattr(pkg, n, None)) or n not in
               {p.stem for p in __import__("pathlib").Path(pkg.__file__).parent.glob("*.py")}
               for n in pkg.__all__)
