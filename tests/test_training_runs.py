"""The trainer's command as a whole, in subprocesses: a run interrupted by SIGTERMs during checkpoint
saves and resumed ends bit for bit where an uninterrupted run ends, and environments sharded over
two (virtual CPU) devices train like one device; the run's portable state (--export-portable) starts
a new run (--resume-portable). All compare against the session's one
uninterrupted run (``uninterrupted_training``, tests/conftest.py), so they share this file: pytest
workers (``make test`` runs two, a file per worker) build that run once. The longest file of the
suite; ``tests/conftest.py`` starts it first."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import orbax.checkpoint as ocp
import pytest

from conftest import TRAIN_CLI_ARGS, run_trainer_script
from pmx.rl import portable
from pmx.rl.bundle import load_bundle
from pmx.run.checkpoint import Checkpointer

# trainer subprocesses end to end (minutes each on the 2-core box): `make test-long`, not `make test`
pytestmark = pytest.mark.long


# the policy trainer in a subprocess, with SIGTERMs sent during chosen checkpoint saves
# (tests/stop_signals.py) and, with "log:N", while iteration N is logged (between iterations)
_HOOKED_TRAINER = """
import os, signal, sys
sys.path.insert(0, {tests!r})
from stop_signals import signals_during_saves
plan = dict(x.split(":") for x in sys.argv[1].split(",") if x)
signals_during_saves({{int(k): int(v) for k, v in plan.items() if k != "log"}})
if "log" in plan:
    from pmx.rl import logging
    log = logging.PolicyLogger.log
    def log_and_signal(self, iteration, *a, **k):
        row = log(self, iteration, *a, **k)
        if iteration == int(plan["log"]):
            os.kill(os.getpid(), signal.SIGTERM)
        return row
    logging.PolicyLogger.log = log_and_signal
