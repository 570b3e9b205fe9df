"""Evaluation under training's conditions: one push process (``pmx.sim.randomize``) for the MJX env
and the CPU evaluation, linear and angular, at the run's ranges and intervals; the run's
``EnvConfig`` recorded in the policy bundle and rebuilt by the evaluator (an older bundle: a named
warning and pmx's defaults); no o_ref read by the evaluation.

CPU MuJoCo and the hand-built reference-following bundle (``pmx.eval.reference_bundle``); the env
is only traced (no MJX compile)."""

from __future__ import annotations

import dataclasses
import json
import re
import warnings

import jax
import mujoco
import numpy as np
import pytest

from pmx.eval.reference_bundle import reference_following_bundle
from pmx.eval.rollout import FROM_BUNDLE, BundleConfigWarning, CpuEvaluator, EvalSettings, bundle_env_config
from pmx.motion import default_motion
from pmx.rl.bundle import load_bundle
from pmx.sim import config
from pmx.sim.randomize import push_interval_steps, push_schedule

# a run whose pushes are unlike the defaults' (every 0.2-0.4 s, other magnitudes), on another scene
RUN = dataclasses.replace(
    config.default(),
    randomization=dataclasses.replace(config.default().randomization, push_interval_s=(0.2, 0.4),
                                      push_lin_vel=(0.3, 0.2, 0.1), push_ang_vel=(1.5, 1.0, 0.5)),
    scene=dataclasses.replace(config.default().scene, iterations=4, ls_iterations=7, floor_friction=0.8),
    pressure=dataclasses.replace(config.default().pressure, contact_force=12.0))


def _kick_stats(cfg: config.RandomizationConfig, n_episodes: int = 300, n_steps: int = 700):
    kicks = np.asarray(jax.vmap(lambda k: push_schedule(k, cfg, config.CTRL_DT, n_steps))(
        jax.random.split(jax.random.PRNGKey(5), n_episodes)))
    pushed = np.abs(kicks).sum(-1) > 0                          # (episodes, steps)
    gaps = np.concatenate([np.diff(np.flatnonzero(p)) for p in pushed])
    first = pushed.argmax(axis=1)                               # step index of each episode's first push
    return kicks[pushed], gaps, first


@pytest.mark.parametrize("cfg", [config.default().randomization, RUN.randomization], ids=["default", "run"])
def test_push_schedule_draws_the_configs_linear_and_angular_kicks_at_its_intervals(cfg):
    """Each push kicks all six root velocities, uniformly within the config's ±(linear, angular)
    ranges; pushes come every [lo, hi] control steps of ``push_interval_s`` (both ends reached,
    mean in the middle), the first after a full interval from the reset, as the env's countdown."""
    kicks, gaps, first = _kick_stats(cfg)
    bound = np.concatenate([cfg.push_lin_vel, cfg.push_ang_vel])
    lo, hi = push_interval_steps(cfg, config.CTRL_DT)
    assert (lo, hi) == (round(cfg.push_interval_s[0] / config.CTRL_DT), round(cfg.push_interval_s[1] / config.CTRL_DT))
    assert kicks.shape[0] > 1000 and np.all(kicks != 0.0)       # angular components too, on every push
    assert np.all(np.abs(kicks) <= bound)
    np.testing.assert_allclose(np.abs(kicks).max(0), bound, rtol=0.01)
    np.testing.assert_allclose(kicks.std(0), bound / np.sqrt(3), rtol=0.06)   # uniform on [-b, b]
    np.testing.assert_allclose(kicks.mean(0), 0.0, atol=0.06 * bound.max())
    assert gaps.min() == lo and gaps.max() == hi
    assert abs(gaps.mean() - (lo + hi) / 2) < 0.03 * (hi - lo) + 0.5
    assert first.min() == lo - 1 and first.max() == hi - 1    # countdown lo..hi, decremented before the check


def test_seconds_become_steps_by_rounding_not_truncation():
    """A quotient of two decimals lands a rounding error below or above the whole number: 0.58 s at
    the 0.02 s control step is 28.999999999999996 and 1.14 s is 56.99999999999999 (``int`` gave 28 and
    56 steps); 1.1 s x 50 fps is 55.00000000000001 frames, so a 55-frame clip in bins of 1.1 s has
    floor(55 / 55) + 1 = 2 bins (a floor division gave 1). The quotients are what the float
    arithmetic gives; the counts are the exact ones."""
    from pmx.sim.commands import num_bins
    assert 0.58 / config.CTRL_DT < 29 and 1.14 / config.CTRL_DT < 57 and 1.1 * 50.0 > 55
    cfg = dataclasses.replace(config.default().randomization, push_interval_s=(0.58, 1.14))
    assert push_interval_steps(cfg, config.CTRL_DT) == (29, 57)
    assert push_interval_steps(dataclasses.replace(cfg, push_interval_s=(0.1, 3.0)), config.CTRL_DT) == (5, 150)
    sampling = dataclasses.replace(config.default().sampling, bin_seconds=1.1)
    assert [num_bins(t, 50.0, sampling) for t in (54, 55, 109, 110)] == [1, 2, 2, 3]
    assert [num_bins(t, 50.0, config.default().sampling) for t in (49, 50, 368)] == [1, 2, 8]   # BeyondMimic's floor


