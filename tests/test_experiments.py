"""The experiment runners (``experiments.runner``, ``experiments.table5``, ``experiments.table3``): the
skip/stamp logic on tiny commands, config validation, the table.json writer on hand-made evaluation
results, and ``pmx.eval policy``'s ``--ground-truth`` judging (plain CPU MuJoCo, no MJX compile)."""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from experiments import table3, table5
from experiments.runner import (STAMP, ConfigError, DeadlineReached, Runner, StageError, Unit, check_config, code_version,
                                continued, is_done, load_config, main_wrapper, stamped_spec, write_stamp)

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable


def _writer(path: Path, text: str) -> list[str]:
    return [PY, "-c", f"import pathlib; pathlib.Path({str(path)!r}).write_text({text!r})"]


def _checkpoints_on_sigterm(saved: Path, sleep_s: float) -> list[str]:
    """A command that sleeps and, on SIGTERM, writes ``saved`` (its "checkpoint") and exits 130."""
    script = ("import signal, sys, time, pathlib\n"
              f"signal.signal(signal.SIGTERM, lambda *a: (pathlib.Path({str(saved)!r}).write_text('ckpt'), "
              f"sys.exit(130)))\ntime.sleep({sleep_s})\n")
    return [PY, "-c", script]


def _runner(tmp_path, **kw):
    lines = []
    return Runner("test", tmp_path, log=lines.append, **kw), lines


def test_a_stamped_unit_is_skipped_and_an_unstamped_one_runs(tmp_path):
    runner, lines = _runner(tmp_path)
    out = tmp_path / "u"
    ran = []
    unit = Unit("a.one", "a", out, lambda r: ran.append(r) or [_writer(out / "x.txt", "1")])
    runner.run([unit])
    assert (out / "x.txt").read_text() == "1" and is_done(out) and ran == [False]
    # a second run: the stamp is there, the commands are not even asked for
    (out / "x.txt").write_text("kept")
    runner.run([unit])
    assert ran == [False] and (out / "x.txt").read_text() == "kept"
    assert any("skipped" in line for line in lines)
    assert not any("other code" in line for line in lines)
    # a stamp of other code is reused, with a note naming both versions
    rec = json.loads((out / STAMP).read_text())
    assert rec["code"] == code_version() and len(rec["code"]) == 12
    (out / STAMP).write_text(json.dumps({**rec, "code": "0123456789ab"}))
    runner.run([unit])
    assert ran == [False] and f"made by other code (pmx 0123456789ab, this is {code_version()}" in lines[-1]
    # without the stamp it runs again
    (out / STAMP).unlink()
    runner.run([unit])
    assert ran == [False, False] and (out / "x.txt").read_text() == "1"


def test_an_interrupted_unit_is_redone_from_scratch(tmp_path):
    """Partial output of a non-resumable unit (no stamp) is removed, never taken as done."""
    runner, _ = _runner(tmp_path)
    out = tmp_path / "u"
    out.mkdir()
    (out / "partial.npz").write_text("half a file")
    runner.run([Unit("c.retarget", "c", out, lambda r: [_writer(out / "whole.npz", "ok")])])
    assert not (out / "partial.npz").exists() and (out / "whole.npz").read_text() == "ok" and is_done(out)


def test_a_resumable_unit_with_a_checkpoint_resumes(tmp_path):
    runner, _ = _runner(tmp_path)
    out = tmp_path / "train"
    (out / "checkpoints" / "3").mkdir(parents=True)
    flags = []
    unit = Unit("b.est", "b", out, lambda r: flags.append(r) or [_writer(out / "done", "y")], resumable=True,
                has_checkpoint=table5.has_checkpoint)
    runner.run([unit])
    assert flags == [True] and (out / "checkpoints" / "3").is_dir() and is_done(out)
    # a resumable unit stopped before its first checkpoint starts again from an empty folder
    out2 = tmp_path / "train2"
    (out2 / "checkpoints").mkdir(parents=True)
    (out2 / "config.json").write_text("{}")
    flags2 = []
    runner.run([Unit("b.est2", "b", out2, lambda r: flags2.append(r) or [_writer(out2 / "done", "y")],
                     resumable=True, has_checkpoint=table5.has_checkpoint)])
    assert flags2 == [False] and not (out2 / "config.json").exists()


