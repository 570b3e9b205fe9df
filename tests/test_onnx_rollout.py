"""``pmx.eval onnx``: the G1 in CPU MuJoCo driven by a BeyondMimic-layout ONNX file alone, as
motion_tracking_controller drives it, with its own implementation of BeyondMimic's observation.

Its observation agrees with the training env's (an independent implementation) on the same state
when the base velocity is read where training reads it, and differs by omega x r where the
controller reads it; it uses nothing of ``pmx.sim.observations``; its noise draws are the bundle
path's, with the widths of the run's settings, which the file records (``pmx_env_config``) or the
caller passes (a file without them is refused); the controller's alignment is the closed form; the clip rebuilt from the file is the motion
file; a file in another joint order evaluates to the same result; a file whose observation layout
is not what its metadata says fails both checks (the actions against the bundle's, and tracking);
a committed policy tracks its clip through the file as it does through the bundle over the same
seeded trials; bad files are errors naming the file and the problem."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import numpy as np
import onnx
import pytest

from pmx import rotations as R
from pmx.g1 import constants as g1
from pmx.sim import config

RESULTS = Path(__file__).resolve().parents[1] / "experiments" / "results" / "psp_vs_beyondmimic_gpu"
TRIALS = 2   # noisy trials per path: ~5-8 s each on the 2-core CPU
# a fixed shuffle of the 29 joints (BeyondMimic's Isaac Lab policies list them in another order)
SHUFFLED = tuple(np.random.default_rng(11).permutation(g1.JOINT_NAMES))


@pytest.fixture(scope="module")
def clip():
    from conftest import data_file
    from pmx.motion import load_motion
    path = data_file("B_HandsUp.csv")
    return path, load_motion(path, fps=60.0, target_fps=50.0)


@pytest.fixture(scope="module")
def files(tmp_path_factory, clip):
    from pmx.rl.onnx_export import export_onnx
    d = tmp_path_factory.mktemp("onnx")
    kw = dict(fmt="beyondmimic", motion=clip[0], input_fps=60.0)
    return {"mujoco": export_onnx(RESULTS / "psp", d / "psp_beyondmimic.onnx", **kw),
            "shuffled": export_onnx(RESULTS / "psp", d / "psp_shuffled.onnx", joint_order=SHUFFLED, **kw)}


@pytest.fixture(scope="module")
def onnx_file(files):
    return files["mujoco"]


@pytest.fixture(scope="module")
def bundle():
    from pmx.rl.bundle import load_bundle
    return load_bundle(RESULTS / "psp")


SETTINGS = dict(trials=TRIALS, seed=0, fca_labels="any")


@pytest.fixture(scope="module")
def evaluators(files, clip, bundle):
    from pmx.eval.onnx_rollout import OnnxEvaluator
    from pmx.eval.rollout import CpuEvaluator, EvalSettings
    settings = EvalSettings(**SETTINGS)
    # the committed bundle predates env_config, so its exports record no settings: the bundle's serve
    return {"bundle": CpuEvaluator(bundle, clip[1], settings),
            "controller": OnnxEvaluator(files["mujoco"], None, settings, align="controller", bundle=bundle),
            "none_imu": OnnxEvaluator(files["mujoco"], clip[1], settings, align="none", base_velocity="imu",
                                      bundle=bundle),
            "shuffled": OnnxEvaluator(files["shuffled"], None, settings, align="controller", bundle=bundle)}


def _rewrite(src, dst, **meta):
    """A copy of an ONNX file with metadata entries replaced (None: removed)."""
    model = onnx.load(str(src))
    props = {p.key: p.value for p in model.metadata_props}
    for k, v in meta.items():
        if v is None:
            props.pop(k, None)
        else:
            props[k] = v
    del model.metadata_props[:]
    onnx.helper.set_model_props(model, props)
    onnx.save(model, str(dst))
    return dst


def _swapped_terms(src, dst, a, b):
    names = onnx.load(str(src)).metadata_props
    names = next(p.value for p in names if p.key == "observation_names").split(",")
    i, j = names.index(a), names.index(b)
    names[i], names[j] = names[j], names[i]
    return _rewrite(src, dst, observation_names=",".join(names))


def _state(ev, key=7):
    """A reset-noise state of the evaluator's scene, forwarded (sensors at the current state)."""
    import mujoco
    qpos, qvel = ev._init(jax.random.PRNGKey(key))
    d = ev.data
    mujoco.mj_resetData(ev.model, d)
    d.qpos[:], d.qvel[:] = np.asarray(qpos), np.asarray(qvel)
    d.qvel[3:6] += np.array([0.8, -0.5, 1.2])   # a base turning fast enough for omega x r to show
    mujoco.mj_forward(ev.model, d)
    return d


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


