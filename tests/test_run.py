"""pmx.run: the stage-neutral run-directory helpers (checkpoints, stop requests, metrics.jsonl, the
run logger)."""

from __future__ import annotations

import json
import subprocess
import sys

from pmx.run.logger import RunLogger
from pmx.run.metrics_log import drop_rows_after


def test_drop_rows_after_keeps_rows_up_to_the_checkpoint_and_foreign_lines(tmp_path):
    path = tmp_path / "metrics.jsonl"
    rows = [{"step": s, "loss": 1.0 / s} for s in (1, 2, 3, 4, 5)]
    lines = [json.dumps(r) + "\n" for r in rows]
    lines.insert(2, "not json\n")                 # kept as it is
    lines.insert(4, json.dumps([1, 2]) + "\n")    # a JSON line that is no object: kept
    lines.append(json.dumps({"kind": "note"}) + "\n")   # an object without the key: kept
    path.write_text("".join(lines))

    assert drop_rows_after(path, "step", 3) == 2
    kept = path.read_text().splitlines()
    assert [json.loads(k)["step"] for k in kept if k.startswith('{"step"')] == [1, 2, 3]
    assert "not json" in kept and "[1, 2]" in kept and '{"kind": "note"}' in kept
    assert drop_rows_after(path, "step", 3) == 0                   # idempotent
    assert drop_rows_after(tmp_path / "missing.jsonl", "step", 0) == 0


def test_run_package_imports_no_training_stage():
    """Both trainers stand on pmx.run, so it must not pull in either of them (nor the env)."""
    code = ("import json, sys; import pmx.run.checkpoint, pmx.run.stop, pmx.run.metrics_log, pmx.run.logger; "
            "print(json.dumps(sorted(m for m in sys.modules if m.startswith('pmx.'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    loaded = json.loads(out.strip().splitlines()[-1])
    assert {"pmx.run.checkpoint", "pmx.run.metrics_log", "pmx.run.stop", "pmx.run.logger"} <= set(loaded)
    stages = {"rl", "estimator", "sim", "eval", "motion", "retarget", "data", "body", "train_policy"}
    assert not [m for m in loaded if m.split(".")[1] in stages]


def test_run_logger_rows_scalars_and_resume(tmp_path, monkeypatch, capsys):
    """Rows go to metrics.jsonl as given; TensorBoard gets the finite floats at the given step; a
    resume drops the rows after its checkpoint (by the trainer's key) with one note; quiet is quiet."""
    import tensorboardX
    events = []

    class Writer:
        def __init__(self, logdir):
            self.logdir = logdir

        def add_scalar(self, tag, value, step):
            events.append((tag, value, step))

        def flush(self):
            pass

        def close(self):
            events.append("closed")

    monkeypatch.setattr(tensorboardX, "SummaryWriter", Writer)
    log = RunLogger(tmp_path, "step", prefix="[t]")
    log.write({"step": 1, "loss": 0.5, "nan": float("nan"), "n": 3, "none": None}, 1)
    log.write({"step": 2, "loss": 0.25}, 2, {"train/loss": 0.25, "train/n": 7})
    log.close()
    log.close()                                              # idempotent
    assert events == [("loss", 0.5, 1), ("train/loss", 0.25, 2), "closed"]
    rows = [json.loads(x) for x in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert rows[0]["n"] == 3 and rows[0]["none"] is None and rows[1] == {"step": 2, "loss": 0.25}

    log = RunLogger(tmp_path, "step", append=True, resume_from=1, prefix="[t]")
    log.write({"step": 2, "loss": 0.3}, 2)
    log.say("a note")
    log.progress("a line")
    log.close()
    out = capsys.readouterr().out.splitlines()
    assert out == [f"[t] {tmp_path / 'metrics.jsonl'}: removed 1 rows after step 1 (run after the last finished "
                   "checkpoint; they are run again)", "[t] a note", "a line"]
    assert [json.loads(x)["loss"] for x in (tmp_path / "metrics.jsonl").read_text().splitlines()] == [0.5, 0.3]

    log = RunLogger(tmp_path, "step", prefix="[t]", quiet=True)   # not append: starts empty
    log.say("hidden")
    log.progress("hidden")
    log.close()
    assert capsys.readouterr().out == "" and (tmp_path / "metrics.jsonl").read_text() == ""