def test_a_failing_command_names_the_unit_and_its_log_and_leaves_no_stamp(tmp_path):
    runner, _ = _runner(tmp_path)
    out = tmp_path / "u"
    bad = [PY, "-c", "import sys; print('the reason'); sys.exit(7)"]
    with pytest.raises(StageError) as e:
        runner.run([Unit("d.policy.gt_psp", "d", out, lambda r: [bad])])
    msg = str(e.value)
    assert "d.policy.gt_psp" in msg and "status 7" in msg and "the reason" in msg
    assert str(tmp_path / "logs" / "d.policy.gt_psp.log") in msg
    assert not is_done(out)
    # a unit whose commands cannot even be built (a previous stage's output is missing) is a named error
    def missing(resume):
        raise FileNotFoundError("runs/x/data: no sequence of the test subject 'S04'")
    with pytest.raises(StageError, match=r"c.retarget.gt failed before its commands: .*S04"):
        runner.run([Unit("c.retarget.gt", "c", tmp_path / "c", missing)])
    # the wrapper turns it into exit status 1
    assert main_wrapper("test", lambda: runner.run_unit(Unit("x", "x", tmp_path / "x", lambda r: [bad]))) == 1


def test_the_deadline_stops_a_command_with_sigterm_and_leaves_no_stamp(tmp_path):
    runner, _ = _runner(tmp_path, deadline_s=0.5)
    out = tmp_path / "u"
    with pytest.raises(DeadlineReached):
        runner.run([Unit("d.policy", "d", out, lambda r: [_checkpoints_on_sigterm(out / "saved", 30)], resumable=True,
                         has_checkpoint=lambda o: (o / "saved").exists())])
    assert (out / "saved").read_text() == "ckpt" and not is_done(out)


def test_only_selects_units_by_glob_or_stage(tmp_path):
    runner, _ = _runner(tmp_path)
    units = [Unit(n, s, tmp_path / n, lambda r, n=n: [_writer(tmp_path / n / "f", n)])
             for n, s in (("a.data", "data"), ("d.policy.gt_psp", "policies"), ("d.policy.gt_beyondmimic", "policies"))]
    runner.run(units, only=["d.*psp"])
    assert [is_done(u.out) for u in units] == [False, True, False]
    runner.run(units, only=["data"])
    assert [is_done(u.out) for u in units] == [True, True, False]


def test_config_errors_name_the_file(tmp_path):
    good = json.loads((ROOT / "experiments" / "table5_cpu.json").read_text())
    path = tmp_path / "cfg.json"

    def err(cfg) -> str:
        path.write_text(json.dumps(cfg))
        with pytest.raises(ConfigError) as e:
            load_config(path, table5.SCHEMA, table5.STAGES)
        assert str(path) in str(e.value)
        return str(e.value)

    missing = json.loads(json.dumps(good))
    del missing["policy"]["num_envs"]
    assert "policy.num_envs" in err(missing) and "missing" in err(missing)
    extra = dict(good, epochs=3)
    assert "unknown key" in err(extra) and "epochs" in err(extra)
    assert "unknown stage" in err(dict(good, stages=["data", "polices"])) and "polices" in err(dict(good, stages=["polices"]))
    wrong = json.loads(json.dumps(good))
    wrong["eval"]["trials"] = "10"
    assert "eval.trials must be int" in err(wrong)
    wrong["eval"]["trials"] = True   # a bool is not an int here
    assert "eval.trials" in err(wrong)
    path.write_text("{not json")
    with pytest.raises(ConfigError, match="not valid JSON"):
        load_config(path, table5.SCHEMA, table5.STAGES)
    with pytest.raises(ConfigError, match="no such config"):
        load_config(tmp_path / "nope.json", table5.SCHEMA, table5.STAGES)
    # table3's rows are checked against the estimator's ablations
    with pytest.raises(ConfigError, match="unknown ablation 'no_fcam'"):
        table3.check_rows([["full", 0], ["no_fcam", 0]], "t3.json")
    with pytest.raises(ConfigError, match="listed twice"):
        table3.check_rows([["full", 0], ["full", 0]], "t3.json")


