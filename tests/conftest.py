"""Shared fixtures. The few real recordings the suite reads are committed in tests/data/ (see its README.md
for source, licence and credit), so a clean clone tests them too."""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

import pytest

import pmx  # noqa: F401  (sets MUJOCO_GL for headless rendering before mujoco is imported)

# One XLA compilation cache for the whole session, shared by the tests and the commands they start
# (through the environment): a program that several tests (or a test and a CLI subprocess) compile
# is compiled once per run. A fresh temporary directory each session, removed at its end, unless
# PMX_TEST_XLA_CACHE names one to keep between runs. Loading a cached CPU executable makes XLA log an
# ERROR line per entry about tuning flags of the very machine that wrote it ("+prefer-no-gather is
# not supported"): TF_CPP_MIN_LOG_LEVEL=3 keeps those off the tests' stderr, where they would bury a
# failing command's own message (an explicit setting is kept). See docs/testing.md.
# PMX_TEST_XLA_CACHE=off runs without it (to measure what it saves).
_CACHE_SETTING = os.environ.get("PMX_TEST_XLA_CACHE", "")
_KEEP_XLA_CACHE = bool(_CACHE_SETTING)
XLA_CACHE = None if _CACHE_SETTING == "off" else (_CACHE_SETTING or tempfile.mkdtemp(prefix="pmx-xla-cache-"))
if XLA_CACHE is not None:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = XLA_CACHE
    os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0.5"
    os.environ["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"] = "0"
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")

    import jax  # noqa: E402  (after the environment above; a jax imported earlier is set here too)

    jax.config.update("jax_compilation_cache_dir", XLA_CACHE)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)

# The suite's programs are compiled without XLA's expensive optimisations (jax_disable_most_optimizations,
# also in the commands tests start, through the environment): compiling dominates the suite (an MJX
# step of the G1 takes 30-45 s to compile with them on the 2-core box, a training iteration 75-130 s)
# while the programs then run only a few steps, so this cuts the suite's CPU time by about a quarter
# (docs/testing.md). What the tests check does not depend on it: they compare runs made under the same
# setting, or closed forms and recorded values within tolerances. PMX_TEST_XLA_OPT=full compiles as
# the commands do outside the tests (an explicit JAX_DISABLE_MOST_OPTIMIZATIONS is kept).
if os.environ.get("PMX_TEST_XLA_OPT", "") != "full":
    os.environ.setdefault("JAX_DISABLE_MOST_OPTIMIZATIONS", "1")
    import jax  # noqa: E402

    jax.config.update("jax_disable_most_optimizations",
                      os.environ["JAX_DISABLE_MOST_OPTIMIZATIONS"].lower() in ("1", "true", "yes", "on"))

REPO = Path(__file__).resolve().parents[1]
TEST_DATA = REPO / "tests" / "data"


def data_file(name: str) -> Path:
    """A committed real recording in tests/data/ (a missing one is a broken checkout: an error, no skip)."""
    path = TEST_DATA / name
    if not path.is_file():
        raise FileNotFoundError(f"{path}: real recording missing from tests/data/ (see tests/data/README.md)")
    return path


@pytest.fixture
def real_data():
    return data_file


@pytest.fixture(scope="module")
def fast_compile():
    """For modules of tiny models, where compile time dominates: skip XLA's heavy optimisations
    while the module runs (use with ``pytestmark = pytest.mark.usefixtures("fast_compile")``), also
    under PMX_TEST_XLA_OPT=full."""
    import jax
    old = jax.config.read("jax_disable_most_optimizations")
    jax.config.update("jax_disable_most_optimizations", True)
    yield
    jax.config.update("jax_disable_most_optimizations", old)


def pytest_unconfigure(config):
    if XLA_CACHE is not None and not _KEEP_XLA_CACHE:
        shutil.rmtree(XLA_CACHE, ignore_errors=True)


# The policy trainer's command line as the interruption test and the two-device test
# (test_training_runs.py, test_two_devices.py) run it: a tiny PSP run that saves two checkpoints.
TRAIN_CLI_ARGS = ("--num-envs", "8", "--num-minibatches", "2", "--unroll-length", "4", "--num-epochs", "1",
                  "--iterations", "4", "--checkpoint-every", "2")