from pmx.train_policy import main
sys.exit(main(sys.argv[2:]))
"""


@pytest.mark.slow
def test_sigterm_during_a_checkpoint_save_then_resume_equals_an_uninterrupted_run(tmp_path, uninterrupted_training):
    """`kill` while a checkpoint is written (what a time-boxed GPU command did): the save finishes,
    the run stops after it (exit 130, no traceback) with the bundle of that iteration; a second
    SIGTERM during the final save leaves the previous checkpoint the final one; --resume then ends
    where an uninterrupted run (the session's ``uninterrupted_training``) ends, bit for bit. One XLA
    compile, shared through the session's cache (tests/conftest.py)."""
    hooked = _HOOKED_TRAINER.format(tests=str(Path(__file__).parent))

    def train(run, plan="", resume=False):
        return run_trainer_script(hooked, plan, "--out", run, *TRAIN_CLI_ARGS, *["--resume"] * resume, devices=1)

    ref, _ = uninterrupted_training
    run = tmp_path / "run"
    ck = run / "checkpoints"
    # SIGTERM while checkpoint 2 is written: it is finished, then the run stops
    proc = train(run, "2:1")
    assert proc.returncode == 130 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert "SIGTERM received: stopping after the current iteration" in proc.stderr
    assert f"SIGTERM: stopped after iteration 2; checkpoint 2 ({ck / '2'}) is the final one" in proc.stderr
    assert "policy bundle of iteration 2" in proc.stderr and load_bundle(run).meta["policy"] == "psp"
    assert Checkpointer(ck).latest_step() == 2 and not Checkpointer(ck).unfinished()
    # resumed, SIGTERM during iteration 3, a second one during the final save of iteration 3
    proc = train(run, "log:3,3:2", resume=True)
    assert proc.returncode == 130 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert "resumed from iteration 2" in proc.stdout
    assert (f"stopped at once during the checkpoint of iteration 3; checkpoint 2 ({ck / '2'}) is the final one "
            f"(continue with --resume); the unfinished 3.orbax-checkpoint-tmp is ignored") in proc.stderr
    assert Checkpointer(ck).latest_step() == 2
    # --resume: from checkpoint 2, without iteration 3's row and folder, to the uninterrupted end
    proc = train(run, resume=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "resumed from iteration 2" in proc.stdout and "removed 1 rows after iteration 2" in proc.stdout
    assert not Checkpointer(ck).unfinished() and Checkpointer(ck).latest_step() == 4

    assert [json.loads(r)["iteration"] for r in _rows(run)] == [1, 2, 3, 4]
    assert _rows(run) == _rows(ref)
    with np.load(run / "policy" / "policy.npz") as a, np.load(ref / "policy" / "policy.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for k in a.files:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.mark.slow
def test_resume_over_a_damaged_latest_checkpoint_continues_from_the_intact_one(tmp_path, uninterrupted_training):
    """A copy of the session's uninterrupted run whose newest checkpoint (4) has its array files cut
    in half: --resume warns naming it, sets it aside, resumes from checkpoint 2 without "Event loop is
    closed" noise, and ends where the uninterrupted run ends, bit for bit."""
    ref, _ = uninterrupted_training
    run = tmp_path / "run"
    shutil.copytree(ref, run)
    ck = run / "checkpoints"
    assert Checkpointer(ck).latest_step() == 4
    for f in (ck / "4").rglob("*"):
        if f.is_file() and "METADATA" not in f.name and "commit" not in f.name:
            f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    proc = run_trainer_script("import sys; from pmx.train_policy import main; sys.exit(main(sys.argv[1:]))",
                              "--out", run, *TRAIN_CLI_ARGS, "--resume", devices=1)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr and "Event loop is closed" not in proc.stderr, proc.stderr[-3000:]
    assert f"warning: {ck / '4'}: cannot restore checkpoint (" in proc.stderr
    assert f"set aside as {ck / '4.damaged'}, trying the checkpoint before it" in proc.stderr
    assert "resumed from iteration 2, the newest intact checkpoint (damaged: 4)" in proc.stdout
    assert Checkpointer(ck).latest_step() == 4 and (ck / "4.damaged").is_dir()
    assert _rows(run) == _rows(ref)
    with np.load(run / "policy" / "policy.npz") as a, np.load(ref / "policy" / "policy.npz") as b:
        for k in b.files:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def _rows(run):
    """metrics.jsonl's rows without the timing entries, as sorted JSON (NaN as text)."""
    return [json.dumps({k: v for k, v in json.loads(line).items() if k not in ("wall_time", "env_steps_per_s")},
                       sort_keys=True) for line in (run / "metrics.jsonl").read_text().splitlines()]


def tb_scalars(tb_dir, tag):
    """(step, value) of ``tag`` in the TensorBoard event files of ``tb_dir``, in step order (the
    TFRecord framing read by hand: length, its CRC, the Event proto, its CRC)."""
    import struct
    from tensorboardX.proto import event_pb2
    out = []
    for f in sorted(Path(tb_dir).glob("events.out.tfevents.*")):
        data, i = f.read_bytes(), 0
        while i < len(data):
            (n,) = struct.unpack_from("<Q", data, i)
            ev = event_pb2.Event.FromString(data[i + 12:i + 12 + n])
            i += 12 + n + 4
            out += [(ev.step, v.simple_value) for v in ev.summary.value if v.tag == tag]
    return sorted(out)


def test_cli_export_portable_then_resume_portable_in_a_new_run(tmp_path, uninterrupted_training, capsys):
    """The session's uninterrupted run wrote its portable state at the end (--export-portable): it
    equals the portable leaves of that run's last checkpoint. --resume-portable starts a new run
    directory from it at iteration 4 and trains iteration 5 (the compile is the session's, through
    the XLA cache)."""
    ref, _ = uninterrupted_training
    state = ref.parent / "portable.npz"
    arrays, meta = portable.load(state)
    assert not [k for k in arrays if k.startswith(".env_state") or k.startswith(".curriculum.record")]
    assert ".curriculum.o_ref" in arrays and any(k.startswith(".opt_state") for k in arrays)
    assert meta["iteration"] == 4 and meta["config"] == json.loads((ref / "config.json").read_text())
    ck = Checkpointer(ref / "checkpoints")
    stored = ck.manager.item_metadata(4)
    stored = getattr(stored, "tree", stored)
    last = ck.manager.restore(4, args=ocp.args.StandardRestore({k: np.zeros(m.shape, m.dtype) for k, m in stored.items()}))
    assert sorted(arrays) == sorted(k for k in last if portable.is_portable(k))
    for k, v in arrays.items():
        np.testing.assert_array_equal(v, np.asarray(last[k]), err_msg=k)

    run = tmp_path / "next"
    proc = run_trainer_script("import sys; from pmx.train_policy import main; sys.exit(main(sys.argv[1:]))",
                              "--out", run, *TRAIN_CLI_ARGS, "--iterations", "5", "--resume-portable", state,
                              "--export-portable", tmp_path / "after.npz", devices=1)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"started from the portable state {state} (iteration 4, psp on 1 clip" in proc.stdout
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    # the exported run's rows (they ride in the state) and then the new run's own
    lines = (run / "metrics.jsonl").read_text().splitlines()
    assert [r["iteration"] for r in rows] == [1, 2, 3, 4, 5]
    assert lines[:4] == (ref / "metrics.jsonl").read_text().splitlines()[:4]   # as written there (NaN as text)
    assert rows[4]["env_steps"] == 5 * 8 * 4
    assert "metrics.jsonl: the exported run's rows up to iteration 4, continued here" in proc.stdout
    # TensorBoard is written where the run goes on: it too holds the carried rows, then its own
    assert tb_scalars(run / "tb", "env_steps_per_s") == [(8 * 4 * i, pytest.approx(rows[i - 1]["env_steps_per_s"]))
                                                         for i in range(1, 6)]
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["resumed_from_portable"] == {"file": str(state.resolve()), "iteration": 4}
    assert Checkpointer(run / "checkpoints").latest_step() == 5
    assert portable.load(tmp_path / "after.npz")[1]["iteration"] == 5
    # a portable resume starts a new run: a folder that holds one is refused (before anything compiles)
    from pmx.train_policy import main
    assert main(["--out", str(ref), *TRAIN_CLI_ARGS, "--resume-portable", str(state)]) == 2
    assert f"{ref} already holds a run" in capsys.readouterr().err