def test_the_shipped_configs_are_valid():
    for name in ("table5_cpu", "table5_gpu", "table5_gpu_seed1", "table5_gpu_1200"):
        cfg = load_config(ROOT / "experiments" / f"{name}.json", table5.SCHEMA, table5.STAGES)
        units = table5.build_units(cfg, Path("/tmp/out"), Path("/tmp/res"))
        kinds = cfg["policy"]["kinds"]
        upstream = 1 + 4 + 3 + 1 if "data" in cfg["stages"] else 0   # data, 2 x (train, infer), 3 retargets, compare
        assert len(units) == upstream + 2 * 3 * len(kinds) + 1    # ..., policies and evaluations, the table
        assert len({u.out for u in units}) == len(units)          # every unit owns its folder
    # the continuation and the second seed train as the committed seed-0 policies did
    base, *others = (json.loads((ROOT / "experiments" / f"{n}.json").read_text())
                     for n in ("table5_gpu", "table5_gpu_1200", "table5_gpu_seed1"))
    for other in others:
        assert other["policy"]["extra_args"] == base["policy"]["extra_args"] == ["--advantage", "brax"]
        assert other["eval"] == base["eval"] and other["labels"] == base["labels"]
    every = {"full", "no_pressure", "no_spe", "no_tcam", "frappe_baseline"}
    for name, ablations in (("table3_cpu", every), ("table3_gpu", every), ("table3_headline", {"full", "no_pressure"})):
        cfg = load_config(ROOT / "experiments" / f"{name}.json", table3.SCHEMA, table3.STAGES)
        rows = table3.check_rows(cfg["rows"], name)
        assert {ab for ab, _ in rows} == ablations
        assert len(table3.build_units(cfg, rows, Path("/tmp/o"), Path("/tmp/r"))) == 1 + 2 * len(rows) + 1
    # the headline config's rows are table3_gpu.json's own (same units, so the two share their runs)
    gpu3, head = (json.loads((ROOT / "experiments" / f"{n}.json").read_text()) for n in ("table3_gpu", "table3_headline"))
    assert all(r in gpu3["rows"] for r in head["rows"]) and head["estimator"] == gpu3["estimator"]
    assert head["data"] == gpu3["data"] and head["out"] == gpu3["out"]
    gpu = json.loads((ROOT / "experiments" / "table5_gpu.json").read_text())
    assert gpu["policy"]["num_envs"] >= 2048 and gpu["eval"]["trials"] >= 10 and gpu["data"]["motions"] == "all"
    check_config(gpu, table5.SCHEMA, table5.STAGES, "gpu")


def test_a_policy_unit_goes_on_from_its_portable_state_on_a_fresh_machine(tmp_path):
    """Every policy training exports its portable state; a run folder without checkpoints (a fresh
    machine, the state carried) starts from it, one with checkpoints resumes them."""
    cfg = load_config(ROOT / "experiments" / "table5_gpu.json", table5.SCHEMA, table5.STAGES)
    units = {u.name: u for u in table5.build_units(cfg, tmp_path, tmp_path / "res") if u.stage == "policies"}
    assert len(units) == 6
    u = units["d.policy.no_pressure_psp"]
    port = tmp_path / "portable" / "no_pressure_psp.npz"
    fresh = [str(a) for a in u.commands(False)[0]]
    assert fresh[fresh.index("--export-portable") + 1] == str(port)
    assert "--resume-portable" not in fresh and "--resume" not in fresh
    port.write_bytes(b"state")
    carried = [str(a) for a in u.commands(False)[0]]
    assert carried[carried.index("--resume-portable") + 1] == str(port) and "--resume" not in carried
    resumed = [str(a) for a in u.commands(True)[0]]
    assert "--resume" in resumed and "--resume-portable" not in resumed
    other = [str(a) for a in units["d.policy.no_pressure_beyondmimic"].commands(False)[0]]
    assert "--resume-portable" not in other   # each policy its own state