def test_observation_agrees_with_training_at_the_imu_and_differs_by_omega_cross_r_at_the_pelvis(evaluators):
    """On one state (reference of step t, a random last action): the evaluator's observation with the
    base velocity at the IMU site is the training env's (``pmx.sim.observations``, another
    implementation) once the exporter's index reorders it; at the pelvis (the controller's), only
    ``base_lin_vel`` differs, by the rigid-body omega x r to the IMU site; the pelvis velocity is the
    free joint's, rotated into the pelvis frame. In a file of another joint order the same numbers
    are in that order."""
    from pmx.eval.onnx_rollout import Alignment
    from pmx.rl.onnx_export import beyondmimic_to_pmx_index
    from pmx.sim import observations
    ev, ev_pelvis = evaluators["none_imu"], evaluators["controller"]
    d = _state(ev)
    view = ev._view()
    last = np.random.default_rng(1).normal(size=29).astype(np.float32)
    t = 40
    ref = ev.policy.run(np.zeros(160, np.float32), float(t))
    obs_imu = ev.obs_builder(ev.model, d, ref, Alignment.identity(), last)
    obs_pelvis = ev_pelvis.obs_builder(ev.model, d, ref, Alignment.identity(), last)
    terms = observations.policy_terms(True)
    idx = beyondmimic_to_pmx_index(terms)
    ctx = observations.context(view, ev._frame(t), ev.idx, ev.default, last, 0.0, 0.0)
    clean = observations.build(ctx, terms)
    np.testing.assert_allclose(obs_imu[idx], clean, atol=2e-5)
    layout = {n: slice(a, b) for n, a, b in ev.obs_builder.layout()}
    lin = layout["base_lin_vel"]
    rest = np.ones(160, bool)
    rest[lin] = False
    np.testing.assert_array_equal(obs_imu[rest], obs_pelvis[rest])
    omega = d.qvel[3:6]                                   # free joint: angular velocity in the pelvis frame
    r = ev.model.site(g1.IMU_SITE).pos                    # the IMU site in the pelvis frame
    np.testing.assert_allclose(obs_imu[lin] - obs_pelvis[lin], np.cross(omega, r), atol=1e-5)
    assert np.linalg.norm(np.cross(omega, r)) > 0.1
    pelvis_rot = d.xmat[ev.model.body(g1.ROOT_BODY).id].reshape(3, 3)
    np.testing.assert_allclose(obs_pelvis[lin], pelvis_rot.T @ d.qvel[:3], atol=1e-5)
    # the joint order: a shuffled file's observation is the same numbers, per-joint entries shuffled
    shuffled = evaluators["shuffled"]
    perm = [g1.JOINT_NAMES.index(n) for n in SHUFFLED]
    ref_s = shuffled.policy.run(np.zeros(160, np.float32), float(t))
    obs_s = shuffled.obs_builder(ev.model, d, ref_s, Alignment.identity(), last[perm])
    for name, sl in layout.items():
        a, b = obs_pelvis[sl], obs_s[sl]
        if name in ("command",):
            a = np.concatenate([a[:29][perm], a[29:][perm]])
        elif name in ("joint_pos", "joint_vel", "actions"):
            a = a[perm]
        np.testing.assert_array_equal(a, b, err_msg=name)


