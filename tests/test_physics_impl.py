"""The physics implementation choice (``EnvConfig.impl``, ``--impl``; ``pmx.sim.physics``): "auto" is the
measured-faster one per device, the flag reaches the config and is recorded, MJX-Warp without Warp is a
clear error naming the package, and under "jax" the env calls MJX exactly as before. Where Warp is
installed (not in the project's environment; pmx's ``warp`` extra), the slow tests check that MJX-Warp,
MJX-JAX and CPU MuJoCo agree over a 50-step rollout of worlds with their own model fields, that the env's
resets, NaN guard and per-world randomisation work under Warp, and that a PSP training under Warp
checkpoints, resumes bit for bit, exports its bundle, ONNX files and portable state."""

from __future__ import annotations

import copy
import dataclasses
import json
import tomllib
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

import pmx.train_policy as tp
from pmx.g1 import constants as g1
from pmx.g1 import scene as g1_scene
from pmx.motion import default_motion
from pmx.rl import portable
from pmx.rl.ppo_config import PPOConfig
from pmx.sim import config, physics
from pmx.sim.quantities import robot_pressure
from pmx.sim.tracking_env import TrackingEnv, VecTrackingEnv

ROOT = Path(__file__).resolve().parents[1]


def _leaves_equal(a, b) -> bool:
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return (jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)
            and all(np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True) for x, y in zip(la, lb)))


@pytest.fixture
def no_warp(monkeypatch):
    """This Python as if Warp were not installed (the project's environment, where it is not)."""
    monkeypatch.setattr(physics, "warp_installed", lambda: False)


# ------------------------------------------------------------------------------ the choice
def test_auto_is_the_measured_faster_one_and_the_choices_are_checked(monkeypatch, capsys):
    assert physics.IMPLS == ("jax", "warp") and config.IMPL_CHOICES == ("auto", "jax", "warp")
    assert config.EnvConfig().impl == "auto"
    assert physics.resolve("auto", "cpu") == physics.AUTO["cpu"] == "jax"      # warp_cpu_probe: jax 3.6-7.6x faster
    assert physics.AUTO["gpu"] == "warp"                # bench/gpu_run.sh bench-impl: warp 2.7-3x jax's full env
    assert physics.resolve("auto", "tpu") == physics.AUTO_UNMEASURED == "jax"  # a backend nobody measured
    # without a backend, auto reads JAX's default backend's entry (and only that one)
    monkeypatch.setattr(physics, "warp_installed", lambda: True)
    monkeypatch.setattr(physics, "AUTO", {jax.default_backend(): "warp"})
    assert physics.resolve("auto") == "warp" and physics.resolve("auto", "not-" + jax.default_backend()) == "jax"
    monkeypatch.undo()
    assert [physics.resolve(i, "cpu") for i in ("jax", "warp")] == ["jax", "warp"]
    with pytest.raises(physics.PhysicsImplError, match="'cuda': expected one of auto, jax, warp"):
        physics.resolve("cuda")
    with pytest.raises(ValueError, match="EnvConfig.impl 'numpy'"):
        config.EnvConfig(impl="numpy")
    # the GPU gets warp where Warp is installed, and jax where it is missing, saying once which extra brings it
    monkeypatch.setattr(physics, "warp_installed", lambda: True)
    assert physics.resolve("auto", "gpu") == "warp" and physics.require("auto", "gpu") == "warp"
    monkeypatch.setattr(physics, "warp_installed", lambda: False)
    monkeypatch.setattr(physics, "_fallback_said", set())
    assert physics.resolve("auto", "gpu") == "jax"
    said = capsys.readouterr().err
    assert "MJX-Warp" in said and "pip install -e '.[cuda]'" in said and "warp-lang==1.18.0" in said
    assert physics.require("auto", "gpu") == "jax" and capsys.readouterr().err == ""     # once per backend
    assert physics.resolve("auto", "cpu") == "jax" and capsys.readouterr().err == ""     # the CPU: jax, no notice