def test_policy_units_train_under_the_configs_impl_and_the_runner_flag_overrides_it(tmp_path, monkeypatch):
    """``policy.impl`` reaches every policy unit's ``pmx.train_policy`` as ``--impl`` and is part of the
    unit's spec (a stamp made under another implementation is not reused); an unknown value is a config
    error; ``python -m experiments.table5 --impl`` replaces the config's."""
    cfg = load_config(ROOT / "experiments" / "table5_cpu.json", table5.SCHEMA, table5.STAGES)
    assert cfg["policy"]["impl"] == "auto"
    for impl in ("auto", "jax", "warp"):
        cfg["policy"]["impl"] = impl
        units = [u for u in table5.build_units(cfg, tmp_path, tmp_path / "res") if u.stage == "policies"]
        assert len(units) == 6
        for u in units:
            argv = [str(a) for a in u.commands(False)[0]]
            assert argv[argv.index("--impl") + 1] == impl and argv.count("--impl") == 1
            assert u.spec["policy"]["impl"] == impl
    cfg["policy"]["impl"] = "cuda"
    with pytest.raises(ConfigError, match="policy.impl must be one of auto, jax, warp, got 'cuda'"):
        table5.build_units(cfg, tmp_path, tmp_path / "res")
    seen = []
    monkeypatch.setattr(table5, "build_units", lambda cfg, out, res: seen.append(cfg["policy"]["impl"]) or [])
    config_file = ROOT / "experiments" / "table5_cpu.json"
    assert table5.main(["--config", str(config_file), "--out", str(tmp_path / "o"), "--impl", "warp"]) == 0
    assert table5.main(["--config", str(config_file), "--out", str(tmp_path / "o")]) == 0
    assert seen == ["warp", "auto"]


def _result(path: Path, reference: str, policy: str, clips: dict[str, tuple], trials: int) -> Path:
    """A hand-made `pmx.eval policy` result: clips name -> (duration_s, SR, WMPJPE_gt, FCA_gt)."""
    from pmx.eval.metrics import duration_weighted
    motions = {}
    for name, (dur, sr, wg, fg) in clips.items():
        s = {"n_trials": trials, "SR": sr, "MC": 1.0, "FCA": 0.5, "RPE": 0.1, "RPE_raw": 0.1, "RVE": 0.2,
             "RVE_raw": 0.2, "WMPJPE": 0.05, "WMPJPE_raw": 0.05, "MJAE": 0.3, "MJAE_raw": 0.3, "PMPJPE": 0.04,
             "PMPJPE_raw": 0.04, "WMPJPE_gt": wg, "WMPJPE_gt_raw": wg, "FCA_gt": fg}
        motions[f"motions/x/{name}.npz"] = {"name": name, "duration_s": dur, "summary": s}
    agg = duration_weighted([m["summary"] for m in motions.values()], [m["duration_s"] for m in motions.values()])
    path.write_text(json.dumps({"policy": policy, "reference": reference, "motions": motions,
                                "aggregate": {"summary": agg}}))
    return path


