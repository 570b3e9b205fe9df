"""``python -m pmx.eval table``: rows, means over motions, best/second marks, formats, errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from pmx.eval import table


def _result(path, policy, reference, per_motion):
    motions = {m: {"summary": dict(zip(table.COLUMNS, vals))} for m, vals in per_motion.items()}
    path.write_text(json.dumps({"run": str(path.parent), "policy": policy, "reference": reference, "motions": motions}))
    return path


@pytest.fixture
def results(tmp_path):
    a = _result(tmp_path / "bm.json", "beyondmimic", "Optical MoCap",
                {"m/a.npz": (1.0, 1.0, 0.70, 0.2, 0.3, 0.5, 0.5, 0.08), "m/b.npz": (0.0, 0.5, 0.50, 0.4, 0.5, 0.7, 0.7, 0.10)})
    b = _result(tmp_path / "psp.json", "psp", "Optical MoCap",
                {"m/a.npz": (1.0, 1.0, 0.80, 0.1, 0.2, 0.4, 0.6, 0.09), "m/b.npz": (1.0, 0.9, None, 0.3, 0.4, 0.6, 0.8, 0.09)})
    c = _result(tmp_path / "open.json", "reference-following", "Optical MoCap",
                {"m/a.npz": (0.0, 0.2, 0.10, 0.9, 0.9, 0.9, 0.9, 0.5), "m/b.npz": (0.0, 0.2, 0.10, 0.9, 0.9, 0.9, 0.9, 0.5)})
    return a, b, c


def test_rows_are_means_over_motions_and_none_is_skipped(results):
    rows = {r["policy"]: r for r in table.build_rows(results)}
    bm, psp = rows["BeyondMimic"], rows["PSP"]
    assert bm["SR"] == pytest.approx(0.5) and bm["MC"] == pytest.approx(0.75) and bm["RPE"] == pytest.approx(0.3)
    assert psp["FCA"] == pytest.approx(0.8)   # b has no FCA: the mean is over the motions that have it
    only_a = {r["policy"]: r for r in table.build_rows(results, motions=["a"])}
    assert only_a["BeyondMimic"]["SR"] == 1.0 and only_a["BeyondMimic"]["n_motions"] == 1


def test_best_and_second_follow_each_metric_direction(results):
    rows = sorted(table.build_rows(results), key=lambda r: r["policy"])   # BeyondMimic, Open-loop PD, PSP
    marks = table.rank_marks(rows)
    bm, open_loop, psp = marks
    assert psp["SR"] == 1 and bm["SR"] == 2 and open_loop["SR"] == 0          # higher is better
    assert psp["RPE"] == 1 and bm["RPE"] == 2 and open_loop["RPE"] == 0       # lower is better
    assert bm["MJAE"] == 1 and psp["MJAE"] == 2
    text = table.format_table(rows)
    assert "Reference" in text.splitlines()[0] and "0.9500*" in text       # PSP's MC mean (1.0 + 0.9) / 2
    assert "\\cellcolor{First}" in table.format_table(rows, "latex")
    assert "**" in table.format_table(rows, "markdown")


def test_groups_mark_within_each_reference(tmp_path):
    files = [_result(tmp_path / f"{p}_{r}.json", p, r, {"a.npz": (v,) * 3 + (1 - v,) * 5})
             for p, r, v in [("psp", "GVHMR", 0.6), ("beyondmimic", "GVHMR", 0.2),
                             ("psp", "FRAPPE++", 0.9), ("beyondmimic", "FRAPPE++", 0.95)]]
    rows = table.build_rows(files)
    marks = table.rank_marks(rows, "reference")
    best = {(r["reference"], r["policy"]) for r, m in zip(rows, marks) if m["SR"] == 1}
    assert best == {("GVHMR", "PSP"), ("FRAPPE++", "BeyondMimic")}


def test_missing_motion_and_bad_files_are_named(results, tmp_path):
    with pytest.raises(ValueError, match="bm.json: motion 'zzz' was not evaluated"):
        table.build_rows(results[:1], motions=["zzz"])
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="bad.json: not a JSON file"):
        table.build_rows([bad])
    with pytest.raises(FileNotFoundError, match="no evaluation JSON"):
        table.build_rows([tmp_path / "empty_run"] if (tmp_path / "empty_run").mkdir() is None else [])


def test_cli_prints_the_table(results):
    proc = subprocess.run([sys.executable, "-m", "pmx.eval", "table", "--runs", *map(str, results), "--format", "markdown"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "| Optical MoCap | PSP |" in proc.stdout