def test_the_observation_uses_nothing_of_training(evaluators, monkeypatch):
    """With every term function of ``pmx.sim.observations`` (and ``build`` and the noise) broken, the
    evaluator still builds its observations and noise; its module imports neither that module nor
    the exporter (which does)."""
    import inspect

    from pmx.eval import onnx_rollout
    from pmx.eval.onnx_rollout import Alignment
    from pmx.sim import observations

    def broken(*a, **k):
        raise AssertionError("pmx.sim.observations used")
    for k in list(observations.OBS_FNS):
        monkeypatch.setitem(observations.OBS_FNS, k, broken)
    for name in ("build", "noise_vector", "noise_draws", "layout", "context"):
        monkeypatch.setattr(observations, name, broken)
    ev = evaluators["controller"]
    d = _state(ev, 3)
    obs = ev.obs_builder(ev.model, d, ev.policy.run(np.zeros(160, np.float32), 5.0), Alignment.identity(),
                         np.zeros(29, np.float32))
    assert obs.shape == (160,) and np.isfinite(obs).all()
    assert np.asarray(ev._noise_table(jax.random.PRNGKey(2))).shape == (ev.num_frames - 1, 160)
    imported = set()
    for line in inspect.getsource(onnx_rollout).splitlines():
        words = line.split()
        if words[:1] == ["import"]:
            imported.add(words[1])
        elif words[:1] == ["from"] and "import" in words:
            imported |= {words[1]} | {f"{words[1]}.{w.strip(',')}" for w in words[words.index("import") + 1:]}
    assert "pmx.eval.rollout" in imported   # the parsing sees the imports
    assert not imported & {"pmx.sim.observations", "pmx.rl.onnx_export", "pmx.sim.quantities"}, imported


def test_noise_draws_are_the_bundle_paths(evaluators):
    """The evaluator's noise rows (BeyondMimic's widths, its own table) are ``pmx.eval policy``'s
    draws for the same trial key, number for number (in the canonical layout: robot joint order)."""
    key = jax.random.fold_in(jax.random.PRNGKey(0), 1)
    mine = np.asarray(evaluators["controller"]._noise_table(key))
    theirs = np.asarray(evaluators["bundle"]._noise_table(key))
    assert mine.shape == theirs.shape == (367, 160)
    np.testing.assert_array_equal(mine, theirs)
    assert np.abs(mine).max() > 0.4


# a run's settings unlike the defaults: other noise widths (one term without noise), another solver
RUN_CFG = dataclasses.replace(
    config.default(),
    noise=dataclasses.replace(config.default().noise, base_lin_vel=0.3, joint_pos_rel=0.0, joint_vel_rel=0.8),
    scene=dataclasses.replace(config.default().scene, iterations=4, ls_iterations=7))


def test_the_settings_and_noise_widths_are_the_files(onnx_file, evaluators, clip, bundle, tmp_path):
    """A file that records its run's settings (``pmx_env_config``, as pmx's exporter writes them) is
    evaluated under them: its scene's solver, and noise rows with its widths, number for number the
    bundle path's under the same settings (the evaluator's own table, widths read from the
    ``NoiseConfig``, none recomputed); the default widths give other rows."""
    from pmx.eval.onnx_rollout import OnnxEvaluator
    from pmx.eval.rollout import CpuEvaluator, EvalSettings
    from pmx.rl.onnx_metadata import ENV_CONFIG_KEY, env_config_entry
    recorded = _rewrite(onnx_file, tmp_path / "recorded.onnx", **env_config_entry(config.to_record(RUN_CFG)))
    settings = EvalSettings(**SETTINGS)
    ev = OnnxEvaluator(recorded, clip[1], settings, bundle=bundle)   # the file's own settings come first
    assert ev.run_cfg == RUN_CFG and ev.cfg_source == f"the file's {ENV_CONFIG_KEY}"
    assert (ev.model.opt.iterations, ev.model.opt.ls_iterations) == (4, 7)
    assert evaluators["controller"].model.opt.iterations == config.default().scene.iterations != 4
    key = jax.random.fold_in(jax.random.PRNGKey(0), 1)
    mine = np.asarray(ev._noise_table(key))
    np.testing.assert_array_equal(mine, np.asarray(CpuEvaluator(bundle, clip[1], settings, cfg=RUN_CFG)._noise_table(key)))
    layout = {n: slice(a, b) for n, a, b in ev.obs_builder.layout()}
    assert np.abs(mine[:, layout["base_lin_vel"]]).max() <= 0.3 < np.abs(mine[:, layout["joint_vel"]]).max() <= 0.8
    assert not mine[:, layout["joint_pos"]].any() and not mine[:, layout["command"]].any()
    assert not np.array_equal(mine, np.asarray(evaluators["controller"]._noise_table(key)))


