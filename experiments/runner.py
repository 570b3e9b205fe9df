"""The stage machinery shared by the experiment runners (``experiments.table5``, ``experiments.table3``).

A runner is a list of *units* (one command or a few, e.g. "b.estimator.full" or "d.policy.gt_psp"),
each belonging to a *stage* (a, b, c, ...) and owning one output folder. A unit is done when its folder
holds the completion stamp ``.pmx-complete`` (a JSON line: unit, seconds, date, code version), written only after
every command of the unit exited 0 -- the convention of ``experiments/pipeline.sh``. So:

* a unit with a stamp is skipped -- if the stamp records the same *spec* (the settings the unit's
  output depends on, e.g. an estimator's preset, epochs, ablation and seed): a stamped folder made
  with other settings is an error naming both, never silently reused (two runners may share one
  ``out`` folder, as Table 3 and Table 5 share their data and two estimators); a stamp of another
  code version (``code_version``: a hash of pmx's and the runners' sources) is reused with a note
  saying so (delete the folder to redo it: a fix may or may not change a stage's output);
* a stamped unit whose stamp records settings that this config only carries further (``continues``:
  a policy's ``iterations`` raised, everything else equal; an evaluation or table of such a policy)
  loses its stamp and runs again: a policy from its checkpoint (``--resume``: ``--iterations`` is the
  total to reach), an evaluation or table from scratch, on the continued policy;
* a unit without one is run again: a *resumable* unit (training with checkpoints: the estimator, a
  policy) keeps its folder and its commands are given ``--resume`` when a checkpoint exists; any other
  unit's partial folder is deleted first, so an interrupted stage's output is never taken as done;
* a failing command stops the runner with an error naming the unit, the exit status and the log
  (``OUT/logs/<unit>.log``, the command's whole output), and the log's last lines;
* ``deadline_s`` (the runner's ``--deadline-s``) stops the current command with SIGTERM once the
  runner has run that long (pmx's trainers finish the iteration, checkpoint and exit) and ends the
  runner with status 3, "rerun to continue": the way to fit a long experiment into commands of at most
  ten minutes (the GPU machine's limit);
* ``jobs`` (``--jobs``) > 1 runs up to that many units of the same stage at once (a unit waits for the
  units it ``needs``); each command then gets ``XLA_PYTHON_CLIENT_PREALLOCATE=false`` unless the
  environment sets it (JAX then takes GPU memory as it needs it instead of 75 % at start), so several
  trainings share one GPU. A failing unit stops the others
  (SIGTERM: trainers checkpoint) and the runner reports the first failure.

Configs are JSON files checked against a schema (``check_config``): a missing or unknown key, a value
of the wrong type or an unknown stage is an error naming the file.
"""

from __future__ import annotations

import argparse

import dataclasses
import datetime
import fnmatch
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from pathlib import Path
from typing import Callable, Sequence

STAMP = ".pmx-complete"
STOPPED_AT_DEADLINE = 3   # the runner's exit status when --deadline-s stopped it (rerun to continue)


class ConfigError(ValueError):
    """A config file that does not match its runner's schema."""


class StageError(RuntimeError):
    """A unit whose command failed (the message names the unit and its log)."""


class DeadlineReached(RuntimeError):
    """The runner's deadline passed; the current unit was stopped and is not stamped."""


# ---------------------------------------------------------------------------------------------
# configs


def load_config(path, schema: dict, stages: Sequence[str]) -> dict:
    """Read a JSON config and check it against ``schema`` (``check_config``)."""
    path = Path(path)
    try:
        cfg = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except json.JSONDecodeError as e:
        raise ConfigError(f"{path}: not valid JSON ({e})") from None
    check_config(cfg, schema, stages, str(path))
    return cfg


def check_config(cfg, schema: dict, stages: Sequence[str], source: str) -> None:
    """``schema`` maps each key to a type (or a tuple of types) or to a nested schema dict; every key
    is required, none other is allowed. ``cfg["stages"]`` must list known stage names."""
    _check(cfg, schema, source, "")
    unknown = [s for s in cfg.get("stages", []) if s not in stages]
    if unknown:
        raise ConfigError(f"{source}: unknown stage(s) {unknown}; the stages are {list(stages)}")


