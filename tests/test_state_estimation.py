"""``--no-state-estimation`` (``EnvConfig.state_estimation``): BeyondMimic's policy observation for a robot
without a base-velocity estimate, chosen on the training command line and recorded where resume and the
evaluators read it. No compilation: the env is built, never stepped."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pmx import train_policy as tp
from pmx.motion import default_motion
from pmx.sim import observations
from pmx.sim.tracking_env import TrackingEnv

DROPPED = {"base_lin_vel", "motion_anchor_pos_b"}


def test_the_flag_picks_the_observation_without_base_velocity_and_anchor_position():
    with_se = tp.configs(tp.parse_args(["--out", "x"]))[0]
    without = tp.configs(tp.parse_args(["--out", "x", "--no-state-estimation"]))[0]
    assert with_se.state_estimation is True and without.state_estimation is False
    motion = default_motion(duration=0.5)
    full = TrackingEnv(motion, with_se).policy_layout()
    slim = TrackingEnv(motion, without).policy_layout()
    # the same terms in the same order less the two, each with its own width: 160 and 154 numbers
    assert [t for t, _, _ in slim] == [t for t, _, _ in full if t not in DROPPED]
    assert full[-1][2] == 160 and slim[-1][2] == 154
    widths = {t: b - a for t, a, b in full}
    assert widths["base_lin_vel"] == widths["motion_anchor_pos_b"] == 3
    assert {t: b - a for t, a, b in slim} == {t: w for t, w in widths.items() if t not in DROPPED}
    assert tuple(t for t, _, _ in slim) == observations.POLICY_TERMS_NO_STATE_ESTIMATION


def test_pbhc_refuses_the_flag_naming_it(capsys):
    with pytest.raises(SystemExit) as e:
        tp.parse_args(["--out", "x", "--policy", "pbhc", "--no-state-estimation"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--no-state-estimation" in err and "pbhc" in err


def test_config_json_records_it_and_resume_refuses_a_change(tmp_path, monkeypatch):
    from conftest import written_train_config
    written = written_train_config(tmp_path, monkeypatch, ["--no-state-estimation", "--num-envs", "4",
                                                           "--num-minibatches", "1"])
    assert written["state_estimation"] is False
    changed = dict(written, state_estimation=True)
    assert tp.resume_mismatch(written, changed) == "state_estimation"
    assert tp.resume_mismatch(written, written) is None
    # a config.json from before the flag observed both terms: it resumes as state_estimation=True only
    old = {k: v for k, v in written.items() if k != "state_estimation"}
    assert tp.resume_mismatch(old, changed) is None and tp.resume_mismatch(old, written) == "state_estimation"


# ------------------------------------------------- the evaluators of a bundle trained without it
# The GPU-trained B_HandsUp PSP policy without state estimation (154 inputs; its README has the run).
NOSE_RUN = Path(__file__).resolve().parents[1] / "experiments" / "results" / "handsup_psp_nose_gpu"


@pytest.fixture(scope="module")
def nose():
    from conftest import data_file
    from pmx.motion import load_motion
    from pmx.rl.bundle import load_bundle
    bundle = load_bundle(NOSE_RUN)
    motion = load_motion(data_file("B_HandsUp.csv"), fps=60.0, target_fps=50.0)
    return bundle, motion


def test_the_bundle_records_the_154_input_observation(nose):
    bundle, _ = nose
    assert bundle.meta["state_estimation"] is False
    assert tuple(bundle.meta["observation_terms"]) == observations.POLICY_TERMS_NO_STATE_ESTIMATION
    assert bundle.obs_mean.shape == (154,)


def test_pmx_eval_policy_and_the_library_evaluation_run_it_on_its_observation(nose):
    """``CpuEvaluator`` (``pmx.eval policy``) and the library evaluation build the bundle's 154 numbers
    (no base linear velocity, no anchor position) from the run's recorded settings, and track the clip."""
    from pmx.eval.library_eval import evaluate_library
    from pmx.eval.rollout import CpuEvaluator, EvalSettings, bundle_env_config
    from pmx.motion.library import load_library
    from conftest import data_file
    bundle, motion = nose
    cfg, how = bundle_env_config(bundle)
    assert cfg.state_estimation is False and how == "the bundle's env_config"
    ev = CpuEvaluator(bundle, motion, EvalSettings(trials=1, obs_noise=False, init_noise=False, fca_labels="any"))
    assert ev.obs_dim == 154 and tuple(ev.policy_terms) == observations.POLICY_TERMS_NO_STATE_ESTIMATION
    library = load_library([data_file("B_HandsUp.csv")], input_fps=60.0, progress=False)
    out = evaluate_library(bundle, library, EvalSettings(trials=1, obs_noise=False, init_noise=False,
                                                         fca_labels="any"), jobs=1)
    s = next(iter(out["motions"].values()))["summary"]
    assert s["SR"] == 1.0 and s["WMPJPE_raw"] < 0.15