def test_the_env_steps_its_pushes_with_the_shared_process(monkeypatch):
    """The MJX env draws its pushes with ``pmx.sim.randomize`` (``push_interval`` at reset,
    ``push_step`` every step) at its own config's ranges, and adds the (6,) kick to qvel[:6]:
    checked by tracing one step (no compile)."""
    from pmx.sim import tracking_env
    env = tracking_env.TrackingEnv(default_motion(duration=0.5), RUN)
    calls = {"interval": [], "step": []}
    real_interval, real_step = tracking_env.push_interval, tracking_env.push_step

    def interval(rng, cfg, ctrl_dt):
        calls["interval"].append((cfg, ctrl_dt))
        return real_interval(rng, cfg, ctrl_dt)

    def step(k_push, k_interval, countdown, cfg, ctrl_dt):
        calls["step"].append((cfg, ctrl_dt))
        kick, countdown = real_step(k_push, k_interval, countdown, cfg, ctrl_dt)
        assert kick.shape == (6,)
        return kick, countdown

    monkeypatch.setattr(tracking_env, "push_interval", interval)
    monkeypatch.setattr(tracking_env, "push_step", step)
    params = env.initial_params()
    state = jax.eval_shape(lambda k: env.reset(env.mjx_model, k, params, frame=0), jax.random.PRNGKey(0))
    jax.eval_shape(lambda s, a: env.step(env.mjx_model, s, a, params), state, jax.numpy.zeros(29))
    assert calls["step"] == [(RUN.randomization, RUN.ctrl_dt)]
    assert calls["interval"] and set(calls["interval"]) == {(RUN.randomization, RUN.ctrl_dt)}


@pytest.fixture(scope="module")
def run_bundle(tmp_path_factory):
    """The reference-following bundle of a run under ``RUN``, and a 1.5 s clip."""
    return reference_following_bundle(tmp_path_factory.mktemp("run") / "policy", motion=default_motion(duration=1.5),
                                      cfg=RUN)


def _qvel_around_pushes(monkeypatch, ev, trial):
    """Run ``trial`` recording the free joint's velocity at the end of each control step's physics
    and at the start of the next step's (the pushes come in between): (T-1, 6) before and after."""
    real = mujoco.mj_step
    entry, exit_ = [], []

    def spy(m, d):
        entry.append(d.qvel[:].copy())
        real(m, d)
        exit_.append(d.qvel[:].copy())

    monkeypatch.setattr(mujoco, "mj_step", spy)
    qvel0 = []
    real_forward = mujoco.mj_forward
    monkeypatch.setattr(mujoco, "mj_forward", lambda m, d: (real_forward(m, d), qvel0.append(d.qvel[:].copy())))
    ev.run_trial(trial)
    monkeypatch.undo()
    n = ev.n_substeps
    after = np.stack(entry[::n])
    before = np.stack([qvel0[0]] + exit_[n - 1::n][:after.shape[0] - 1])
    return before, after