def _check(value, schema, source: str, where: str) -> None:
    if isinstance(schema, dict):
        if not isinstance(value, dict):
            raise ConfigError(f"{source}: {where or 'the config'} must be an object, got {type(value).__name__}")
        missing = [k for k in schema if k not in value]
        extra = [k for k in value if k not in schema]
        if missing:
            raise ConfigError(f"{source}: missing key(s) {[where + k for k in missing]}")
        if extra:
            raise ConfigError(f"{source}: unknown key(s) {[where + k for k in extra]} (allowed: "
                              f"{[where + k for k in schema]})")
        for k, sub in schema.items():
            _check(value[k], sub, source, f"{where}{k}.")
        return
    types = schema if isinstance(schema, tuple) else (schema,)
    # bool is an int in Python: accept it only where bool is asked for
    ok = isinstance(value, types) and not (isinstance(value, bool) and bool not in types)
    if not ok:
        names = " or ".join("null" if t is type(None) else t.__name__ for t in types)
        raise ConfigError(f"{source}: {where.rstrip('.')} must be {names}, got {value!r}")


# ---------------------------------------------------------------------------------------------
# units


@dataclasses.dataclass
class Unit:
    """One step of an experiment. ``commands(resume)`` returns the argv lists to run (``resume``:
    a resumable unit's folder already holds a checkpoint); ``after()`` (optional) runs in-process once
    the commands succeeded (e.g. writing a table), before the stamp. ``spec`` (JSON-able): the
    settings the output depends on, kept in the stamp and compared when the unit is skipped;
    ``continues(have, want)`` (optional): True when a stamp's spec ``have`` is one that ``spec``
    carries further (the unit runs again instead of being skipped or refused); ``needs``: names of
    units of the same stage that must be done first (parallel runs only: in order, they are)."""
    name: str
    stage: str
    out: Path
    commands: Callable[[bool], list[list[str]]]
    resumable: bool = False
    has_checkpoint: Callable[[Path], bool] | None = None
    after: Callable[[], None] | None = None
    spec: dict | None = None
    needs: tuple[str, ...] = ()
    continues: Callable[[dict | None, dict], bool] | None = None


def is_done(unit_out: Path) -> bool:
    return (Path(unit_out) / STAMP).is_file()


def _jsonable(x):
    return json.loads(json.dumps(x, default=str))


def code_version(root: Path = Path(__file__).resolve().parents[1]) -> str:
    """The version of the code a unit's output was made with: the first 12 hex digits of the SHA-256
    over the paths and bytes of ``pmx/**/*.py`` and ``experiments/*.py`` (works without git, e.g. on
    the GPU machine, where only the working tree travels)."""
    h = hashlib.sha256()
    for f in sorted([*root.glob("pmx/**/*.py"), *root.glob("experiments/*.py")]):
        h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:12]


def write_stamp(unit_out: Path, name: str, seconds: float, spec: dict | None = None) -> None:
    rec = {"unit": name, "seconds": round(seconds, 1),
           "finished": datetime.datetime.now().isoformat(timespec="seconds"), "code": code_version()}
    if spec is not None:
        rec["spec"] = _jsonable(spec)
    tmp = Path(unit_out) / (STAMP + ".tmp")
    tmp.write_text(json.dumps(rec) + "\n")
    os.replace(tmp, Path(unit_out) / STAMP)


def check_stamp_spec(u: Unit) -> str | None:
    """A stamped unit's recorded spec must be the unit's own (see the module docstring). Returns a
    note when the stamp records another code version (the output is still reused: settings decide,
    code changes are the user's to judge), else None."""
    path = Path(u.out) / STAMP
    try:
        rec = json.loads(path.read_text())
    except ValueError:
        raise StageError(f"{u.name}: the stamp {path} is not JSON; delete {u.out} to redo the unit") from None
    note = None
    if rec.get("code") not in (None, code_version()):
        note = (f"made by other code (pmx {rec['code']}, this is {code_version()}: "
                f"delete {u.out} to redo it with this code)")
    if u.spec is None:
        return note
    want = _jsonable(u.spec)
    have = rec.get("spec")
    if have != want:
        diff = ("no spec recorded" if have is None else
                ", ".join(f"{k}: {have.get(k)!r} there, {want.get(k)!r} here"
                          for k in sorted(set(have) | set(want)) if have.get(k) != want.get(k)))
        raise StageError(f"{u.name}: {u.out} was made with other settings ({diff}); delete it to redo the "
                         f"unit with these, or give this config another 'out'")
    return note


def stamped_spec(unit_out: Path):
    """The spec a unit's stamp records (None when it records none or cannot be read)."""
    try:
        return json.loads((Path(unit_out) / STAMP).read_text()).get("spec")
    except (OSError, ValueError, AttributeError):
        return None