def test_a_file_without_settings_is_refused_unless_they_are_passed(onnx_file, bundle, tmp_path, capsys):
    """The committed bundle's export records no settings: without ``cfg`` or ``bundle`` the evaluator
    refuses it naming the file and the flags, and ``pmx.eval onnx`` exits 2 with that one line;
    ``--env-config`` takes 'default' or a JSON file holding a record (whole, or under ``env_config``)."""
    import json

    from pmx.eval.__main__ import main
    from pmx.eval.onnx_rollout import OnnxEvaluator, env_config_arg
    with pytest.raises(ValueError, match=r"records no environment settings .*--bundle RUN or --env-config") as e:
        OnnxEvaluator(onnx_file)
    assert str(onnx_file) in str(e.value)
    assert main(["onnx", "--onnx", str(onnx_file), "--trials", "1", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {onnx_file}: the file records no environment settings") and "\n" not in err
    assert env_config_arg("default") == config.default()
    whole, nested = tmp_path / "cfg.json", tmp_path / "policy.json"
    whole.write_text(json.dumps(config.to_record(RUN_CFG)))
    nested.write_text(json.dumps({"policy": "psp", "env_config": config.to_record(RUN_CFG)}))
    assert env_config_arg(str(whole)) == env_config_arg(str(nested)) == RUN_CFG
    (tmp_path / "bad.json").write_text(json.dumps({"noise": {"loud": 1.0}}))
    for spec, msg in ((tmp_path / "bad.json", "not an EnvConfig record"), (tmp_path / "none.json", "no such file")):
        with pytest.raises(ValueError, match=msg) as e:
            env_config_arg(str(spec))
        assert str(spec) in str(e.value)
    ev = OnnxEvaluator(onnx_file, cfg=RUN_CFG)
    assert ev.run_cfg == RUN_CFG and ev.cfg_source == "given"


def test_the_first_last_action_is_the_reset_runs_as_in_the_controller(evaluators):
    """``MotionOnnxPolicy::reset`` runs the file on a zero observation and ``getLastAction`` then returns
    that run's ``actions``: the first observation's ``actions`` term is it (far from 0), or 0 with
    ``reset_action="zero"`` (training's); later steps feed the last step's output."""
    ev = evaluators["controller"]
    _state(ev, 5)
    view, zeros = ev._view(), np.zeros(160, np.float32)
    acts = {n: slice(a, b) for n, a, b in ev.obs_builder.layout()}["actions"]
    first = ev._obs(view, 0, None, zeros)[acts]
    expected = ev.policy.run(zeros, 0.0)["actions"]
    np.testing.assert_array_equal(first, expected)
    assert np.sqrt(np.mean(expected ** 2)) > 0.5
    out = ev.policy.forward(ev._obs(view, 0, None, zeros))
    np.testing.assert_array_equal(ev._obs(view, 1, None, zeros)[acts], out)
    ev.reset_action = "zero"
    try:
        np.testing.assert_array_equal(ev._obs(view, 0, None, zeros)[acts], 0.0)
    finally:
        ev.reset_action = "controller"


def test_the_clip_rebuilt_from_the_file_is_the_motion_file(evaluators, clip):
    motion = clip[1]
    for name in ("controller", "shuffled"):   # the shuffled file's joint tables mapped back by name
        rebuilt = evaluators[name].motion
        assert rebuilt.num_frames == motion.num_frames
        np.testing.assert_allclose(rebuilt.body_pos_w, motion.body_pos_w, atol=1e-4)
        np.testing.assert_allclose(rebuilt.joint_pos, motion.joint_pos, atol=1e-6)
        np.testing.assert_allclose(rebuilt.joint_vel, motion.joint_vel, atol=1e-2)
        assert (rebuilt.foot_contact == motion.foot_contact).mean() > 0.99


@pytest.fixture(scope="module")
def results(evaluators):
    return {k: ev.evaluate(progress=False) for k, ev in evaluators.items()}


def test_a_file_in_another_joint_order_evaluates_to_the_same_result(results):
    """The shuffled export, mapped by its ``joint_names``, gives the same trials as the MuJoCo-order
    one: every metric of every trial equal (the same actions to the bit, the same noise)."""
    a, b = results["controller"]["trials"], results["shuffled"]["trials"]
    assert len(a) == len(b) == TRIALS
    for x, y in zip(a, b):
        assert x.keys() == y.keys()
        np.testing.assert_equal(x, y)
    assert results["controller"]["summary"]["SR"] == 1.0


def test_action_agreement_with_the_bundle(onnx_file, files, bundle, clip):
    """On the states of the bundle's own noiseless rollout, a right file's actions are the bundle's
    to float precision with the base velocity where training read it (measured 3.3e-6), in either
    joint order; at the pelvis they differ by the omega x r input (measured up to 0.08)."""
    from pmx.eval.onnx_rollout import action_agreement
    for f in files.values():
        r = action_agreement(f, bundle, clip[1])
        assert r["steps"] == clip[1].num_frames - 1 and r["max_abs"] < 1e-4, (f, r["max_abs"])
    r = action_agreement(onnx_file, bundle, clip[1], steps=150, base_velocity="pelvis")
    assert 1e-3 < r["max_abs"] < 0.3


def test_a_file_whose_term_order_is_not_its_metadatas_fails_the_checks(onnx_file, bundle, clip, tmp_path, monkeypatch,
                                                                       capsys):
    """Three files whose graph expects another layout than their metadata claims: base_lin_vel and
    base_ang_vel swapped in ``observation_names`` (same sizes: only the layout is wrong), joint_pos
    and joint_vel swapped, and a graph exported with the 6D anchor orientation left in pmx's element
    order (what an evaluator built on pmx's own conventions cannot see). Each fails the action
    agreement with the bundle by orders of magnitude; the swapped files also fail tracking (every
    trial falls early) where the right file succeeds (``test_onnx_rollout_tracks_...``); with
    ``--bundle``, ``pmx.eval onnx`` exits with status 1."""
    from pmx.eval.onnx_rollout import OnnxEvaluator, action_agreement
    from pmx.eval.rollout import EvalSettings
    from pmx.rl import onnx_export
    bad = {"base": _swapped_terms(onnx_file, tmp_path / "base.onnx", "base_lin_vel", "base_ang_vel"),
           "joints": _swapped_terms(onnx_file, tmp_path / "joints.onnx", "joint_pos", "joint_vel")}
    with monkeypatch.context() as m:
        m.setattr(onnx_export, "sixd_permutation", lambda: np.arange(6))
        bad["6d"] = onnx_export.export_onnx(RESULTS / "psp", tmp_path / "sixd.onnx", fmt="beyondmimic",
                                            motion=clip[0], input_fps=60.0)
    for name, f in bad.items():
        r = action_agreement(f, bundle, clip[1], steps=100)
        assert r["max_abs"] > 0.2, (name, r["max_abs"])
    settings = EvalSettings(**SETTINGS)
    for name in ("base", "joints"):
        out = OnnxEvaluator(bad[name], None, settings, bundle=bundle).evaluate(progress=False)
        assert out["summary"]["SR"] == 0.0 and out["summary"]["MC"] < 0.5, (name, out["summary"])
    # the command: the agreement line says FAILED and the exit status is 1
    from pmx.eval.__main__ import main
    assert main(["onnx", "--onnx", str(bad["6d"]), "--bundle", str(RESULTS / "psp"), "--trials", "1",
                 "--quiet", "--fca-labels", "any"]) == 1
    assert "FAILED (more than 0.001" in capsys.readouterr().out


def test_onnx_rollout_tracks_the_clip_as_the_bundle_does(results):
    """Same seeded trials: the same successes and completion; per-trial errors within 1 cm (RPE,
    WMPJPE) and 0.005 rad (MJAE) of the bundle path with the base velocity at the IMU site and no
    alignment (measured on these two trials: 2.1 mm, 1.6 mrad; what differs: the file's 3-decimal
    gains and action scales, velocities of the current state where the bundle path reads MuJoCo's
    sensors, computed before the last substep, the controller's first last-action, the 6D noise
    order), and within 2 cm / 0.01 rad with the controller's alignment and the base velocity at the
    pelvis (measured: 5.3 mm, 4 mrad)."""
    base = results["bundle"]["trials"]
    for mode, tol_m, tol_rad in (("none_imu", 0.01, 0.005), ("controller", 0.02, 0.01)):
        for b, o in zip(base, results[mode]["trials"]):
            assert o["success"] == b["success"] and o["MC"] == b["MC"], mode
            for k in ("RPE", "WMPJPE"):
                assert abs(o[k] - b[k]) < tol_m, (mode, k, o[k], b[k])
            assert abs(o["MJAE"] - b["MJAE"]) < tol_rad, (mode, o["MJAE"], b["MJAE"])
    assert results["bundle"]["summary"]["SR"] == 1.0
    s = results["controller"]["summary"]
    assert s["contact_labels"] == "geometry" and s["base_velocity"] == "pelvis"
    assert results["none_imu"]["summary"]["base_velocity"] == "imu"
    assert 0.0 < s["base_lin_vel_gap_rms"] <= s["base_lin_vel_gap_max"] < 1.0   # m/s, along the states


def test_files_that_are_not_beyondmimic_layout_are_refused(tmp_path):
    from pmx.eval.onnx_rollout import OnnxEvaluator
    from pmx.rl.onnx_export import export_onnx
    plain = export_onnx(RESULTS / "psp", tmp_path / "policy.onnx")   # pmx layout: obs -> actions only
    with pytest.raises(ValueError, match="not a BeyondMimic-layout policy"):
        OnnxEvaluator(plain)
    with pytest.raises(FileNotFoundError, match="no such ONNX file"):
        OnnxEvaluator(tmp_path / "missing.onnx")


def test_bad_metadata_is_an_error_naming_the_file_and_the_problem(onnx_file, tmp_path):
    from pmx.eval.onnx_rollout import OnnxEvaluator
    names = list(g1.JOINT_NAMES)
    terms = onnx.load(str(onnx_file)).metadata_props
    terms = next(p.value for p in terms if p.key == "observation_names").split(",")
    cases = {
        "no_anchor": ({"anchor_body_name": None}, r"metadata lacks \['anchor_body_name'\]"),
        "unknown_joint": ({"joint_names": ",".join(["left_tail_joint"] + names[1:])},
                          r"joint_names \['left_tail_joint'\] are not joints of the G1 model"),
        "twice": ({"joint_names": ",".join([names[1]] + names[1:])}, r"name \['left_hip_roll_joint'\] more than once"),
        "short": ({"default_joint_pos": "0.1,0.2"}, r"29 joint_names but \{'default_joint_pos': 2\} entries"),
        "dim": ({"observation_names": ",".join(t for t in terms if t != "base_lin_vel"),
                 "observation_history_lengths": ",".join(["1.000"] * (len(terms) - 1))},
                r"the obs input has 160 entries, the observation_names .* add up to 157"),
        "term": ({"observation_names": ",".join(["projected_gravity" if t == "base_lin_vel" else t for t in terms])},
                 r"observation terms \['projected_gravity'\] are not BeyondMimic's policy terms"),
        "history": ({"observation_history_lengths": ",".join(["2.000"] * len(terms))}, "builds one step of each"),
        "anchor": ({"anchor_body_name": "head_link"}, "anchor_body_name 'head_link' is not among body_names"),
    }
    for name, (meta, msg) in cases.items():
        f = _rewrite(onnx_file, tmp_path / f"{name}.onnx", **meta)
        with pytest.raises(ValueError, match=msg) as e:
            OnnxEvaluator(f, cfg=config.default())
        assert str(f) in str(e.value), name