def test_table_json_on_hand_made_results(tmp_path):
    a = _result(tmp_path / "a.json", "FRAPPE++", "psp", {"hop": (1.0, 1.0, 0.10, 0.9), "squat": (3.0, 0.5, 0.20, None)}, 4)
    b = _result(tmp_path / "b.json", "FRAPPE++", "beyondmimic", {"hop": (1.0, 0.0, 0.30, 0.6), "squat": (3.0, 0.0, 0.40, 0.2)}, 4)
    out = table5.write_table_json([a, b], tmp_path / "t" / "table.json", {"FRAPPE++": "full"})
    assert json.loads((tmp_path / "t" / "table.json").read_text()) == out
    e = {x["policy"]: x for x in out["entries"]}
    assert set(e) == {"psp", "beyondmimic"} and e["psp"]["source"] == "full"
    assert e["psp"]["n_trials"] == 8 and e["psp"]["n_clips"] == 2 and e["psp"]["trials_per_clip"] == [4]
    m = e["psp"]["metrics"]
    assert m["SR"] == pytest.approx((1.0 * 1 + 0.5 * 3) / 4)            # duration-weighted
    assert m["WMPJPE_gt"] == pytest.approx((0.10 + 0.20 * 3) / 4)
    assert m["FCA_gt"] == pytest.approx(0.9)                             # the clip with labels only
    assert e["beyondmimic"]["metrics"]["FCA_gt"] == pytest.approx((0.6 + 0.2 * 3) / 4)
    assert e["psp"]["per_clip"]["squat"]["FCA_gt"] is None and set(out["columns"]) >= {"WMPJPE_gt", "FCA_gt"}
    # the paper's table shows the ground-truth columns, marks included (higher FCA_gt, lower WMPJPE_gt)
    from pmx.eval import table
    rows = table.build_rows([a, b], mode="aggregate")
    text = table.format_table(rows, "text")
    assert "WMPJPE_gt" in text and "FCA_gt" in text
    marks = table.rank_marks(rows)
    i_psp = [r["policy"] for r in rows].index("PSP")
    assert marks[i_psp]["WMPJPE_gt"] == 1 and marks[i_psp]["FCA_gt"] == 1 and marks[1 - i_psp]["SR"] == 0
    # results without ground-truth values keep the paper's eight columns
    plain = json.loads(a.read_text())
    for c in plain["motions"].values():
        for k in ("WMPJPE_gt", "WMPJPE_gt_raw", "FCA_gt"):
            c["summary"].pop(k)
    del plain["aggregate"]
    (tmp_path / "p.json").write_text(json.dumps(plain))
    assert "FCA_gt" not in table.format_table(table.build_rows([tmp_path / "p.json"]), "text")
    with pytest.raises(ValueError, match="no 'motions'"):
        (tmp_path / "bad.json").write_text("{}")
        table5.write_table_json([tmp_path / "bad.json"], tmp_path / "t2.json", {})


def test_ground_truth_judging_of_the_same_clip_equals_the_reference_metrics(tmp_path):
    """``--ground-truth`` with the reference itself: WMPJPE_gt is WMPJPE trial by trial, FCA_gt is FCA
    (labels accepted with fca_labels "any"); a clip name without a ground truth, or another frame
    count, is a named error."""
    from pmx.eval.library_eval import evaluate_library
    from pmx.eval.reference_bundle import reference_following_bundle
    from pmx.eval.rollout import EvalSettings
    from pmx.motion import default_motion
    from pmx.motion.library import load_library
    from pmx.rl.bundle import load_bundle
    (tmp_path / "ref").mkdir()
    (tmp_path / "gt").mkdir()
    (tmp_path / "short").mkdir()
    motion = default_motion(duration=0.3)
    lib = load_library([motion.save(tmp_path / "ref" / "clip.npz")], progress=False)
    gt = load_library([motion.save(tmp_path / "gt" / "clip.npz")], progress=False)
    bundle_dir = tmp_path / "policy"
    reference_following_bundle(bundle_dir, motion=lib.motions[0])
    bundle = load_bundle(bundle_dir)
    settings = EvalSettings(trials=2, seed=1, fca_labels="any")
    out = evaluate_library(bundle, lib, settings, report=None, ground_truth=gt)
    clip = next(iter(out["motions"].values()))
    for t in clip["trials"]:
        assert t["WMPJPE_gt_raw"] == t["WMPJPE_raw"] and t["FCA_gt"] == t["FCA"]
    assert clip["summary"]["WMPJPE_gt"] == pytest.approx(clip["summary"]["WMPJPE"])
    assert out["aggregate"]["summary"]["FCA_gt"] == pytest.approx(clip["summary"]["FCA"])
    # geometry-derived labels are not the human's: FCA_gt is n/a under the paper's rule
    human_only = evaluate_library(bundle, lib, EvalSettings(trials=1, seed=1), report=None, ground_truth=gt)
    assert next(iter(human_only["motions"].values()))["summary"]["FCA_gt"] is None
    other = load_library([default_motion(duration=0.3).save(tmp_path / "gt" / "other.npz")], progress=False)
    with pytest.raises(ValueError, match=r"no ground-truth clip named \['clip'\]"):
        evaluate_library(bundle, lib, settings, report=None, ground_truth=other)
    short = load_library([default_motion(duration=0.2).save(tmp_path / "short" / "clip.npz")], progress=False)
    with pytest.raises(ValueError, match="clip clip: the ground-truth motion has"):
        evaluate_library(bundle, lib, settings, report=None, ground_truth=short)
    assert np.isfinite(clip["summary"]["WMPJPE_gt_raw"])