def continued(u: Unit) -> bool:
    """Whether the stamped unit ``u`` is one that its spec carries further (``Unit.continues``)."""
    if u.continues is None or u.spec is None or not is_done(u.out):
        return False
    have, want = stamped_spec(u.out), _jsonable(u.spec)
    return have != want and u.continues(have, want)


def stamp_seconds(unit_out: Path) -> float | None:
    try:
        return float(json.loads((Path(unit_out) / STAMP).read_text())["seconds"])
    except (FileNotFoundError, KeyError, ValueError):
        return None


class Runner:
    """Runs units in order, skipping stamped ones (see the module docstring)."""

    def __init__(self, name: str, root: Path, deadline_s: float | None = None,
                 log: Callable[[str], None] | None = None, env: dict | None = None, jobs: int = 1):
        self.name = name
        self.root = Path(root)
        self.logs = self.root / "logs"
        self.t0 = time.monotonic()
        self.deadline_s = deadline_s
        self.log = log or (lambda s: print(s, flush=True))
        # one persistent XLA cache for the run's commands: the six policy trainings (and the two
        # estimators) share most of their compiled programs
        self.env = dict(os.environ if env is None else env)
        self.env.setdefault("JAX_COMPILATION_CACHE_DIR", str(self.root.resolve() / "xla_cache"))
        if jobs < 1:
            raise ValueError(f"jobs must be at least 1, got {jobs}")
        self.jobs = jobs
        if jobs > 1:   # several JAX processes on one GPU: memory on demand instead of 75 % each at start
            self.env.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
        self.times: dict[str, float] = {}   # stage -> seconds spent in this invocation
        self._lock = threading.Lock()
        self._stop = threading.Event()      # set when a parallel unit failed: the others stop too

    def _left(self) -> float | None:
        return None if self.deadline_s is None else self.deadline_s - (time.monotonic() - self.t0)

    def run(self, units: Sequence[Unit], only: Sequence[str] = ()) -> None:
        chosen = [u for u in units if not only or any(fnmatch.fnmatch(u.name, p) or u.stage == p for p in only)]
        if self.jobs == 1:
            for u in chosen:
                self.run_unit(u)
            return
        group: list[Unit] = []
        for u in chosen:   # consecutive units of one stage run together
            if group and u.stage != group[-1].stage:
                self._run_parallel(group)
                group = []
            group.append(u)
        if group:
            self._run_parallel(group)

    def _run_parallel(self, group: list[Unit]) -> None:
        pending = list(group)
        errors: list[BaseException] = []
        with ThreadPoolExecutor(max_workers=self.jobs) as pool:
            running: dict = {}
            while pending or running:
                busy = {u.name for u in pending} | {u.name for u in running.values()}
                for u in list(pending):
                    if len(running) >= self.jobs or errors:
                        break
                    if not any(n in busy for n in u.needs):
                        pending.remove(u)
                        running[pool.submit(self.run_unit, u)] = u
                if not running:
                    break
                finished, _ = wait(list(running), return_when=FIRST_COMPLETED)
                for f in finished:
                    running.pop(f)
                    if f.exception() is not None:
                        errors.append(f.exception())
                        self._stop.set()   # the others get SIGTERM (trainers checkpoint)
        self._stop.clear()
        if errors:   # a real failure before a deadline stop
            raise next((e for e in errors if not isinstance(e, DeadlineReached)), errors[0])

    def run_unit(self, u: Unit) -> None:
        tag = f"[{self.name}] {u.name}"
        if continued(u):
            self.log(f"{tag}: made with settings that this config carries further (stamp {u.out / STAMP}: "
                     f"{stamped_spec(u.out)}); running it again from there")
            (u.out / STAMP).unlink()
        if is_done(u.out):
            note = check_stamp_spec(u)
            self.log(f"{tag}: done ({u.out / STAMP}), skipped{'; ' + note if note else ''}")
            return
        left = self._left()
        if left is not None and left <= 0:
            raise DeadlineReached(f"{tag}: not started, the deadline ({self.deadline_s:g} s) has passed")
        resume = False
        if u.out.exists():
            if u.resumable and u.has_checkpoint is not None and u.has_checkpoint(u.out):
                resume = True
                self.log(f"{tag}: resuming from the checkpoint in {u.out}")
            else:
                self.log(f"{tag}: removing the unfinished output {u.out}")
                shutil.rmtree(u.out) if u.out.is_dir() else u.out.unlink()
        u.out.mkdir(parents=True, exist_ok=True)
        self.logs.mkdir(parents=True, exist_ok=True)
        log_path = self.logs / f"{u.name}.log"
        t0 = time.monotonic()
        self.log(f"{tag}: running (log {log_path})")
        try:
            commands = u.commands(resume)
        except (OSError, ValueError) as e:   # e.g. a previous stage's output is missing
            raise StageError(f"{tag} failed before its commands: {e}") from e
        with open(log_path, "a") as lf:
            for argv in commands:
                lf.write(f"$ {' '.join(map(str, argv))}\n")
                lf.flush()
                self._run_command(tag, [str(a) for a in argv], lf, log_path)
        if u.after is not None:
            try:
                u.after()
            except Exception as e:   # noqa: BLE001 -- any failure of the step is the stage's error
                raise StageError(f"{tag} failed: {type(e).__name__}: {e} (log {log_path})") from e
        dt = time.monotonic() - t0
        write_stamp(u.out, u.name, dt, u.spec)
        with self._lock:
            self.times[u.stage] = self.times.get(u.stage, 0.0) + dt
        self.log(f"{tag}: done in {dt:.1f} s")

    def _run_command(self, tag: str, argv: list[str], lf, log_path: Path) -> None:
        proc = subprocess.Popen(argv, stdout=lf, stderr=subprocess.STDOUT, env=self.env)
        stopped_at = None   # when SIGTERM was sent (deadline, or another parallel unit failed)
        while True:
            try:
                rc = proc.wait(timeout=1.0)
                break
            except subprocess.TimeoutExpired:
                pass
            left = self._left()
            if stopped_at is None and ((left is not None and left <= 0) or self._stop.is_set()):
                why = (f"the deadline ({self.deadline_s:g} s) passed" if not self._stop.is_set()
                       else "another unit failed")
                self.log(f"{tag}: {why}: SIGTERM to pid {proc.pid} (it checkpoints and exits)")
                proc.send_signal(signal.SIGTERM)
                stopped_at = time.monotonic()
            elif stopped_at is not None and time.monotonic() - stopped_at > 120.0:   # grace for the checkpoint
                proc.kill()
                rc = proc.wait()
                break
        if stopped_at is not None:
            raise DeadlineReached(f"{tag}: stopped (exit {rc}); rerun the same command to continue (log {log_path})")
        if rc != 0:
            tail = _tail(log_path, 15)
            raise StageError(f"{tag} failed: `{' '.join(argv)}` exited with status {rc}; log {log_path}"
                             + ("\n--- last lines ---\n" + tail if tail else ""))


