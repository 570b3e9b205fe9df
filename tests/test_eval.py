"""CPU MuJoCo evaluation of a policy bundle: the rollout, its checks and its agreement with MJX.

The policy used is built by hand: an ELU network whose output is exactly the reference joint
position target (obs ``command`` slice -> action = (q_ref - default) / scale), i.e. open-loop PD
tracking of the reference, so what it does is known without training."""

from __future__ import annotations

import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pmx.eval.reference_bundle import reference_following_bundle as _reference_following_bundle
from pmx.sim import config
from pmx.g1 import constants as g1
from pmx.sim.tracking_env import TrackingEnv


@pytest.fixture(scope="module")
def bundle_and_motion(tmp_path_factory):
    return _reference_following_bundle(tmp_path_factory.mktemp("bundle") / "policy")


@pytest.fixture(scope="module")
def evaluator(bundle_and_motion):
    from pmx.eval.rollout import CpuEvaluator, EvalSettings
    bundle, motion = bundle_and_motion
    return CpuEvaluator(bundle, motion, EvalSettings(trials=2, init_noise=False, obs_noise=False))


def test_bundle_outputs_the_reference_targets(bundle_and_motion, evaluator):
    bundle, _ = bundle_and_motion
    obs = np.zeros(bundle.obs_mean.shape[0], np.float32)
    q_ref = np.linspace(-0.3, 0.3, 29).astype(np.float32)
    obs[:29] = q_ref
    target = evaluator.default + evaluator.scale * bundle.act(obs)
    np.testing.assert_allclose(target, q_ref, atol=1e-5)


def test_reference_following_trial_tracks_the_start_and_reports_metrics(evaluator):
    robot, fell = evaluator.run_trial(0)
    ref = evaluator.reference()
    n = min(10, robot["body_pos_w"].shape[0])   # PD tracking sags ~2 mm per step (no feedback)
    root_err = np.linalg.norm(robot["body_pos_w"][:n, 0] - ref["body_pos_w"][:n, 0], axis=-1)
    assert root_err.max() < 0.03, root_err
    # low-gain joints droop under gravity without feedback (e.g. the elbows ~0.1-0.15 rad)
    assert np.abs(robot["joint_pos"][1:n] - ref["joint_pos"][1:n]).max() < 0.25
    out = evaluator.evaluate(progress=False)
    s = out["summary"]
    # SR and MC of this trial by hand: frames run over the clip's frames; success iff no fall and the
    # root within 0.85 m of the reference's on every frame (both trials are the same)
    n_run, n_ref = robot["body_pos_w"].shape[0], evaluator.num_frames
    assert s["MC"] == n_run / n_ref and (n_run == n_ref) == (not fell)
    dev = np.linalg.norm(robot["body_pos_w"][:, 0] - ref["body_pos_w"][:n_run, 0], axis=-1)
    assert s["SR"] == float(not fell and dev.max() < 0.85)
    # the default motion's contact labels come from the robot reference's foot geometry, not from a
    # human demonstration: FCA is unavailable (the paper's definition), not invented
    assert s["FCA"] is None and s["contact_labels"].startswith("unavailable")
    for k in ("RPE", "RVE", "WMPJPE", "MJAE", "PMPJPE"):
        assert np.isfinite(s[k]) and s[k] >= s[k + "_raw"] - 1e-12
    # deterministic settings: both trials are the same
    a, b = out["trials"]
    assert a["n_completed"] == b["n_completed"] and a["RPE_raw"] == pytest.approx(b["RPE_raw"])


@pytest.mark.slow
def test_cpu_rollout_agrees_with_mjx(bundle_and_motion, evaluator):
    """The same bundle and initial state in MJX (the training env, float32) and in CPU MuJoCo
    (float64): over the first second -- or until the MJX episode ends, at least 0.8 s -- root
    positions agree within 3 mm and joint angles within 0.01 rad. The reset is jitted too: an eager
    one dispatches MJX op by op, and its state's types make the jitted step compile twice."""
    bundle, motion = bundle_and_motion
    env = TrackingEnv(motion, config.deterministic(config.default()))
    params = env.initial_params()
    step = jax.jit(lambda s, a: env.step(env.mjx_model, s, a, params))
    s = jax.jit(lambda key: env.reset(env.mjx_model, key, params, frame=0))(jax.random.PRNGKey(0))
    mjx_qpos = [np.asarray(s.pipeline_state.qpos)]
    for _ in range(50):
        a = bundle.act(np.asarray(s.obs["state"]))
        s = step(s, jnp.asarray(a))
        if bool(s.done):      # the env resets itself after a termination: compare up to here
            break
        mjx_qpos.append(np.asarray(s.pipeline_state.qpos))
    robot, _ = evaluator.run_trial(0)
    n = min(len(mjx_qpos), robot["qpos"].shape[0])
    assert n >= 40, n
    mjx_qpos, cpu_qpos = np.stack(mjx_qpos)[:n], robot["qpos"][:n]
    assert np.abs(cpu_qpos[:, :3] - mjx_qpos[:, :3]).max() < 3e-3
    assert np.abs(cpu_qpos[:, 7:] - mjx_qpos[:, 7:]).max() < 1e-2


