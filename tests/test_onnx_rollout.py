"""``pmx.eval onnx``: the G1 in CPU MuJoCo driven by a BeyondMimic-layout ONNX file alone, as
motion_tracking_controller drives it. Its observation equals the training env's on the same state,
its noise draws are the env's, the controller's alignment is the closed form, the clip rebuilt from
the file is the motion file's, and a committed policy tracks its clip through the file as it does
through the bundle (``pmx.eval policy``) over the same seeded trials."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pmx import rotations as R

RESULTS = Path(__file__).resolve().parents[1] / "experiments" / "results" / "psp_vs_beyondmimic_gpu"
TRIALS = 2   # noisy trials per path: ~5 s each on the CPU


@pytest.fixture(scope="module")
def clip():
    from conftest import data_file
    from pmx.motion import load_motion
    path = data_file("B_HandsUp.csv")
    return path, load_motion(path, fps=60.0, target_fps=50.0)


@pytest.fixture(scope="module")
def onnx_file(tmp_path_factory, clip):
    from pmx.rl.onnx_export import export_onnx
    return export_onnx(RESULTS / "psp", tmp_path_factory.mktemp("onnx") / "psp_beyondmimic.onnx",
                       fmt="beyondmimic", motion=clip[0], input_fps=60.0)


@pytest.fixture(scope="module")
def evaluators(onnx_file, clip):
    from pmx.eval.onnx_rollout import OnnxEvaluator
    from pmx.eval.rollout import CpuEvaluator, EvalSettings
    from pmx.rl.bundle import load_bundle
    settings = EvalSettings(trials=TRIALS, seed=0, fca_labels="any")
    return {"bundle": CpuEvaluator(load_bundle(RESULTS / "psp"), clip[1], settings),
            "controller": OnnxEvaluator(onnx_file, None, settings, align="controller"),
            "none": OnnxEvaluator(onnx_file, clip[1], settings, align="none")}


def test_alignment_is_the_controllers_world_to_init():
    from pmx.eval.onnx_rollout import Alignment
    rng = np.random.default_rng(3)
    ref_p, robot_p = rng.normal(size=3), rng.normal(size=3)
    ref_q, robot_q = R.quat_normalize(rng.normal(size=4)), R.quat_normalize(rng.normal(size=4))
    a = Alignment.of(robot_p, robot_q, ref_p, ref_q)
    np.testing.assert_allclose(a.pos_to_world(ref_p), robot_p, atol=1e-12)     # anchor onto the robot's
    aligned = a.quat_to_world(ref_q)
    yaw = lambda q: np.arctan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))  # noqa: E731
    assert abs(np.angle(np.exp(1j * (yaw(aligned) - yaw(robot_q))))) < 1e-9   # same heading
    np.testing.assert_allclose(R.gravity_in_frame(aligned), R.gravity_in_frame(ref_q), atol=1e-12)  # tilt kept
    np.testing.assert_allclose(a.quat[1:3], 0.0, atol=1e-15)                     # a rotation about z only
    p = rng.normal(size=(5, 3))
    np.testing.assert_allclose(a.pos_to_clip(a.pos_to_world(p)), p, atol=1e-12)


def test_observation_equals_the_training_observation_and_its_noise(evaluators):
    """On one state, the controller-style observation from the file's reference outputs is the
    training env's (``pmx.sim.observations`` on the reference frame) once the graph's index
    reorders it, and the noise drawn from a key is the env's."""
    import mujoco

    from pmx.eval.onnx_rollout import Alignment
    from pmx.rl.onnx_export import beyondmimic_to_pmx_index
    from pmx.sim import observations
    from pmx.sim.commands import frame_at
    ev = evaluators["none"]
    qpos, qvel = ev._init(jax.random.PRNGKey(7))
    d = ev.data
    mujoco.mj_resetData(ev.model, d)
    d.qpos[:], d.qvel[:] = np.asarray(qpos), np.asarray(qvel)
    mujoco.mj_forward(ev.model, d)
    view = ev._view()
    last = np.random.default_rng(1).normal(size=29).astype(np.float32)
    t = 40
    ev.policy.reset(0)
    ev.policy.time_step = t
    ev.policy.forward(np.zeros(160, np.float32))       # reference outputs of step t
    obs_bm = ev.obs_builder(view, ev.policy.ref, Alignment.identity(), last)
    idx = beyondmimic_to_pmx_index(ev.policy_terms)
    default = ev.default   # the file's 3-decimal default pose (the committed one is exactly that)
    ctx = observations.context(view, ev._frame(t), ev.idx, default, last, 0.0, 0.0)
    clean = observations.build(ctx, ev.policy_terms)   # numpy in, numpy out
    assert isinstance(clean, np.ndarray)
    np.testing.assert_allclose(obs_bm[idx], clean, atol=2e-5)
    jctx = observations.context(jax.tree_util.tree_map(jnp.asarray, view), frame_at(ev.ref, t), ev.idx, default,
                                jnp.asarray(last), 0.0, 0.0)   # the env's inputs: jax arrays
    np.testing.assert_allclose(np.asarray(observations.build(jctx, ev.policy_terms)), clean, atol=2e-5)
    key = jax.random.PRNGKey(11)
    noisy = np.asarray(observations.build(jctx, ev.policy_terms, ev.cfg.noise, key))
    noise = np.asarray(observations.noise_vector(key, ev.policy_terms, ev.cfg.noise))
    assert np.abs(noise).max() > 0.1   # the noise is on (pmx.eval policy's default)
    np.testing.assert_allclose(clean + noise, noisy, atol=2e-5)
    # the evaluators' noise rows are these draws, step t from the t-th key of the trial's chain
    table = np.asarray(ev._noise_table(key))
    k = key
    for t in range(3):
        k, sub = jax.random.split(k)
        np.testing.assert_array_equal(table[t], np.asarray(observations.noise_vector(sub, ev.policy_terms, ev.cfg.noise)))