def _tail(path: Path, n: int) -> str:
    try:
        return "\n".join(Path(path).read_text(errors="replace").splitlines()[-n:])
    except FileNotFoundError:
        return ""


def parser(name: str, doc: str | None, only_example: str = "") -> argparse.ArgumentParser:
    """The command line both runners share: ``--config`` (experiments/NAME_cpu.json or NAME_gpu.json),
    ``--out`` and ``--results`` (default: the config's), ``--only`` and ``--deadline-s``."""
    p = argparse.ArgumentParser(prog=f"python -m experiments.{name}", description=doc,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", required=True, help=f"experiments/{name}_cpu.json or experiments/{name}_gpu.json")
    p.add_argument("--out", help="run folder (default: the config's 'out')")
    p.add_argument("--results", help="table folder (default: the config's 'results')")
    p.add_argument("--only", nargs="+", default=(), help=f"run only these units or stages (globs{only_example})")
    p.add_argument("--deadline-s", type=float, help="stop (SIGTERM, checkpoint) after this many seconds; exit 3")
    p.add_argument("--jobs", type=int, default=1,
                   help="units of one stage run at once (e.g. 6 policy trainings sharing a GPU; default 1)")
    return p


def main_wrapper(name: str, body: Callable[[], Runner]) -> int:
    """Run ``body`` and turn the runner's errors into an exit status and a message."""
    try:
        runner = body()
    except ConfigError as e:
        print(f"[{name}] error: {e}", file=sys.stderr)
        return 2
    except StageError as e:
        print(f"[{name}] error: {e}", file=sys.stderr)
        return 1
    except DeadlineReached as e:
        print(f"[{name}] {e}", file=sys.stderr)
        return STOPPED_AT_DEADLINE
    if runner.times:
        print(f"[{name}] wall clock per stage in this invocation: "
              + ", ".join(f"{k} {v:.0f} s" for k, v in runner.times.items()), flush=True)
    return 0


def python() -> str:
    """The interpreter of the runner itself (so a venv's ``python -m experiments.table5`` uses that venv)."""
    return sys.executable
