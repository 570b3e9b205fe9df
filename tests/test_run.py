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


# checkpoints 1, 2, 3 of a small state; 3's array files cut in half (its metadata intact: orbax fails
# mid-read, which left "Event loop is closed" tracebacks behind), every file of 2 cut in half, and an
# empty folder 4 (a copy that stopped at once), which orbax counts as the newest step; then
# the owner's resume, a save of step 2 again, and a reader's restore of a damaged checkpoint
_DAMAGED_CHECKPOINTS = """
import json, sys
from pathlib import Path
import numpy as np
from pmx.run.checkpoint import Checkpointer, CheckpointError, DamagedCheckpointError
d = Path(sys.argv[1])
def state(v):
    return {"w": np.full(4000, v, np.float32), "b": {"c": np.full((40, 25), v, np.float32)}}
ck = Checkpointer(d)
for step in (1, 2, 3):
    ck.save(step, state(step))
ck.close()
for step, metadata_too in ((3, False), (2, True)):
    for f in (d / str(step)).rglob("*"):
        if f.is_file() and (metadata_too or not ("METADATA" in f.name or "commit" in f.name)):
            f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
(d / "4").mkdir()
ck = Checkpointer(d)
restored, step, damaged = ck.resume(state(0), report=lambda m: print("warning:", m, file=sys.stderr))
out = {"step": step, "damaged": damaged, "w": float(restored["w"][0]), "after": sorted(p.name for p in d.iterdir())}
ck.save(2, state(2))
out["saved_again"] = ck.latest_step()
for f in (d / "1").rglob("*"):
    if f.is_file() and "METADATA" not in f.name and "commit" not in f.name:
        f.write_bytes(b"")
try:
    Checkpointer(d).restore(state(0), step=1)
except DamagedCheckpointError as e:
    out["reader"] = str(e)
out["left_in_place"] = (d / "1").is_dir()
(d / "2").rename(d / "x")
try:
    Checkpointer(d).resume(state(0))
except CheckpointError as e:
    out["none"] = str(e)
print(json.dumps(out))
"""


def test_resume_sets_damaged_checkpoints_aside_and_continues_from_the_newest_intact(tmp_path):
    """A damaged newest checkpoint is reported by name, set aside as <step>.damaged, and the run
    resumes from the newest intact one, quietly: no "Event loop is closed" tracebacks nor orbax log
    lines from the failed reads. A reader's restore never renames; with none intact the error says so."""
    d = tmp_path / "checkpoints"
    proc = subprocess.run([sys.executable, "-c", _DAMAGED_CHECKPOINTS, str(d)], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["step"] == 1 and out["damaged"] == [4, 3, 2] and out["w"] == 1.0
    assert out["after"] == ["1", "2.damaged", "3.damaged", "4.damaged"] and out["saved_again"] == 2
    assert out["reader"].startswith(f"{d / '1'}: cannot restore checkpoint") and out["left_in_place"]
    assert out["none"].startswith(f"{d}: no intact checkpoint to resume from (damaged, set aside: 1)")
    warnings = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(warnings) == 3, proc.stderr[-3000:]
    for line, step in zip(warnings, (4, 3, 2)):
        assert line.startswith(f"warning: {d / str(step)}: cannot restore checkpoint (")
        assert line.endswith(f"; set aside as {d / f'{step}.damaged'}, trying the checkpoint before it")


_UNRETRIEVED = r"""
import asyncio, gc, logging, sys
from pmx.run.checkpoint import _quiet_failed_reads
with _quiet_failed_reads():
    pass
loop = asyncio.new_event_loop()
for text in ('DATA_LOSS: Error opening "zarr" driver [tensorstore_spec=...]', "an error of the user's own code"):
    f = loop.create_future()
    f.set_exception(ValueError(text))
    del f
    gc.collect()
loop.close()
"""


def test_never_retrieved_tensorstore_read_errors_are_dropped_and_other_ones_kept():
    """asyncio logs "Future exception was never retrieved" when the garbage collector meets a failed
    future, possibly long after a damaged checkpoint's read: the lines about tensorstore's reads are
    dropped (the CheckpointError said it), the process's other ones still reach stderr."""
    proc = subprocess.run([sys.executable, "-c", _UNRETRIEVED], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stderr.count("exception was never retrieved") == 1, proc.stderr
    assert "an error of the user's own code" in proc.stderr and "tensorstore" not in proc.stderr
