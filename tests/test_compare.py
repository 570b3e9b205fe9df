"""pmx.rl.compare: reading runs, the settling rule, and the comparison plot."""

from __future__ import annotations

import gzip
import json

import pytest

from pmx.rl import compare


def _rows(falls):
    return [{"iteration": i + 1, "env_steps": 100 * (i + 1), "wall_time": 1000.0 + i, "episode/length": 10.0 + i,
             "episode/fall_fraction": f, "episode/return": float(i), "pressure/abs_error": 0.5,
             "curriculum/switched": float(i == 2)} for i, f in enumerate(falls)]


def test_settled_iteration_is_the_start_of_the_final_run_below_threshold():
    assert compare.settled_iteration(_rows([0.9, 0.0, 0.5, 0.01, 0.0]), 0.01) == 4
    assert compare.settled_iteration(_rows([0.0, 0.0]), 0.01) == 1
    assert compare.settled_iteration(_rows([0.0, 0.2]), 0.01) is None


def test_trailing_mean_and_the_windowed_settling_rule():
    import numpy as np

    x = np.array([4.0, 0.0, 2.0, 6.0])
    assert np.allclose(compare.trailing_mean(x, 2), [4.0, 2.0, 1.0, 4.0])
    assert np.allclose(compare.trailing_mean(x, 10), [4.0, 2.0, 2.0, 3.0])
    assert np.allclose(compare.trailing_mean(x, 1), x)
    m = compare.trailing_mean(np.array([np.nan, 2.0, np.nan, 4.0]), 2)
    assert np.isnan(m[0]) and np.allclose(m[1:], [2.0, 2.0, 4.0])
    with pytest.raises(ValueError, match="window"):
        compare.trailing_mean(x, 0)
    # a converged run flickering around the threshold: single iterations put it at the very end,
    # a 4-iteration mean at the point where the flicker's mean dropped below it
    falls = [0.9, 0.5, 0.1, 0.0, 0.0, 0.02, 0.0, 0.0, 0.015, 0.0, 0.0]
    assert compare.settled_iteration(_rows(falls), 0.01) == 10
    assert compare.settled_iteration(_rows(falls), 0.01, window=4) == 7
    # hand check of iteration 6: mean(0.1, 0, 0, 0.02) = 0.03 > 0.01 at row 5; mean(0, 0, 0.02, 0) = 0.005 at row 6
    assert compare.settled_index(_rows(falls), 0.01, window=4) == 6


def test_load_rows_reads_dirs_and_gzip_and_names_bad_files(tmp_path):
    rows = _rows([0.5, 0.0])
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    with gzip.open(tmp_path / "m.jsonl.gz", "wt") as f:
        f.write("\n".join(json.dumps(r) for r in rows))
    assert compare.load_rows(tmp_path / "run") == rows == compare.load_rows(tmp_path / "m.jsonl.gz")
    (tmp_path / "archived").mkdir()
    (tmp_path / "m.jsonl.gz").rename(tmp_path / "archived" / "metrics.jsonl.gz")
    assert compare.load_rows(tmp_path / "archived") == rows
    with pytest.raises(compare.RunError, match="no such metrics file"):
        compare.load_rows(tmp_path / "missing")
    (tmp_path / "bad.jsonl").write_text('{"iteration": 1}\n{oops\n')
    with pytest.raises(compare.RunError, match="bad.jsonl: line 2"):
        compare.load_rows(tmp_path / "bad.jsonl")
    (tmp_path / "other.jsonl").write_text('{"loss": 1}\n')
    with pytest.raises(compare.RunError, match="rows lack 'iteration'"):
        compare.load_rows(tmp_path / "other.jsonl")


def test_cli_writes_the_plot_and_a_summary(tmp_path, capsys):
    for name, falls in (("a", [0.9, 0.1, 0.0]), ("b", [0.9, 0.8, 0.7])):
        (tmp_path / name).mkdir()
        (tmp_path / name / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in _rows(falls)))
    out = tmp_path / "curves.png"
    assert compare.main([str(tmp_path / "a"), str(tmp_path / "b"), "--labels", "PSP", "BM", "--window", "1",
                         "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "PSP: 3 iterations" in text and "from iteration 3 (2 s)" in text and "BM: 3 iterations" in text and "never" in text
    # the trailing 2-iteration mean of [0.9, 0.1, 0.0] is 0.05 at the last iteration
    assert compare.main([str(tmp_path / "a"), "--window", "2", "--fall-threshold", "0.06", "--out", str(out)]) == 0
    assert "falls <= 0.06 (mean of 2 iterations) from iteration 3 (2 s)" in capsys.readouterr().out
    assert compare.main([str(tmp_path / "a"), "--window", "0", "--out", str(out)]) == 2
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert compare.main([str(tmp_path / "a"), "--labels", "x", "y", "--out", str(out)]) == 2


def test_throughput_and_tail_by_hand():
    rows = [{"iteration": i + 1, "env_steps": 100 * (i + 1), "wall_time": 10.0 + 2 * i,
             "env_steps_per_s": [5.0, 40.0, 50.0, 60.0][i], "episode/fall_fraction": [0.9, 0.5, 0.1, 0.3][i],
             "ppo/learning_rate": 1e-3} for i in range(4)]
    text = compare.throughput_and_tail(rows, tail=2)
    # median of the rows after the compiling first one: 50; overall 300 steps in the rows' own
    # durations, 100/40 + 100/50 + 100/60 = 6.17 s (not the wall clock's 6 s): 49
    assert "median per iteration 50, overall 49;" in text
    assert "last 2 iterations: mean falls 0.2000;" in text
    assert "1.0e-03 (1.0e-03 - 1.0e-03)" in text