def test_a_stamped_unit_made_with_other_settings_is_an_error_not_reused(tmp_path):
    runner, _ = _runner(tmp_path)
    out = tmp_path / "est"
    unit = lambda spec: Unit("b.estimator.full_s0", "estimators", out,   # noqa: E731
                             lambda r: [_writer(out / "w", "1")], spec=spec)
    runner.run([unit({"preset": "cpu", "epochs": 40})])
    runner.run([unit({"preset": "cpu", "epochs": 40})])        # same settings: skipped
    with pytest.raises(StageError, match=r"other settings \(epochs: 40 there, 2 here\).*delete it"):
        runner.run([unit({"preset": "cpu", "epochs": 2})])
    assert (out / "w").read_text() == "1" and is_done(out)


def test_parallel_jobs_run_units_of_a_stage_together_and_keep_their_order_constraints(tmp_path):
    """--jobs 2: two 2-second units of one stage overlap in time; a unit that needs another starts
    after it; the next stage starts after the whole stage; GPU memory is taken on demand (no process preallocates 75 %)."""
    env = {k: v for k, v in os.environ.items() if k != "XLA_PYTHON_CLIENT_PREALLOCATE"}
    runner, _ = _runner(tmp_path, jobs=2, env=env)
    assert runner.env["XLA_PYTHON_CLIENT_PREALLOCATE"] == "false"

    def timed(name):
        f = tmp_path / name / "t"
        script = ("import time, pathlib; t0 = time.time(); time.sleep(2.0); "
                  f"pathlib.Path({str(f)!r}).write_text(f'{{t0}} {{time.time()}}')")
        return lambda r: [[PY, "-c", script]]
    units = [Unit("d.a", "d", tmp_path / "d.a", timed("d.a")), Unit("d.b", "d", tmp_path / "d.b", timed("d.b")),
             Unit("d.c", "d", tmp_path / "d.c", timed("d.c"), needs=("d.a",)),
             Unit("e.x", "e", tmp_path / "e.x", timed("e.x"))]
    runner.run(units)
    span = {u.name: tuple(map(float, (u.out / "t").read_text().split())) for u in units}
    assert span["d.a"][0] < span["d.b"][1] and span["d.b"][0] < span["d.a"][1]   # overlapped
    assert span["d.c"][0] >= span["d.a"][1]                                     # after what it needs
    assert span["e.x"][0] >= max(span[n][1] for n in ("d.a", "d.b", "d.c"))     # stage barrier
    assert all(is_done(u.out) for u in units)