def test_bundle_for_another_robot_is_refused(tmp_path):
    from pmx.eval.rollout import CpuEvaluator
    names = list(g1.JOINT_NAMES)
    names[0] = "hip_joint_of_another_robot"
    bundle, motion = _reference_following_bundle(tmp_path / "policy", names)
    with pytest.raises(ValueError, match="another robot"):
        CpuEvaluator(bundle, motion)


def test_cli_reports_a_missing_bundle(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "pmx.eval", "policy", "--run", str(tmp_path), "--motion", "x.npz"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "policy bundle file missing" in proc.stderr


def test_mocap_subcommand_names_a_missing_package(monkeypatch, capsys):
    """A broken install (a module pmx.eval.mocap imports is missing) keeps ``mocap`` listed and
    fails naming the module instead of dropping the subcommand."""
    import pmx.eval
    from pmx.eval import __main__ as cli
    monkeypatch.delitem(sys.modules, "pmx.eval.mocap", raising=False)
    monkeypatch.delattr(pmx.eval, "mocap", raising=False)
    monkeypatch.setitem(sys.modules, "pmx.body.smpl_tree", None)   # import of it now raises ImportError
    assert cli.main(["mocap", "--pred", "a.npz", "--gt", "b.npz"]) == 2
    err = capsys.readouterr().err
    assert "pmx.eval mocap needs the package 'pmx.body.smpl_tree'" in err


def test_fca_against_geometry_labels_when_asked(bundle_and_motion):
    from pmx.eval.rollout import CpuEvaluator, EvalSettings
    bundle, motion = bundle_and_motion
    ev = CpuEvaluator(bundle, motion, EvalSettings(trials=1, init_noise=False, obs_noise=False, fca_labels="any"))
    out = ev.evaluate(progress=False, keep_trial=0)
    assert out["summary"]["contact_labels"] == "geometry"
    roll = out["rollout"]
    # FCA by hand: the fraction of the trial's frames on which both feet agree with the labels
    labels = np.asarray(motion.foot_contact, bool)[:roll["foot_contact"].shape[0]]
    agree = np.all(np.asarray(roll["foot_contact"], bool) == labels, axis=1)
    assert out["summary"]["FCA"] == pytest.approx(agree.mean(), abs=1e-12) and 0 < agree.sum() < agree.size
    assert roll["qpos"].shape == (roll["body_pos_w"].shape[0], 36)
    np.testing.assert_allclose(roll["qpos"][:, :3], roll["body_pos_w"][:, 0], atol=1e-9)
    # a motion whose labels came from the human side counts for FCA by default
    for src in ("human (mat)", "human (geometry)"):
        human = motion.replace(metadata=dict(motion.metadata, pressure_source=src))
        ev = CpuEvaluator(bundle, human, EvalSettings(trials=1))
        assert ev.fca_available and ev.label_source == src


def test_video_of_a_trial_is_written(bundle_and_motion, evaluator, tmp_path):
    from PIL import Image

    from pmx.eval.video import render_frames, write_video
    robot, _ = evaluator.run_trial(0)
    frames = render_frames(robot["qpos"][:3], evaluator.reference_qpos()[:3], width=64, height=48)
    assert frames.shape == (3, 48, 128, 3) and frames.dtype == np.uint8
    assert frames.std() > 1.0   # something was drawn
    path = write_video(frames, tmp_path / "trial.gif", fps=50.0)
    with Image.open(path) as img:
        assert img.n_frames == 3 and img.size == (128, 48)
    with pytest.raises(ValueError, match="mp4 or .gif"):
        write_video(frames, tmp_path / "trial.avi", fps=50.0)


def test_free_camera_pose_matches_mujoco_and_renders():
    """``FreeCamera.pose`` (OpenCV axes) is where MuJoCo puts its free camera; ``render_frames``
    takes it (and by default frames each side with its own following camera, test_video_framing.py)."""
    import mujoco

    from pmx.eval.video import FreeCamera, render_frames
    from pmx.motion import kinematics as mkin
    from pmx.g1 import constants as g1c
    from pmx.g1 import scene as g1_scene

    cam = FreeCamera(np.array([[0.3, -0.2, 0.7], [0.5, 0.1, 0.7]]), distance=2.5, azimuth_deg=130.0,
                     elevation_deg=-20.0, fovy_deg=50.0)
    model = g1_scene.load_model("render")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    scene, opt = mujoco.MjvScene(model, maxgeom=2000), mujoco.MjvOption()
    pert = mujoco.MjvPerturb()
    for t in (0, 1):
        mujoco.mjv_updateScene(model, data, opt, pert, cam.mjv_camera(t), mujoco.mjtCatBit.mjCAT_ALL, scene)
        pos, R = cam.pose(t)
        gl = mujoco.mjv_averageCamera(scene.camera[0], scene.camera[1])   # mono: between the eyes
        np.testing.assert_allclose(gl.pos, pos, atol=1e-5)
        np.testing.assert_allclose(gl.forward, R[2], atol=1e-5)
        np.testing.assert_allclose(gl.up, -R[1], atol=1e-5)
        np.testing.assert_allclose(R @ (cam.lookat[t] - pos), [0, 0, 2.5], atol=1e-9)   # on the axis
    q = mkin.make_qpos(np.array([[0.0, 0.0, 0.79]] * 2), np.array([[1.0, 0, 0, 0]] * 2),
                       np.array([[g1c.DEFAULT_JOINT_POS[n] for n in g1c.JOINT_NAMES]] * 2))
    near = render_frames(q, width=64, height=48, camera=FreeCamera(np.array([0.0, 0, 0.7]), distance=2.0))
    away = render_frames(q, width=64, height=48, camera=FreeCamera(np.array([0.0, 5.0, 0.7]), distance=2.0,
                                                                    azimuth_deg=90.0))
    default = render_frames(q[:1], width=64, height=48)
    assert near.shape == (2, 48, 64, 3) and default.shape == (1, 48, 64, 3)
    assert np.abs(near[0].astype(int) - away[0].astype(int)).sum() > 0
    with pytest.raises(KeyError):
        render_frames(q[:1], width=64, height=48, camera="no_such_camera")


def test_view_reads_the_pelvis_imu_as_training_does(evaluator):
    """The evaluator's robot view is ``pmx.sim.quantities.robot_view`` of the MuJoCo state: base
    velocities are the pelvis IMU site's (velocimeter and gyro, site frame), by hand from the free
    joint's velocities, not the pelvis origin's; the same function on jax arrays gives the same view."""
    import jax.numpy as jnp
    import mujoco

    from pmx.sim.quantities import robot_view, sim_state_from_mujoco
    m, d = evaluator.model, evaluator.data
    qpos, qvel = evaluator._init(jax.random.PRNGKey(3))
    mujoco.mj_resetData(m, d)
    d.qpos[:], d.qvel[:] = np.asarray(qpos), np.asarray(qvel)
    d.qvel[3:6] = [0.4, -0.3, 0.5]   # a clear body rate, so that site and origin velocities differ
    mujoco.mj_forward(m, d)
    view = evaluator._view()
    site = m.site(g1.IMU_SITE).id
    r_pelvis, r_site = d.xmat[1].reshape(3, 3), d.site_xmat[site].reshape(3, 3)
    omega_w = r_pelvis @ d.qvel[3:6]
    v_site_w = d.qvel[:3] + np.cross(omega_w, d.site_xpos[site] - d.xpos[1])
    np.testing.assert_allclose(view.base_lin_vel_b, r_site.T @ v_site_w, atol=1e-9)
    np.testing.assert_allclose(view.base_ang_vel_b, r_site.T @ omega_w, atol=1e-9)
    assert np.abs(view.base_lin_vel_b - r_pelvis.T @ d.qvel[:3]).max() > 0.02   # not the origin's
    np.testing.assert_allclose(view.joint_pos, d.qpos[7:]) and np.testing.assert_allclose(view.body_pos_w, d.xpos[1:])
    state = sim_state_from_mujoco(m, d)
    jview = robot_view(jax.tree_util.tree_map(jnp.asarray, state), evaluator.idx, 1.0)
    for name in ("body_pos_w", "body_lin_vel_w", "body_ang_vel_w", "base_lin_vel_b", "foot_force"):
        assert isinstance(getattr(jview, name), jax.Array)
        np.testing.assert_allclose(np.asarray(getattr(jview, name)), getattr(view, name), rtol=1e-5, atol=1e-4)