def test_the_clip_rebuilt_from_the_file_is_the_motion_file(evaluators, clip):
    rebuilt = evaluators["controller"].policy.reference_motion()
    motion = clip[1]
    assert rebuilt.num_frames == motion.num_frames
    np.testing.assert_allclose(rebuilt.body_pos_w, motion.body_pos_w, atol=1e-4)
    np.testing.assert_allclose(rebuilt.joint_vel, motion.joint_vel, atol=1e-2)
    assert (rebuilt.foot_contact == motion.foot_contact).mean() > 0.99


@pytest.fixture(scope="module")
def results(evaluators):
    return {k: ev.evaluate(progress=False) for k, ev in evaluators.items()}


def test_onnx_rollout_tracks_the_clip_as_the_bundle_does(results):
    """Same seeded trials: the same successes and completion; per-trial errors within 2 cm (RPE,
    WMPJPE) and 0.01 rad (MJAE) of the bundle path with the controller's alignment (measured on these
    two trials: 3.6 mm, 2.2 mrad), and within 2 mm / 0.002 rad without it, when only the file's
    3-decimal gains and action scales and the float arithmetic differ (measured: below 0.1 mm)."""
    base = results["bundle"]["trials"]
    for mode, tol_m, tol_rad in (("controller", 0.02, 0.01), ("none", 0.002, 0.002)):
        for b, o in zip(base, results[mode]["trials"]):
            assert o["success"] == b["success"] and o["MC"] == b["MC"], mode
            for k in ("RPE", "WMPJPE"):
                assert abs(o[k] - b[k]) < tol_m, (mode, k, o[k], b[k])
            assert abs(o["MJAE"] - b["MJAE"]) < tol_rad, (mode, o["MJAE"], b["MJAE"])
    assert results["bundle"]["summary"]["SR"] == 1.0
    assert results["controller"]["summary"]["contact_labels"] == "geometry"


def test_files_that_are_not_beyondmimic_layout_are_refused(tmp_path):
    from pmx.eval.onnx_rollout import OnnxEvaluator
    from pmx.rl.onnx_export import export_onnx
    plain = export_onnx(RESULTS / "psp", tmp_path / "policy.onnx")   # pmx layout: obs -> actions only
    with pytest.raises(ValueError, match="not a BeyondMimic-layout policy"):
        OnnxEvaluator(plain)
    with pytest.raises(FileNotFoundError, match="no such ONNX file"):
        OnnxEvaluator(tmp_path / "missing.onnx")
