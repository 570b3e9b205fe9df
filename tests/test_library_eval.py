"""Evaluation over a motion library: per-clip results and their duration-weighted aggregate, worker
processes, the table and the worst-clips plot.

Two short synthetic clips of different lengths, the hand-built reference-following bundle
(``pmx.eval.reference_bundle``), a few trials each: plain CPU MuJoCo, no MJX compile."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pmx.eval import metrics as M
from pmx.eval.rollout import EvalSettings
from pmx.motion import default_motion
from pmx.motion.library import load_library
from pmx.rl.bundle import load_bundle

RESULTS = Path(__file__).resolve().parents[1] / "experiments" / "results" / "psp_vs_beyondmimic_gpu"
SETTINGS = EvalSettings(trials=2, seed=3)   # noisy trials: the two differ, and so do the clips


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    d = tmp_path_factory.mktemp("clips")
    paths = [default_motion(duration=0.3).save(d / "a_short.npz"), default_motion(duration=0.5).save(d / "b_long.npz")]
    return load_library(paths, progress=False)


@pytest.fixture(scope="module")
def bundle_dir(tmp_path_factory, clips):
    """The reference-following bundle, written for clip a."""
    from pmx.eval.reference_bundle import reference_following_bundle
    directory = tmp_path_factory.mktemp("bundle") / "policy"
    reference_following_bundle(directory, motion=clips.motions[0])
    return directory


@pytest.fixture(scope="module")
def bundle(bundle_dir):
    return load_bundle(bundle_dir)


@pytest.fixture(scope="module")
def one_job(bundle, clips):
    from pmx.eval.library_eval import evaluate_library
    lines = []
    return evaluate_library(bundle, clips, SETTINGS, jobs=1, report=lines.append), lines


def test_duration_weighted_by_hand():
    s1 = {"n_trials": 2, "SR": 1.0, "MC": 1.0, "FCA": 0.9,
          **{k: 0.1 for k in M.IMITATION_ERRORS}, **{k + "_raw": 0.1 for k in M.IMITATION_ERRORS}}
    s2 = {"n_trials": 3, "SR": 0.0, "MC": 0.25, "FCA": None,
          **{k: 0.4 for k in M.IMITATION_ERRORS}, **{k + "_raw": 0.1 for k in M.IMITATION_ERRORS}}
    agg = M.duration_weighted([s1, s2], [3.0, 1.0])
    assert agg["SR"] == pytest.approx(0.75) and agg["MC"] == pytest.approx((3 * 1.0 + 0.25) / 4)
    assert agg["FCA"] == pytest.approx(0.9)               # only the clip with labels
    assert agg["RPE"] == pytest.approx((3 * 0.1 + 0.4) / 4) and agg["RPE_raw"] == pytest.approx(0.1)
    assert agg["n_trials"] == 5 and agg["n_clips"] == 2 and agg["duration_s"] == 4.0
    with pytest.raises(ValueError, match="one duration per summary"):
        M.duration_weighted([s1], [1.0, 2.0])


def test_library_aggregate_is_the_duration_weighted_mean_of_its_clips(one_job, clips):
    out, lines = one_job
    per = list(out["motions"].values())
    assert [r["name"] for r in per] == ["a_short", "b_long"] and list(out["motions"]) == list(clips.sources)
    assert out["env_config_source"] == "the bundle's env_config" and all("o_ref" not in r for r in per)
    d = np.array([(r["frames"] - 1) / r["fps"] for r in per])   # Motion.duration: the time of the last frame
    assert d[0] != d[1] and np.allclose(d, [r["duration_s"] for r in per])
    agg = out["aggregate"]["summary"]
    for k in ("SR", "MC", "RPE", "RVE", "WMPJPE", "MJAE", "PMPJPE", "RPE_raw", "MJAE_raw"):
        v = np.array([r["summary"][k] for r in per])
        assert agg[k] == pytest.approx(float((d * v).sum() / d.sum()), rel=1e-12), k
    assert agg["FCA"] is None and agg["n_trials"] == 2 * SETTINGS.trials
    assert per[0]["summary"]["MJAE"] != per[1]["summary"]["MJAE"]   # two different clips, a real weighting
    assert len(lines) == 2 and "clip 2/2" in lines[1]


def test_jobs_give_the_same_results(one_job, bundle, clips):
    from pmx.eval.library_eval import evaluate_library
    lines = []
    two = evaluate_library(bundle, clips, SETTINGS, jobs=2, report=lines.append)
    one = one_job[0]

    def strip(x):   # wall-clock times and the job count are the only differences
        if isinstance(x, dict):
            return {k: strip(v) for k, v in x.items() if k not in ("seconds", "jobs")}
        return [strip(v) for v in x] if isinstance(x, list) else x
    assert strip(two) == strip(one)
    assert two["aggregate"]["jobs"] == 2 and sorted(line.split()[3] for line in lines) == ["a_short:", "b_long:"]


def test_cli_library_json_table_and_worst(tmp_path, clips, bundle_dir, one_job, capsys):
    """``pmx.eval policy`` over two clips writes per-clip results and the aggregate; ``table`` reads
    them per clip and as the aggregate; ``worst`` plots them."""
    from pmx.eval import __main__ as cli
    from pmx.eval import table
    dest = tmp_path / "lib.json"
    rc = cli.main(["policy", "--run", str(bundle_dir), "--motion", *clips.sources, "--trials", "2",
                   "--seed", "3", "--quiet", "--json", str(dest), "--reference-label", "synthetic"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "all clips, duration-weighted" in printed and "a_short" in printed and "b_long" in printed
    data = json.loads(dest.read_text())
    assert data["aggregate"]["summary"]["SR"] == pytest.approx(one_job[0]["aggregate"]["summary"]["SR"])
    assert data["aggregate"]["summary"]["MJAE"] == pytest.approx(one_job[0]["aggregate"]["summary"]["MJAE"])
    assert [c["name"] for c in data["library"]["clips"]] == ["a_short", "b_long"]
    [agg] = table.build_rows([dest], mode="aggregate")
    assert agg["MC"] == pytest.approx(data["aggregate"]["summary"]["MC"]) and agg["n_motions"] == 2
    per = table.build_rows([dest], mode="clips")
    assert [r["clip"] for r in per] == ["a_short", "b_long"]
    assert per[1]["MJAE"] == pytest.approx(data["motions"][clips.sources[1]]["summary"]["MJAE"])
    # the aggregate of a selection is recomputed from the selected clips' durations
    [only_b] = table.build_rows([dest], motions=["b_long"], mode="aggregate")
    assert only_b["MJAE"] == pytest.approx(per[1]["MJAE"])
    text = table.format_table(per + table.build_rows([dest], mode="clips", labels=["other"]))
    assert text.splitlines()[0].split()[:3] == ["Reference", "Clip", "Control"]
    # results written before library evaluation still load: one motion is its own aggregate
    old = RESULTS / "psp" / "eval" / "seed0_20trials.json"
    [row] = table.build_rows([old], mode="aggregate")
    assert row["SR"] == json.loads(old.read_text())["motions"][next(iter(json.loads(old.read_text())["motions"]))]["summary"]["SR"]
    proc = subprocess.run([sys.executable, "-m", "pmx.eval", "table", "--runs", str(dest), str(old), "--aggregate"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "synthetic" in proc.stdout and "Reference" in proc.stdout
    # worst clips: sorted by SR, then MC
    from pmx.eval.worst import worst_clips
    worst = worst_clips(data, n=2, by="MC")
    mcs = [w[2] for w in worst]
    assert mcs == sorted(mcs) and {w[0] for w in worst} == {"a_short", "b_long"}
    png = tmp_path / "worst.png"
    assert cli.main(["worst", str(dest), "--out", str(png), "--n", "2"]) == 0
    assert png.stat().st_size > 1000