def test_a_failing_parallel_unit_stops_the_others_and_is_the_reported_error(tmp_path):
    runner, _ = _runner(tmp_path, jobs=2)
    slow_out = tmp_path / "slow"
    bad = [PY, "-c", "import sys, time; time.sleep(0.5); sys.exit(5)"]
    t0 = time.monotonic()
    with pytest.raises(StageError, match=r"d.bad failed: .*status 5"):
        runner.run([Unit("d.slow", "d", slow_out, lambda r: [_checkpoints_on_sigterm(slow_out / "saved", 60)]),
                    Unit("d.bad", "d", tmp_path / "bad", lambda r: [bad]),
                    Unit("d.later", "d", tmp_path / "later", lambda r: [_writer(tmp_path / "later" / "f", "x")])])
    assert time.monotonic() - t0 < 30
    assert (slow_out / "saved").read_text() == "ckpt" and not is_done(slow_out)
    assert not (tmp_path / "later").exists()   # not started after the failure


def test_reference_quality_against_hand_computations(tmp_path):
    """The ground truth against itself is zero error and full agreement; a copy lifted 5 cm at every
    frame after the first has WMPJPE and RPE of 5 cm x (T-1)/T (first-frame aligned); o_ref mirrored
    about 1 (2 - o) and swapped contacts give mean |2 - 2 o| and the fraction of frames whose two labels
    are equal."""
    import dataclasses
    from experiments import reference_quality as rq
    from pmx.motion import default_motion
    gt = default_motion(duration=0.4)
    T = gt.num_frames
    lift = np.zeros((T, 1, 3), np.float32)
    lift[1:, :, 2] = 0.05
    swapped = dataclasses.replace(gt, body_pos_w=gt.body_pos_w + lift, pressure_offset=2.0 - gt.pressure_offset,
                                  foot_contact=gt.foot_contact[:, ::-1].copy())
    for src, m in (("gt", gt), ("est", swapped)):
        (tmp_path / src).mkdir()
        m.save(tmp_path / src / "clip.npz")
    res = rq.compare(tmp_path, ["est"])
    g, e = res["sources"]["gt"]["mean"], res["sources"]["est"]["clips"]["clip"]
    assert g["WMPJPE"] == 0 and g["o_ref MAE"] == 0 and g["contact acc"] == 1 and g["foot slide"] is None
    assert e["WMPJPE"] == pytest.approx(0.05 * (T - 1) / T, rel=1e-5) and e["RPE"] == pytest.approx(0.05 * (T - 1) / T, rel=1e-5)
    assert e["MJAE"] == 0 and e["o_ref MAE"] == pytest.approx(np.mean(np.abs(2.0 - 2.0 * gt.pressure_offset)), rel=1e-6)
    assert e["contact acc"] == pytest.approx(np.mean(gt.foot_contact[:, 0] == gt.foot_contact[:, 1]))
    assert "| est | **mean** |" in rq.markdown(res, {})
    (tmp_path / "est" / "clip.npz").unlink()
    with pytest.raises(FileNotFoundError, match="has no clip 'clip'"):
        rq.compare(tmp_path, ["est"])


def test_table3_seed_summary_by_hand():
    """Mean and sample standard deviation over each ablation's seeds, every seed's value kept, a
    missing metric (PVE without a body model) left out and counted."""
    rows = [("full", 0), ("no_pressure", 0), ("full", 1), ("full", 2), ("no_pressure", 3)]
    mpjpe = {("full", 0): 30.0, ("full", 1): 34.0, ("full", 2): 38.0, ("no_pressure", 0): 40.0,
             ("no_pressure", 3): 41.0}
    metrics = {table3.row_label(ab, sd): {"paper_units": {"MPJPE": v, "PVE": float("nan")}}
               for (ab, sd), v in mpjpe.items()}
    s = table3.seed_summary(metrics, rows)
    assert list(s) == ["full", "no_pressure"] and s["full"]["seeds"] == [0, 1, 2]
    m = s["full"]["metrics"]["MPJPE"]
    assert m["mean"] == pytest.approx(34.0) and m["sd"] == pytest.approx(4.0) and m["n"] == 3   # sqrt(32/2)
    assert m["per_seed"] == {"0": 30.0, "1": 34.0, "2": 38.0}
    assert s["no_pressure"]["metrics"]["MPJPE"]["sd"] == pytest.approx(np.sqrt(0.5))
    pve = s["full"]["metrics"]["PVE"]
    assert pve["mean"] is None and pve["n"] == 0 and pve["n_missing"] == 3
    md = table3.seed_table(s, columns=("MPJPE", "PVE"))
    assert "| Full Model | 3 | 34.0 +- 4.0 | n/a |" in md and "| w/o Pressure | 2 | 40.5 +- 0.7 | n/a |" in md