def run_trainer_script(script: str, *args, devices: int | None = None, timeout: int = 900):
    """``python -c script *args`` in the repository root (the session's XLA cache travels in the
    environment); ``devices``: that many virtual CPU devices."""
    import subprocess
    import sys
    env = dict(os.environ)
    if devices is not None:
        env["XLA_FLAGS"] = " ".join(f for f in env.get("XLA_FLAGS", "").split()   # keep the caller's other flags
                                    if not f.startswith("--xla_force_host_platform_device_count"))
        env["XLA_FLAGS"] = f"{env['XLA_FLAGS']} --xla_force_host_platform_device_count={devices}".strip()
    return subprocess.run([sys.executable, "-c", script, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=REPO)


# ``python -m pmx.train_policy ARGS`` as ``python -c RECORDING_TRAINER RECORD ARGS``: each iteration
# appends "<local devices> <sharding of the env state it receives>" to RECORD/sharding.txt, and the
# trainer's parameters (policy and value network) after each iteration go to RECORD/params.npz
RECORDING_TRAINER = """
import sys
from pathlib import Path
import jax, numpy as np
from pmx.rl.train import Trainer
from pmx.train_policy import main
record = Path(sys.argv[1])
record.mkdir(parents=True, exist_ok=True)
iteration = Trainer.iteration
def recording(self, ts):
    with open(record / "sharding.txt", "a") as f:
        f.write(f"{len(jax.local_devices())} {ts.env_state.pipeline_state.qpos.sharding}\\n")
    ts, metrics = iteration(self, ts)
    np.savez(record / "params.npz", *[np.asarray(x) for x in jax.tree_util.tree_leaves(ts.params)])
    return ts, metrics
Trainer.iteration = recording
sys.exit(main(sys.argv[2:]))
"""


def _shared_root(tmp_path_factory, worker_id: str) -> Path:
    """The folder all pytest-xdist workers of this run share (the parent of their base temps), or the
    base temp itself in a run without workers (whose parent is shared with other pytest runs)."""
    base = tmp_path_factory.getbasetemp()
    return base if worker_id == "master" else base.parent


@pytest.fixture(scope="session")
def uninterrupted_training(tmp_path_factory, worker_id):
    """One uninterrupted ``python -m pmx.train_policy`` with ``TRAIN_CLI_ARGS`` on one device, as
    ``(run directory, record directory)`` (``RECORDING_TRAINER``): what the interrupted-and-resumed
    run must equal bit for bit, and what the two-device run must equal up to reduction order. One run
    (and one compile) serves all its users, also across the pytest-xdist workers of ``make test``: the
    first worker to need it makes it (an exclusive lock file), the others wait for its ``.done`` (or
    ``.failed``) marker. It also writes its portable training state to ``portable.npz`` beside the
    run directory (``--export-portable``)."""
    base = _shared_root(tmp_path_factory, worker_id) / "uninterrupted"
    lock, done, failed = Path(f"{base}.lock"), base / ".done", base / ".failed"
    try:
        os.close(os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:   # another worker makes it
        deadline = time.monotonic() + 1500
        while not (done.exists() or failed.exists()):
            if time.monotonic() > deadline:
                pytest.fail(f"{base}: the worker making the uninterrupted run did not finish in 1500 s")
            time.sleep(2.0)
        if failed.exists():
            pytest.fail(f"{base}: the uninterrupted run failed in another worker:\n{failed.read_text()[-3000:]}")
        return base / "run", base / "record"
    base.mkdir(parents=True)
    proc = run_trainer_script(RECORDING_TRAINER, base / "record", "--out", base / "run", *TRAIN_CLI_ARGS,
                              "--export-portable", base / "portable.npz", devices=1)
    if proc.returncode != 0:
        failed.write_text(proc.stderr)
    else:
        done.touch()
    assert proc.returncode == 0, proc.stderr[-3000:]
    return base / "run", base / "record"


# The longest file (several trainer subprocesses on one shared run, ~9 min on the 2-core box) first:
# with two pytest-xdist workers (`make test`, a file per worker) it then runs beside the rest of the
# suite instead of starting last. A stable sort: every other test keeps its order.
# The two-device test uses the same run and goes last: by then the other worker has made that run.
LONGEST_FILE = "test_training_runs.py"
LAST_FILE = "test_two_devices.py"


def pytest_collection_modifyitems(session, config, items):
    items.sort(key=lambda item: 0 if item.path.name == LONGEST_FILE else 2 if item.path.name == LAST_FILE else 1)


class TrainerStopped(Exception):
    """Raised by ``written_train_config``'s stand-in once config.json is written."""


def written_train_config(tmp_path, monkeypatch, argv) -> dict:
    """The config.json ``python -m pmx.train_policy`` writes for ``argv`` (``--out`` is ``tmp_path/run``),
    the command stopped right after writing it: a stand-in trainer that compiles nothing, then a
    stop where the checkpointer would be made."""
    import json
    import types

    from pmx import train_policy as tp

    def stop(*a, **k):
        raise TrainerStopped
    monkeypatch.setattr(tp, "Trainer", lambda *a, **k: types.SimpleNamespace(init=lambda: None))
    monkeypatch.setattr(tp, "Checkpointer", stop)
    out = tmp_path / "run"
    with pytest.raises(TrainerStopped):
        tp.main(["--out", str(out), *argv])
    return json.loads((out / "config.json").read_text())