def test_warp_without_warp_is_a_clear_error_naming_the_package(no_warp):
    with pytest.raises(physics.PhysicsImplError, match=r"needs NVIDIA Warp.*pip install warp-lang==1\.18\.0"):
        physics.require("warp")
    with pytest.raises(physics.PhysicsImplError, match=r"pip install warp-lang==1\.18\.0 \(pmx's `warp` extra"):
        TrackingEnv(default_motion(duration=0.5), dataclasses.replace(config.psp(), impl="warp"))


def test_the_warp_extra_pins_the_warp_mjx_pins():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert extras["warp"] == [config.WARP_REQUIREMENT] == ["warp-lang==1.18.0"]
    # a CUDA install gets Warp with jax's CUDA build, since auto picks warp there
    assert all(config.WARP_REQUIREMENT in extras[e] for e in ("cuda", "cuda13"))
    import importlib.metadata
    assert f'{config.WARP_REQUIREMENT}; extra == "warp"' in importlib.metadata.requires("mujoco-mjx")
    assert "warp" not in " ".join(tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"])


def test_under_jax_the_env_makes_what_mjx_made_before():
    """impl "jax" (what "auto" is on the CPU): the env's model is MJX's default ``mjx.put_model`` of the
    train scene loaded here, apart from the env, and its fresh data ``mjx.make_data`` of that model,
    leaf for leaf; ``impl="jax"`` gives the same env; a batch of worlds is the same env (MJX-JAX worlds
    share nothing): nothing that jax runs changes with the choice."""
    cfg = config.psp()
    env = TrackingEnv(default_motion(duration=0.5), cfg)
    assert env.impl == "jax" and env.physics.impl == "jax"
    before = mjx.put_model(g1_scene.load_model("train", cfg.scene))   # the call before the choice existed
    assert _leaves_equal(env.mjx_model, before)
    assert _leaves_equal(env._make_data(env.mjx_model), mjx.make_data(before))
    explicit = TrackingEnv(default_motion(duration=0.5), dataclasses.replace(cfg, impl="jax"))
    assert _leaves_equal(explicit.mjx_model, before)
    assert env.for_worlds(64) is env and VecTrackingEnv(env, 4).env is env
    assert env.physics.for_worlds(4096) is env.physics


def test_config_records_round_trip_the_impl():
    rec = config.to_record(dataclasses.replace(config.psp(), impl="warp"))
    assert rec["impl"] == "warp" and config.from_record(json.loads(json.dumps(rec))).impl == "warp"
    older = {k: v for k, v in config.to_record(config.psp()).items() if k != "impl"}   # a bundle before impl
    assert config.from_record(older) == config.psp()


# ------------------------------------------------------------------------------ the command lines
def _written_config(tmp_path, monkeypatch, argv) -> dict:
    """The config.json ``pmx.train_policy`` writes for ``argv``, stopped before the trainer compiles."""
    from conftest import written_train_config
    return written_train_config(tmp_path, monkeypatch, argv)


def test_the_impl_flag_parses_and_is_recorded_in_config_json_and_the_bundle(tmp_path, monkeypatch, capsys):
    assert tp.configs(tp.parse_args(["--out", "x"]))[0].impl == "auto"
    for impl in config.IMPL_CHOICES:
        assert tp.configs(tp.parse_args(["--out", "x", "--impl", impl]))[0].impl == impl
    with pytest.raises(SystemExit) as e:
        tp.parse_args(["--out", "x", "--impl", "cuda"])
    assert e.value.code == 2 and "invalid choice 'cuda' for argument '--impl'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        tp.parse_args(["--help"])
    assert "--impl {auto,jax,warp}" in " ".join(capsys.readouterr().out.split())
    # config.json records what ran: "auto" resolved (jax on the CPU)
    assert _written_config(tmp_path / "a", monkeypatch, [])["impl"] == physics.resolve("auto")
    assert _written_config(tmp_path / "j", monkeypatch, ["--impl", "jax"])["impl"] == "jax"
    # the bundle: the impl that ran, and the run's EnvConfig with the impl as asked
    env = TrackingEnv(default_motion(duration=0.5), config.psp())
    meta = json.loads(json.dumps(tp.bundle_metadata(env, PPOConfig(), "psp", "clip.npz")))
    assert meta["impl"] == "jax" and meta["env_config"]["impl"] == "auto"


def test_cli_warp_without_warp_exits_2_naming_the_package(tmp_path, no_warp, capsys):
    out = tmp_path / "run"
    assert tp.main(["--out", str(out), "--impl", "warp"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: physics implementation 'warp'") and "pip install warp-lang==1.18.0" in err
    assert not (out / "config.json").exists()                    # refused before anything was written


def test_resume_keeps_the_impl_and_a_portable_state_may_change_it():
    old = {"motion": "m", "policy": "psp", "num_frames": 10, "ppo": {}, "curriculum": {}, "rewards": {},
           "scene": {}}                                   # a config.json written before --impl: MJX-JAX
    new = dict(old, ppo=dict(tp.LEGACY_FIELDS["ppo"]), **tp.LEGACY_CONFIG)   # what today's command records for it
    assert new["impl"] == "jax"
    assert tp.resume_mismatch(old, new) is None
    assert tp.resume_mismatch(old, dict(new, impl="warp")) == "impl"
    assert tp.resume_mismatch(dict(new, impl="warp"), dict(new, impl="warp")) is None
    assert "impl" not in tp.PORTABLE_RESUME_KEYS      # no per-world physics data in a portable state
    assert tp.resume_mismatch(dict(new, impl="warp"), new, tp.PORTABLE_RESUME_KEYS) is None


def test_env_throughput_takes_both_impls_and_prints_their_ratio(no_warp, capsys):
    from bench import env_throughput as bench
    rows = [{"envs": 16, "impl": "jax", "env_steps_per_s": 1000.0, "raw_env_steps_per_s": 2000.0},
            {"envs": 16, "impl": "warp", "env_steps_per_s": 250.0, "raw_env_steps_per_s": 400.0},
            {"envs": 64, "impl": "jax", "env_steps_per_s": 1600.0},
            {"envs": 64, "impl": "warp", "env_steps_per_s": 400.0}]
    assert bench.impl_ratios(rows, ("jax", "warp")) == [
        {"envs": 16, "impls": ["jax", "warp"], "raw_env_steps_per_s": 0.2, "env_steps_per_s": 0.25},
        {"envs": 64, "impls": ["jax", "warp"], "raw_env_steps_per_s": None, "env_steps_per_s": 0.25}]
    with pytest.raises(SystemExit) as e:   # refused before any env is built
        bench.main(["--envs", "4", "--impl", "jax", "warp"])
    assert e.value.code == 2 and "pip install warp-lang==1.18.0" in capsys.readouterr().err


# ------------------------------------------------------------------------------ under MJX-Warp (slow)
def _need_warp():
    pytest.importorskip("warp", reason=f"MJX-Warp needs {config.WARP_REQUIREMENT} (pmx's warp extra), "
                                       f"not installed here")


# a root velocity kick so that the rollout moves (linear and angular, world frame), as bench.mjx_impl's
PARITY_QVEL0 = np.array([0.15, -0.1, 0.0, 0.2, 0.3, -0.1])
PARITY_STEPS = 50   # physics steps (0.25 s)
# per world: contact-pair friction, torso mass and CoM offset, and a scale of every actuator's Kp
# (world 0 the scene as built, friction 1). Frictions from the training range (0.6-1.6) that keep the
# kicked feet well inside the friction cone: with friction 0.7 and world 1's other fields, MJX-JAX leaves
# CPU MuJoCo from step 6 (root 3 mm, a foot's force 517 N apart by step 50) while MJX-Warp stays within
# 2e-7 m of it (measured 2026-12-18): float32 at the edge of sticking, not a difference this test is about
WORLD_FIELDS = [(None, 1.0, (0.0, 0.0, 0.0), 1.0), (1.2, 1.15, (0.02, 0.0, 0.0), 0.9),
                (1.4, 0.9, (0.0, -0.03, 0.02), 1.1), (1.6, 1.25, (-0.02, 0.02, -0.03), 1.05)]
# the largest difference from CPU MuJoCo (float64) allowed over all steps and worlds; the probe measured
# about 1e-7 m, 5e-7 rad, 0.007 N and 1.3e-5 for both implementations (experiments/results/warp_cpu_probe)
TOL = {"root_pos": 1e-4, "joint_pos": 1e-3, "foot_force": 0.5, "o_R": 1e-3}


def _world_models(m: mujoco.MjModel) -> list[mujoco.MjModel]:
    torso = m.body(g1.ANCHOR_BODY).id
    out = []
    for mu, mass, offset, kp in WORLD_FIELDS:
        w = copy.deepcopy(m)
        if mu is not None:
            w.pair_friction[:, :2] = mu
        w.body_mass[torso] *= mass
        w.body_ipos[torso] += offset
        w.actuator_gainprm[:, 0] *= kp
        w.actuator_biasprm[:, 1] *= kp
        out.append(w)
    return out


BATCHED_FIELDS = ("pair_friction", "body_mass", "body_ipos", "actuator_gainprm", "actuator_biasprm")


def _batched_model(mx, worlds: list[mujoco.MjModel]):
    """``mx`` with the per-world fields of ``worlds`` stacked on a world axis, and its ``in_axes``."""
    model = mx.tree_replace({f: jnp.stack([jnp.asarray(getattr(w, f), jnp.float32) for w in worlds])
                             for f in BATCHED_FIELDS})
    axes = jax.tree_util.tree_map(lambda _: None, mx).tree_replace({f: 0 for f in BATCHED_FIELDS})
    return model, axes


def _quantities(qpos, sensordata, touch_adr) -> dict[str, np.ndarray]:
    """Root position, joint angles, touch forces (left, right) and o_R of (T, ...) arrays."""
    pc = config.EnvConfig().pressure
    touch = np.asarray(sensordata)[:, touch_adr]
    o_r = np.asarray(jax.vmap(lambda t: robot_pressure(t, pc.contact_force, pc.k)[0])(jnp.asarray(touch, jnp.float32)))
    return {"root_pos": np.asarray(qpos)[:, :3], "joint_pos": np.asarray(qpos)[:, 7:], "foot_force": touch, "o_R": o_r}


def _cpu_rollout(w: mujoco.MjModel, qvel0) -> tuple[np.ndarray, np.ndarray]:
    d = mujoco.MjData(w)
    mujoco.mj_resetDataKeyframe(w, d, w.key("default").id)
    d.qvel[:] = qvel0
    qs, ss = [], []
    for _ in range(PARITY_STEPS):
        mujoco.mj_step(w, d)
        qs.append(d.qpos.copy())
        ss.append(d.sensordata.copy())
    return np.array(qs), np.array(ss)


@pytest.mark.slow
@pytest.mark.warp
def test_fifty_steps_under_warp_jax_and_cpu_mujoco_agree_world_by_world():
    """4 worlds from the same state (the default keyframe, a root kick), each with its own friction,
    torso mass and CoM and actuator gains (per-world model fields through ``vmap``'s ``in_axes``),
    stepped 50 physics steps under MJX-Warp and MJX-JAX: every world stays within ``TOL`` of CPU
    MuJoCo stepping that world's model, in root position, joints, both feet's touch forces and o_R,
    while the worlds differ from one another by more than that (their fields act)."""
    _need_warp()
    m = g1_scene.load_model("train")
    worlds = _world_models(m)
    touch_adr = np.array([m.sensor(n).adr[0] for n in g1.TOUCH_SENSORS])
    qvel0 = np.zeros(m.nv)
    qvel0[:6] = PARITY_QVEL0
    ref = [_quantities(*_cpu_rollout(w, qvel0), touch_adr) for w in worlds]
    # the worlds' own fields change their motion: world 3 against world 0 beyond the tolerances
    assert np.max(np.abs(ref[3]["foot_force"] - ref[0]["foot_force"])) > 10 * TOL["foot_force"]
    assert np.max(np.abs(ref[3]["joint_pos"] - ref[0]["joint_pos"])) > 10 * TOL["joint_pos"]
    key = m.key("default").id
    worst = {}
    for impl in physics.IMPLS:
        phys = physics.Physics.of(m, impl)
        mx = phys.put_model()
        model, axes = _batched_model(mx, worlds)
        data = phys.worlds(mx, len(worlds), m.key_qpos[key], qvel0, m.key_ctrl[key])

        def body(d, _):
            d = jax.vmap(mjx.step, in_axes=(axes, 0))(model, d)
            return d, (d.qpos, d.sensordata)

        qpos, sens = jax.jit(lambda d: jax.lax.scan(body, d, None, length=PARITY_STEPS)[1])(data)
        qpos, sens = np.asarray(qpos, np.float64), np.asarray(sens, np.float64)   # (T, W, ...)
        worst[impl] = {k: 0.0 for k in TOL}
        for w in range(len(worlds)):
            q = _quantities(qpos[:, w], sens[:, w], touch_adr)
            for k in TOL:
                worst[impl][k] = max(worst[impl][k], float(np.max(np.abs(q[k] - ref[w][k]))))
    print(json.dumps(worst))
    for impl, diffs in worst.items():
        for k, tol in TOL.items():
            assert diffs[k] < tol, (impl, k, diffs)


@pytest.mark.slow
@pytest.mark.warp
def test_the_env_under_warp_resets_guards_and_randomises_per_world():
    """pmx's env on MJX-Warp, 4 worlds of the psp config (per-world friction and torso CoM, pushes):
    the contact arrays are one pool for the 4 worlds, not batched; a world whose physics went
    non-finite is reset by the NaN guard (``nan_reset``) and a world at its episode's end by the
    time-out, each through ``mjx.Data.where``, while the others go on; everything stays finite."""
    _need_warp()
    n = 4
    env = TrackingEnv(default_motion(duration=2.0), dataclasses.replace(config.psp(), impl="warp"))
    venv = VecTrackingEnv(env, n, jax.random.PRNGKey(3))
    assert env.impl == "warp" and venv.env.physics.num_worlds == n and env.physics.num_worlds == 1
    friction = np.asarray(venv.model.pair_friction)[:, 0, 0]
    assert friction.shape == (n,) and len(set(friction.round(6))) == n          # a friction per world
    assert len({tuple(r) for r in np.asarray(venv.model.body_ipos)[:, env._torso_body].round(6)}) == n
    params = env.initial_params()
    step = jax.jit(venv.step)
    s = jax.jit(venv.reset)(jax.random.PRNGKey(0), params)
    contact = s.pipeline_state._impl.contact__geom
    assert contact.shape[0] == n * env.physics.for_worlds(n).contact_slots   # shared, not (n, ...)
    zero = jnp.zeros((n, env.action_size))
    for _ in range(3):
        s = step(s, zero, params)
    assert not np.any(np.asarray(s.done))
    d = s.pipeline_state
    s = s.replace(pipeline_state=d.replace(qvel=d.qvel.at[1].set(jnp.nan)),
                  info=dict(s.info, step=s.info["step"].at[2].set(env.max_episode_steps - 1)))
    before = np.asarray(s.info["step"])
    s = step(s, zero, params)
    np.testing.assert_array_equal(np.asarray(s.info["nan_reset"]), [0, 1, 0, 0])
    np.testing.assert_array_equal(np.asarray(s.done), [0, 1, 1, 0])
    np.testing.assert_array_equal(np.asarray(s.info["truncation"]), [0, 0, 1, 0])
    np.testing.assert_array_equal(np.asarray(s.info["step"]), [before[0] + 1, 0, 0, before[3] + 1])
    assert np.all(np.isfinite(np.asarray(s.pipeline_state.qpos))) and np.all(np.isfinite(np.asarray(s.pipeline_state.qvel)))
    for _ in range(3):
        s = step(s, zero, params)
    assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(s.obs))
    o_r = np.asarray(s.metrics["pressure/o_robot"])     # on its feet: in [0, 1]; airborne: k
    assert np.all(((o_r >= 0.0) & (o_r <= 1.0)) | (o_r == env.cfg.pressure.k)), o_r


WARP_TRAIN = ["--policy", "psp", "--num-envs", "4", "--unroll-length", "8", "--num-minibatches", "2",
              "--num-epochs", "1", "--checkpoint-every", "1", "--impl", "warp"]


@pytest.mark.slow
@pytest.mark.warp
def test_psp_training_under_warp_checkpoints_resumes_bit_for_bit_and_exports(tmp_path, capsys):
    """``python -m pmx.train_policy --impl warp`` at 4 worlds: 2 iterations, then --resume to 3,
    equal bit for bit to 3 uninterrupted iterations (the checkpoints hold Warp's data, its shared
    contact arrays included); config.json, the bundle and the portable state record warp; the bundle
    exports both ONNX files; resuming under jax is refused, a portable state may change the impl."""
    _need_warp()
    run, whole, port = tmp_path / "run", tmp_path / "whole", tmp_path / "state.npz"
    assert tp.main([*WARP_TRAIN, "--iterations", "2", "--out", str(run), "--export-portable", str(port)]) == 0
    assert json.loads((run / "config.json").read_text())["impl"] == "warp"
    meta = json.loads((run / "policy" / "policy.json").read_text())
    assert meta["impl"] == "warp" and meta["env_config"]["impl"] == "warp"
    assert (run / "policy" / "policy.onnx").is_file() and (run / "policy" / "policy_beyondmimic.onnx").is_file()
    arrays, pmeta = portable.load(port)
    assert pmeta["iteration"] == 2 and pmeta["config"]["impl"] == "warp"
    assert not any(k.startswith(".env_state") for k in arrays)
    assert tp.main([*WARP_TRAIN, "--iterations", "3", "--out", str(run), "--resume"]) == 0
    assert tp.main([*WARP_TRAIN, "--iterations", "3", "--out", str(whole)]) == 0
    rows = [[json.loads(line) for line in (d / "metrics.jsonl").read_text().splitlines()] for d in (run, whole)]
    assert [r["iteration"] for r in rows[0]] == [1, 2, 3] == [r["iteration"] for r in rows[1]]
    keys = [k for k in rows[1][-1] if k.startswith(("reward/", "episode/", "ppo/", "pressure/", "termination/",
                                                     "curriculum/"))]
    assert all(np.isfinite(r[k]) for r in rows[1] for k in keys if k.startswith("ppo/"))
    np.testing.assert_equal([{k: r[k] for k in keys} for r in rows[0]], [{k: r[k] for k in keys} for r in rows[1]])
    with np.load(run / "policy" / "policy.npz") as a, np.load(whole / "policy" / "policy.npz") as b:
        assert sorted(a.files) == sorted(b.files) and all(np.array_equal(a[k], b[k]) for k in a.files)
    capsys.readouterr()
    jax_argv = [a if a != "warp" else "jax" for a in WARP_TRAIN]
    assert tp.main([*jax_argv, "--iterations", "4", "--out", str(run), "--resume"]) == 2
    assert "--resume with a different 'impl'" in capsys.readouterr().err
    tp.check_portable(pmeta, dict(pmeta["config"], impl="jax"), port)     # no error: the impl may change