def test_table3_done_rows_are_the_stamped_ones(tmp_path):
    rows = [("full", 0), ("full", 1), ("no_pressure", 0)]
    for name, parts in (("full_s0", ("estimators", "pred")), ("full_s1", ("estimators",)), ("no_pressure_s0", ("estimators", "pred"))):
        for part in parts:
            (tmp_path / part / name).mkdir(parents=True)
            (tmp_path / part / name / STAMP).write_text("{}")
    assert table3.rows_done(rows, tmp_path) == [("full", 0), ("no_pressure", 0)]   # full_s1: no inference yet


def test_raised_iterations_continue_the_policies_from_their_checkpoints_and_redo_their_evaluations(tmp_path):
    """A config that raises policy.iterations over a stamped run carries it further: each policy unit
    loses its stamp and resumes its checkpoint with --resume and the new total, and the evaluations
    and the table, stamped for the old policies, run again; fewer iterations, or another setting
    beside more iterations, is still the error of other settings."""
    cfg = load_config(ROOT / "experiments" / "table5_gpu.json", table5.SCHEMA, table5.STAGES)
    units = {u.name: u for u in table5.build_units(cfg, tmp_path, tmp_path / "res")}
    pol, ev, tab = units["d.policy.full_psp"], units["e.eval.full_psp"], units["f.table"]
    for u in (pol, ev, tab):
        u.out.mkdir(parents=True, exist_ok=True)
        write_stamp(u.out, u.name, 1.0, u.spec)
    (pol.out / "checkpoints" / "400").mkdir(parents=True)
    more = dict(cfg, policy=dict(cfg["policy"], iterations=1200))
    units2 = {u.name: u for u in table5.build_units(more, tmp_path, tmp_path / "res")}
    pol2, ev2, tab2 = units2["d.policy.full_psp"], units2["e.eval.full_psp"], units2["f.table"]
    assert continued(pol2) and continued(ev2) and continued(tab2)
    assert not continued(units2["a.data"])
    argv = [str(a) for a in pol2.commands(True)[0]]
    assert "--resume" in argv and argv[argv.index("--iterations") + 1] == "1200"
    ran = []
    runner, lines = _runner(tmp_path)
    runner.run([dataclasses.replace(pol2, commands=lambda r: ran.append(r) or [_writer(pol2.out / "w", "1")])])
    assert ran == [True] and is_done(pol2.out) and any("carries further" in line for line in lines)
    assert stamped_spec(pol2.out)["policy"]["iterations"] == 1200
    runner.run([dataclasses.replace(ev2, commands=lambda r: ran.append(r) or [_writer(ev2.out / "w", "1")])])
    assert ran == [True, False] and stamped_spec(ev2.out)["policy_iterations"] == 1200
    for changed in (dict(cfg, policy=dict(cfg["policy"], iterations=200)),
                    dict(cfg, policy=dict(cfg["policy"], iterations=2400, num_envs=4096))):
        u = {x.name: x for x in table5.build_units(changed, tmp_path, tmp_path / "res")}["d.policy.full_psp"]
        assert not continued(u)
        with pytest.raises(StageError, match="other settings"):
            runner.run([u])