def test_its_beyondmimic_and_holosoma_files_agree_with_the_bundle_in_pmx_eval_onnx(nose, tmp_path):
    """Both deployment layouts of the 154-input policy (BeyondMimic's term order; holosoma's, sorted by its
    names, JSON metadata) load in ``pmx.eval onnx``'s evaluator, whose own observation of them gives the
    bundle's actions on the states of a noiseless bundle rollout."""
    from pmx.eval.onnx_rollout import AGREEMENT_TOL, OnnxEvaluator, action_agreement
    from pmx.eval.rollout import EvalSettings
    from pmx.rl.onnx_export import export_onnx
    bundle, motion = nose
    for fmt, names in [("beyondmimic", ["command", "motion_anchor_ori_b", "base_ang_vel", "joint_pos", "joint_vel",
                                        "actions"]),
                       ("holosoma", ["actions", "base_ang_vel", "dof_pos", "dof_vel", "motion_command",
                                     "motion_ref_ori_b"])]:
        path = export_onnx(NOSE_RUN, tmp_path / f"{fmt}.onnx", fmt=fmt)
        ev = OnnxEvaluator(path)
        assert ev.policy.obs_dim == 154 and list(ev.policy.meta["observation_names"]) == names, fmt
        assert ev.bundle.meta["state_estimation"] is False
        agreement = action_agreement(path, bundle, motion, steps=60)
        assert agreement["steps"] == 60 and agreement["max_abs"] < AGREEMENT_TOL / 100, (fmt, agreement)
    # a file without base_lin_vel reads no base velocity, so its evaluation reports no pelvis-vs-IMU gap
    s = OnnxEvaluator(path, settings=EvalSettings(trials=1)).evaluate(progress=False)["summary"]
    assert s["n_trials"] == 1 and not any(k.startswith("base_lin_vel_gap") for k in s)


def test_reference_lag_feeds_the_frame_n_steps_back_and_judges_against_the_current_one(nose):
    """``EvalSettings.reference_lag`` (``pmx.eval policy --reference-lag N``): the observation's reference
    (its ``command`` term: the reference joint positions, then velocities) is frame t - N (0 before), the
    rest of the observation is the same state's; negative lags are refused."""
    import jax
    import mujoco
    from pmx.eval.rollout import CpuEvaluator, EvalSettings
    bundle, motion = nose
    ev = {lag: CpuEvaluator(bundle, motion, EvalSettings(trials=1, obs_noise=False, reference_lag=lag))
          for lag in (0, 1, 3)}
    e0 = ev[0]
    qpos, qvel = e0._init(jax.random.PRNGKey(1))
    for e in ev.values():
        e.data.qpos[:], e.data.qvel[:] = np.asarray(qpos), np.asarray(qvel)
        mujoco.mj_forward(e.model, e.data)
    zeros, last = np.zeros(154, np.float32), np.zeros(29, np.float32)
    ref = np.concatenate([np.asarray(motion.joint_pos), np.asarray(motion.joint_vel)], axis=1)
    layout = {t: (a, b) for t, a, b in e0.bundle.meta["observation_layout"]}
    a, b = layout["command"]
    for t in (0, 1, 2, 10):
        for lag, e in ev.items():
            obs = e._obs(e._view(), t, last, zeros)
            np.testing.assert_allclose(obs[a:b], ref[max(t - lag, 0)], atol=1e-6, err_msg=f"lag {lag} step {t}")
            rest = [(x, y) for name, x, y in e0.bundle.meta["observation_layout"]
                    if name not in ("command", "motion_anchor_ori_b")]
            o0 = e0._obs(e0._view(), t, last, zeros)
            for x, y in rest:
                np.testing.assert_array_equal(obs[x:y], o0[x:y])
    with pytest.raises(ValueError, match="--reference-lag"):
        CpuEvaluator(bundle, motion, EvalSettings(reference_lag=-1))
