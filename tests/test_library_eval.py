"""Evaluation over a motion library: the bundle's o_ref of each clip (``clip_o_ref``), per-clip
results and their duration-weighted aggregate, worker processes, the table and the worst-clips plot.

Two short synthetic clips of different lengths, the hand-built reference-following bundle
(``pmx.eval.reference_bundle``), a few trials each: plain CPU MuJoCo, no MJX compile."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pmx.eval import metrics as M
from pmx.eval.rollout import EvalSettings
from pmx.motion import default_motion, load_motion
from pmx.motion.library import clip_sha256, load_library
from pmx.rl.bundle import NOT_IN_LIBRARY, clip_o_ref, file_sha256, load_bundle

RESULTS = Path(__file__).resolve().parents[1] / "experiments" / "results" / "psp_vs_beyondmimic_gpu"
SETTINGS = EvalSettings(trials=2, seed=3)   # noisy trials: the two differ, and so do the clips


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    d = tmp_path_factory.mktemp("clips")
    paths = [default_motion(duration=0.3).save(d / "a_short.npz"), default_motion(duration=0.5).save(d / "b_long.npz")]
    return load_library(paths, progress=False)


@pytest.fixture(scope="module")
def bundle_dir(tmp_path_factory, clips):
    """The reference-following bundle, written for clip a (its o_ref (T,): a one-clip bundle)."""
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


def _library_bundle(directory, rows, record):
    """``bundle`` rewritten as a library bundle: o_ref / o_ref_human (C, T_max) and policy.json's
    library record, the arrays ``save_bundle`` stores."""
    src = Path(directory)
    arrays = dict(np.load(src / "policy.npz"))
    arrays["o_ref"] = arrays["o_ref_human"] = np.asarray(rows, np.float32)
    np.savez(src / "policy.npz", **arrays)
    meta = json.loads((src / "policy.json").read_text())
    meta["library"] = record
    (src / "policy.json").write_text(json.dumps(meta))
    return load_bundle(src)


def test_clip_o_ref_of_a_bundle_written_before_libraries(real_data):
    old = load_bundle(RESULTS / "psp")
    assert old.o_ref.ndim == 1 and "library" not in old.meta and "motion_sha256" not in old.meta
    csv = real_data("B_HandsUp.csv")
    clip = load_motion(csv, fps=60.0, target_fps=50.0)
    o_ref, how = clip_o_ref(old, clip)
    assert how == "frame count" and np.array_equal(o_ref, old.o_ref)
    assert not np.allclose(o_ref, clip.pressure_offset)   # the curriculum moved it: not the clip's own
    other = default_motion(duration=0.3)
    o_ref, how = clip_o_ref(old, other)
    assert how.startswith(NOT_IN_LIBRARY) and f"{old.o_ref.shape[0]} frames" in how
    np.testing.assert_array_equal(o_ref, other.pressure_offset)
    # with the training file's SHA-256 recorded: the file decides, not the frame count
    recorded = dataclasses.replace(old, meta=dict(old.meta, motion_sha256=file_sha256(csv)))
    assert clip_o_ref(recorded, clip, source=csv)[1] == "file hash"
    assert clip_o_ref(recorded, clip, source=real_data("B_HandsUp_training.npz"))[1].startswith(NOT_IN_LIBRARY)


def test_clip_o_ref_of_a_one_clip_bundle_with_its_recorded_reference(bundle, clips):
    from pmx.rl.bundle import tracked_reference
    a, b = clips.motions
    rec = dataclasses.replace(bundle, reference=tracked_reference(a))
    o_ref, how = clip_o_ref(rec, a)
    assert how == "recorded reference" and np.array_equal(o_ref, bundle.o_ref)
    # the same length, other content: the frame count alone would have matched
    moved = a.replace(body_pos_w=a.body_pos_w + np.float32(0.01))
    o_ref, how = clip_o_ref(rec, moved)
    assert how == f"{NOT_IN_LIBRARY} (not the reference recorded in the bundle)" and clip_o_ref(bundle, moved)[1] == "frame count"
    assert clip_o_ref(rec, b)[1].startswith(NOT_IN_LIBRARY)


def test_clip_o_ref_of_a_library_bundle(tmp_path, bundle_dir, clips):
    import shutil
    a, b = clips.motions
    t_max = b.num_frames
    row_a = np.linspace(0.1, 0.2, a.num_frames)
    row_b = np.linspace(-0.3, 0.3, t_max)
    rows = [np.concatenate([row_a, np.full(t_max - a.num_frames, row_a[-1])]), row_b]   # padded by the last value
    rec = clips.record()
    rec["clips"][1]["sha256"] = "0" * 64   # clip b only findable by its name
    directory = tmp_path / "policy"
    shutil.copytree(bundle_dir, directory)
    lib = _library_bundle(directory, rows, rec)
    o_ref, how = clip_o_ref(lib, a, name="not_its_name")
    assert how == "hash" and o_ref.shape == (a.num_frames,)
    np.testing.assert_allclose(o_ref, row_a, rtol=0, atol=1e-7)
    o_ref, how = clip_o_ref(lib, b, name="b_long")
    assert how == "name"
    np.testing.assert_allclose(o_ref, row_b, rtol=0, atol=1e-7)
    assert clip_o_ref(lib, b)[1] == NOT_IN_LIBRARY   # neither hash nor name
    c = default_motion(duration=0.4)
    o_ref, how = clip_o_ref(lib, c, name="b_long")   # b's name, another length: no row fits
    assert how.startswith(NOT_IN_LIBRARY) and f"{t_max} frames" in how
    np.testing.assert_array_equal(o_ref, c.pressure_offset)
    # a one-clip library whose o_ref is stored flat (T,) is that clip's row
    one = {"clips": rec["clips"][:1]}
    flat = dataclasses.replace(lib, o_ref=row_a.astype(np.float32), meta=dict(lib.meta, library=one))
    assert clip_o_ref(flat, a)[1] == "hash" and clip_o_ref(flat, b)[1] == NOT_IN_LIBRARY
    with pytest.raises(ValueError, match="2 rows, the library record 1 clips"):
        clip_o_ref(dataclasses.replace(lib, meta=dict(lib.meta, library=one)), a)
    # a per-clip o_ref without the library record is a named error
    meta = dict(lib.meta)
    del meta["library"]
    with pytest.raises(ValueError, match="no library record"):
        clip_o_ref(dataclasses.replace(lib, meta=meta), a)
    # the evaluator uses the row
    from pmx.eval.rollout import CpuEvaluator
    ev = CpuEvaluator(lib, a, SETTINGS)
    assert ev.o_ref_match == "hash"
    np.testing.assert_allclose(ev.o_ref, row_a, rtol=0, atol=1e-7)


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
    assert [r["o_ref"] for r in per] == ["frame count", f"{NOT_IN_LIBRARY} (the bundle's clip has "
                                         f"{clips.motions[0].num_frames} frames, this one {clips.motions[1].num_frames})"]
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
