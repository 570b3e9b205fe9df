"""pmx.retarget: placo IK of human motion onto the G1 (synthetic known retargets, ground, limits, CMU)."""

from __future__ import annotations

import numpy as np
import pytest

from pmx import rotations
from pmx.body import kinematics as body_fk
from pmx.body import skeleton
from pmx.body.smpl_tree import NUM_BODY_JOINTS, SMPL_TO_ZUP
from pmx.data.contacts import foot_contact_from_joints
from pmx.data.human import HumanMotion
from pmx.motion import build, kinematics
from pmx.motion import synthetic as motion_synthetic
from pmx.retarget import ground, ik, quality, synthetic, targets
from pmx.retarget.config import RetargetConfig, TaskSpec
from pmx.retarget.pipeline import retarget
from pmx.g1 import constants as g1

UNIT = RetargetConfig(scale_mode="fixed", scale={"legs": 1.0, "spine": 1.0, "arms": 1.0})


@pytest.fixture(scope="module")
def robot():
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
    assert rep["contact_float_mean_m"] < 2e-4 and rep["contact_float_max_m"] < 3e-3   # no floating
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


def test_cmu_clip(robot, real_data):
    path = real_data("01_01.bvh.gz")
    from pmx.data import load

    human = load.load_human(path, format="bvh")
    from pmx.retarget.__main__ import slice_human

    human = slice_human(human, *CMU_SLICE_S)
    motion, rep = retarget(human, RetargetConfig(), robot=robot)
    assert rep["max_penetration_m"] < 3e-3
    assert rep["contact_float_mean_m"] < 1e-3        # planted feet on the floor (was 3 mm)
    assert rep["foot_sliding_mps"] < 0.02            # 2 cm/s mean during contact
    # The BVH foot's rest tilt is removed, and some contact frames pivot about the toes / heel.
    meta = motion.metadata["retarget"]
    assert all(abs(b) > 0.1 for b in meta["foot_pitch_bias_rad"]), meta["foot_pitch_bias_rad"]
    assert sum(meta["contact_mode_fraction"]["heel off"]) > 0.01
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


def _yaw_pitch(yaw, pitch):
    yaw, pitch = np.broadcast_arrays(np.asarray(yaw, float), np.asarray(pitch, float))
    z = np.zeros_like(yaw)
    return rotations.axis_angle_to_mat(np.stack([z, z, yaw], -1)) @ \
        rotations.axis_angle_to_mat(np.stack([z, pitch, z], -1))


@pytest.mark.parametrize("mode", [ground.TOE, ground.HEEL])
def test_planted_foot_pivots_about_the_contact_edge(mode):
    """Heel off (toe-only label) pitches the foot toes-down about the toe spheres, toes up (heel-only
    label) about the heel spheres; the pivot spheres stay put on the floor, flat frames stay flat."""
    T, yaw = 24, 0.4
    sign = 1.0 if mode == ground.TOE else -1.0
    pitch = np.where(np.arange(T) < 12, 0.0, sign * np.linspace(0.0, 0.6, T))
    rot = np.stack([_yaw_pitch(yaw, pitch), _yaw_pitch(0.0, np.zeros(T))], axis=1)      # (T, 2, 3, 3)
    pivot = ground.TOE_PIVOT if mode == ground.TOE else ground.HEEL_PIVOT
    # Targets of a human foot pivoting about that sphere (plus 5 mm noise in the ankle position).
    anchor = np.array([0.3, -0.2, ground.ANKLE_HEIGHT_FLAT]) + _yaw_pitch(yaw, 0.0) @ pivot
    pos = np.stack([anchor - rot[:, 0] @ pivot, np.tile([0.0, 0.3, 0.2], (T, 1))], axis=1)
    pos += np.random.default_rng(0).normal(scale=0.005, size=pos.shape)
    c = np.zeros((T, 2), bool)
    c[:, 0] = True
    modes = np.where(c, ground.FLAT, ground.SWING)
    modes[12:, 0] = mode
    p, r, _ = ground.plan_feet(pos, rot, c, blend_frames=3, modes=modes, ease_frames=3)
    got = ground.foot_pitch(r[:, 0])
    assert np.all(sign * got >= -1e-12) and sign * got[-1] > 0.5
    np.testing.assert_allclose(got[:10], 0.0, atol=1e-12)
    np.testing.assert_allclose(np.abs(got[-5:]), np.abs(pitch[-5:]), atol=0.05)   # follows the human
    edge = np.einsum("tij,kj->tki", r[:, 0], pivot + np.array([[0, y, 0] for y in (-0.025, 0.025)])) \
        + p[:, 0, None]
    np.testing.assert_allclose(edge, edge[:1].repeat(T, 0), atol=1e-12)             # pivot is still
    np.testing.assert_allclose(edge[..., 2], g1.SOLE_RADIUS, atol=1e-12)            # on the floor
    np.testing.assert_allclose(edge[0, :, :2].mean(0), anchor[:2], atol=0.005)     # where the human's is
    assert ground.sole_points(p[:, 0], r[:, 0])[..., 2].min() >= -1e-12
    assert ground.sole_points(p[-1, 0], r[-1, 0])[..., 2].max() > 0.05             # other edge lifted