def test_cpu_evaluation_adds_the_runs_kicks_to_all_six_root_velocities(monkeypatch, run_bundle):
    """With pushes, every control step's physics starts from the previous step's velocity plus
    exactly that step's kick of ``push_kicks`` on the six root velocities (none on the joints),
    the kicks at the bundle's recorded intervals and ranges, not the defaults'. Without pushes the
    same trial kicks nothing, and it starts as the pushed one (the push draws have their own key)."""
    bundle, motion = run_bundle
    settings = EvalSettings(trials=1, seed=2, stop_on_fall=False)
    ev = CpuEvaluator(bundle, motion, dataclasses.replace(settings, pushes=True))
    assert ev.cfg_source == FROM_BUNDLE and ev.cfg.randomization == RUN.randomization
    kicks = ev.push_kicks(0)
    steps = np.flatnonzero(np.abs(kicks).sum(1))
    lo, hi = push_interval_steps(RUN.randomization, RUN.ctrl_dt)     # 10..20 steps, the defaults' 50..150
    assert len(steps) >= 3 and lo - 1 <= steps[0] <= hi - 1 and np.all((np.diff(steps) >= lo) & (np.diff(steps) <= hi))
    bound = np.concatenate([RUN.randomization.push_lin_vel, RUN.randomization.push_ang_vel])
    assert np.all(np.abs(kicks[steps]) <= bound) and np.all(kicks[steps] != 0)
    before, after = _qvel_around_pushes(monkeypatch, ev, 0)
    assert after.shape[0] == motion.num_frames - 1                   # the trial ran to the end
    np.testing.assert_allclose(after[:, :6] - before[:, :6], kicks, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(after[:, 6:], before[:, 6:])
    calm = CpuEvaluator(bundle, motion, settings)
    b0, a0 = _qvel_around_pushes(monkeypatch, calm, 0)
    np.testing.assert_array_equal(a0, b0)
    np.testing.assert_array_equal(a0[:steps[0]], after[:steps[0]])   # identical until the first push


def test_evaluation_builds_the_scene_and_settings_the_bundle_records(run_bundle):
    """A bundle whose run had another scene and pressure threshold is evaluated on that scene (the
    model's solver iterations and floor-pair friction) with that threshold, silently."""
    bundle, motion = run_bundle
    assert config.from_record(bundle.meta["env_config"]) == RUN
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ev = CpuEvaluator(bundle, motion, EvalSettings(trials=1))
    assert ev.cfg.scene == RUN.scene and ev.cfg.pressure.contact_force == 12.0
    assert (ev.model.opt.iterations, ev.model.opt.ls_iterations) == (4, 7)
    np.testing.assert_allclose(ev.model.pair_friction[:, :2], 0.8)
    assert ev.cfg.noise == RUN.noise and ev.cfg.reset == RUN.reset    # noisy trials: the run's widths
    off = CpuEvaluator(bundle, motion, EvalSettings(trials=1, init_noise=False))
    assert off.cfg.noise.enabled and all(v == 0.0 for v in dataclasses.asdict(off.cfg.reset).values())


def test_bundle_metadata_records_the_runs_env_config():
    """What the trainer writes into policy.json reads back, after JSON, as the env's config."""
    from pmx.rl.ppo_config import PPOConfig
    from pmx.sim.tracking_env import TrackingEnv
    from pmx.train_policy import bundle_metadata
    for cfg in (RUN, config.pbhc()):
        env = TrackingEnv(default_motion(duration=0.5), cfg)
        meta = json.loads(json.dumps(bundle_metadata(env, PPOConfig(), "psp", "clip.npz")))
        assert config.from_record(meta["env_config"]) == cfg
    with pytest.raises(ValueError, match="randomization: RandomizationConfig has no field 'push_torque'"):
        config.from_record(dict(config.to_record(RUN), randomization={"push_torque": 1.0}))


def _old_bundle(tmp_path, src_dir, legacy: dict):
    """A copy of the bundle at ``src_dir`` whose policy.json has no env_config, only ``legacy``."""
    import shutil
    d = tmp_path / "old" / "policy"
    shutil.copytree(src_dir, d)
    meta = json.loads((d / "policy.json").read_text())
    del meta["env_config"]
    (d / "policy.json").write_text(json.dumps(dict(meta, **legacy)))
    return load_bundle(d), d / "policy.json"


def test_an_older_bundle_warns_by_name_and_gets_the_defaults(tmp_path, run_bundle):
    """A bundle written before bundles recorded env_config is evaluated under the defaults, with
    the scene and pressure sections it does record; the warning names its policy.json; a library
    evaluation warns once and records where its settings came from."""
    bundle, motion = run_bundle
    old, meta_file = _old_bundle(tmp_path, bundle.source.parent, {"scene": config.to_record(RUN)["scene"]})
    with pytest.warns(BundleConfigWarning, match=re.escape(str(meta_file)) + ".*no env_config") as rec:
        ev = CpuEvaluator(old, motion, EvalSettings(trials=1))
    assert len(rec) == 1 and "pmx's defaults with the bundle's scene settings" in str(rec[0].message)
    assert ev.cfg.scene == RUN.scene and ev.model.opt.iterations == 4
    assert ev.cfg.randomization == config.default().randomization and ev.cfg.pressure == config.default().pressure
    bare, bare_file = _old_bundle(tmp_path / "bare", bundle.source.parent, {})
    with pytest.warns(BundleConfigWarning, match=re.escape(str(bare_file))):
        cfg, how = bundle_env_config(bare)
    assert cfg == config.default() and how.startswith("pmx's defaults (")

    from pmx.eval.library_eval import evaluate_library
    from pmx.motion.library import load_library
    lib = load_library([default_motion(duration=d).save(tmp_path / f"{n}.npz") for n, d in (("a", 0.2), ("b", 0.3))],
                       progress=False)
    with pytest.warns(BundleConfigWarning) as rec:
        out = evaluate_library(old, lib, EvalSettings(trials=1), report=None)
    assert len([w for w in rec if issubclass(w.category, BundleConfigWarning)]) == 1
    assert out["env_config_source"].startswith("pmx's defaults with the bundle's scene settings")
    assert config.from_record(out["env_config"]).scene == RUN.scene


def test_evaluation_reads_no_o_ref(tmp_path, run_bundle):
    """The policy observation has no pressure reference, so a bundle whose o_ref is nonsense (NaN,
    of no clip's length) is evaluated exactly as the bundle itself."""
    bundle, motion = run_bundle
    junk = dataclasses.replace(bundle, o_ref=np.full(7, np.nan, np.float32), o_ref_human=np.full(3, np.nan, np.float32))
    s = EvalSettings(trials=2, seed=4, pushes=True)
    a = CpuEvaluator(bundle, motion, s).evaluate(progress=False)
    b = CpuEvaluator(junk, motion, s).evaluate(progress=False)
    assert [t["RPE_raw"] for t in a["trials"]] == [t["RPE_raw"] for t in b["trials"]]
    assert a["trials"][0]["RPE_raw"] != a["trials"][1]["RPE_raw"]      # noisy trials, a real comparison