def test_contact_modes_and_level_feet():
    from pmx.body.smpl_tree import JOINT_INDEX

    T = 6
    contact = np.zeros((T, 24), bool)
    contact[0:2, JOINT_INDEX["left_ankle"]] = True        # heel strike: toes up
    contact[1:5, JOINT_INDEX["left_foot"]] = True          # then flat, then heel off
    contact[2:4, JOINT_INDEX["left_ankle"]] = True
    contact[3, JOINT_INDEX["right_foot"]] = True
    fc = foot_contact_from_joints(contact)
    modes = ground.contact_modes(contact, fc)
    np.testing.assert_array_equal(modes[:, 0], [ground.HEEL, ground.FLAT, ground.FLAT, ground.FLAT,
                                                ground.TOE, ground.SWING])
    np.testing.assert_array_equal(modes[:, 1], [0, 0, 0, ground.TOE, 0, 0])
    # The human foot tilted by 0.3 rad when flat: the bias is 0.3 and unpitch levels it.
    rot = np.stack([_yaw_pitch(np.linspace(0, 1, T), 0.3 + np.array([0.2, 0, 0, 0, 0.25, 0])),
                    _yaw_pitch(np.zeros(T), np.full(T, -0.1))], axis=1)
    bias = ground.pitch_bias(rot, modes)
    np.testing.assert_allclose(bias, [0.3, 0.0], atol=1e-12)      # right: no flat frame
    level = ground.foot_pitch(ground.unpitch(rot, bias))
    np.testing.assert_allclose(level[:, 0], [0.2, 0, 0, 0, 0.25, 0], atol=1e-12)
    np.testing.assert_allclose(ground._heading(ground.unpitch(rot, bias)), ground._heading(rot), atol=1e-12)
    with pytest.raises(ValueError, match="disagree"):
        ground.plan_feet(np.zeros((T, 2, 3)), rot, fc, 2, modes=np.zeros((T, 2), int))


def test_ground_correction_puts_planted_feet_on_the_floor():
    # Lowest sole point of [left, right] per frame (m) and the contacts.
    b = np.array([[0.004, 0.10], [0.002, 0.003], [0.08, 0.006], [0.09, 0.05], [0.07, -0.001],
                  [-0.004, 0.01]])
    c = np.array([[1, 0], [1, 1], [0, 1], [0, 0], [0, 1], [1, 0]], bool)
    dz = ground.ground_correction(b, c)
    # contact frames: lower planted foot to 0; frame 3 (flight) halfway between frames 2 and 4.
    np.testing.assert_allclose(dz, [-0.004, -0.002, -0.006, -0.0025, 0.001, 0.004])
    # a swing foot that would go below the floor lifts the frame instead
    b2 = b.copy()
    b2[1, 0], b2[1, 1] = 0.01, -0.002
    c2 = c.copy()
    c2[1, 1] = False
    assert ground.ground_correction(b2, c2)[1] == pytest.approx(0.002)
    np.testing.assert_allclose(ground.ground_correction(b, np.zeros_like(c)), 0.004)   # no contact
    rp, shift = ground.place_on_ground(np.array([[1.0, 2.0, 0.7]] * 6), b, c)
    np.testing.assert_allclose(rp[:, 2], 0.7 + dz)
    np.testing.assert_allclose(rp[:, :2], 0.0)
    with pytest.raises(ValueError, match="must both be"):
        ground.ground_correction(b, c[:, :1])


def test_video_plot_and_cli(robot, tmp_path, monkeypatch):
    """--video (human beside the G1, same framing) and --plot on a tiny clip; camera consistency."""
    from pmx.data import render
    from pmx.data.load import save_human
    from pmx.retarget import __main__ as cli
    from pmx.retarget import video

    rp, rq, q = _known_trajectory(robot, T=6)
    fc = np.ones((6, 2), bool)
    human, _ = synthetic.human_from_robot(robot, rp, rq, q, 50.0, foot_contact=fc)
    # The human side's pinhole is the robot side's free camera: the look-at point is the image centre.
    cam = video.follow_camera(human.joints[:, 0], 0.3, 50.0)
    track = video.camera_track(cam, 6, 64, 48)
    uv, z = render.project(cam.lookat[None, :6].transpose(1, 0, 2), track)
    np.testing.assert_allclose(uv[:, 0], [[32.0, 24.0]] * 6, atol=1e-9)
    np.testing.assert_allclose(z[:, 0], cam.distance, atol=1e-9)
    motion, _ = retarget(human, RetargetConfig(), robot=robot)
    frames = video.render_retarget(human, motion, width=64, height=48, stride=3)
    assert frames.shape == (2, 48, 128, 3) and frames.dtype == np.uint8
    assert frames[:, :, :64].std() > 1 and frames[:, :, 64:].std() > 1          # both sides drawn
    with pytest.raises(ValueError, match="pass the human that was retargeted"):
        video.render_retarget(human.replace(**{k: getattr(human, k)[:4] for k in
                              ("global_orient", "body_pose", "transl", "joints", "joint_rot", "contact")}),
                              motion, width=64, height=48)
    # CLI end to end on the same clip (tiny video), plus its argument errors.
    src = save_human(human, tmp_path / "h.npz")
    monkeypatch.setattr(cli, "retarget", lambda h, cfg, progress=None: retarget(h, cfg, robot=robot))
    out = tmp_path / "g1.npz"
    args = [str(src), "--out", str(out), "--plot", str(tmp_path / "p.png"), "--video", str(tmp_path / "v.gif"),
            "--video-size", "64x48", "--video-stride", "3", "--smooth", "0"]
    assert cli.main(args) == 0
    from PIL import Image

    gif = Image.open(tmp_path / "v.gif")
    assert gif.size == (128, 48) and gif.n_frames == 2
    assert Image.open(tmp_path / "p.png").size[0] > 500
    assert cli.main(args[:3] + ["--video", str(tmp_path / "v.avi")]) == 2
    assert cli.main(args[:3] + ["--plot", str(tmp_path / "p.pdf")]) == 2
    with pytest.raises(SystemExit) as exc:   # tyro: "Error parsing --video-size: expected WxH ..."
        cli.main(args[:3] + ["--video", str(tmp_path / "v.gif"), "--video-size", "64"])
    assert exc.value.code == 2
