"""The portable training state: a policy training that can continue on another machine.

A full checkpoint (``pmx.run.checkpoint``, orbax) holds the whole ``TrainingState``, including the
per-world arrays: the MJX env state of every world and the curriculum's per-world records
``record_sum`` / ``record_count`` (N, T_max) and ``ep_length`` (N,). For 4096 worlds on a
48-clip library that is hundreds of MB, too much to bring back from (or send to) a GPU machine
that is returned between sessions. The portable state is everything else, which does not grow
with the number of worlds: network parameters, optimiser state (Adam moments, learning rate),
observation normaliser, the adaptive-sampling statistics ``bin_failed`` / ``clip_failed``, the
curriculum's stage, o_ref, o_human and counters, PBHC's tracking factors, the RNG and the
iteration, together with the run's ``config.json`` content and its library record, and the text
of its log files (``metrics.jsonl``, ``clips.jsonl``: version 2), which the continued run's log
files start from, so its learning curves are whole.

One file: a compressed ``.npz`` whose arrays are keyed by their pytree path, as in a checkpoint
(``Checkpointer._flat``: ``.params.policy['params']['hidden_0']['kernel']``,
``.curriculum.o_ref``, ...), plus ``__portable__``: the UTF-8 JSON metadata as a uint8 array (so
``np.load`` reads it without pickle). ``python -m pmx.train_policy --export-portable FILE`` writes
it at the end of training and when a stop request ends the run; ``--resume-portable FILE`` starts
a new run directory from it.

The one difference from ``--resume``: the worlds start fresh. ``restore`` resets all of them from a
key folded out of the state's RNG (``jax.random.fold_in(rng, RESET_SALT)``; the state's RNG itself
is kept, so the iterations draw what they would have drawn) with the restored task parameters
(o_ref, start-bin and clip failure statistics), and the curriculum's per-world records start at
zero. The episodes in flight at the export are lost, so a portable resume is not bit-for-bit the
uninterrupted run; everything the learning itself carries is restored exactly.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import jax
import numpy as np

from pmx import safe_load
from pmx.rl.train import strong_types, task_params
from pmx.run.checkpoint import Checkpointer, CheckpointError
from pmx.run.metrics_log import drop_rows_after

FORMAT = "pmx-portable-training-state"
VERSION = 2            # 2: the run's log files ride along (LOG_PREFIX); version 1 files are read too
READABLE_VERSIONS = (1, 2)
META_KEY = "__portable__"
LOG_PREFIX = "__log__/"   # + a run file's name (metrics.jsonl, clips.jsonl): its text as uint8
LOG_FILES = ("metrics.jsonl", "clips.jsonl")
# the per-world leaves that the portable state leaves out (their pytree-path prefixes)
PER_WORLD = (".env_state", ".curriculum.record_sum", ".curriculum.record_count", ".curriculum.ep_length")
RESET_SALT = 0x70727462   # folded into the state's RNG for the fresh worlds' reset
TRANSFER_LIMIT = 16 * 2 ** 20   # what one file coming back from the GPU machine may weigh


class PortableError(CheckpointError):
    """A portable training state that cannot be read or does not fit the run."""


def is_portable(key: str) -> bool:
    """Whether the flat key of a ``TrainingState`` leaf belongs to the portable state."""
    return not any(key == p or key.startswith(p + ".") or key.startswith(p + "[") for p in PER_WORLD)


def portable_arrays(ts) -> dict[str, np.ndarray]:
    """The portable leaves of a training state, keyed by pytree path (host numpy arrays)."""
    return {k: v for k, v in Checkpointer._flat(jax.device_get(ts)).items() if is_portable(k)}


def save(path, ts, config: dict, run_dir=None) -> Path:
    """Write the portable state of ``ts`` and the run's ``config`` (``pmx.train_policy.run_config``:
    it holds the library record) to ``path``, atomically (a temporary file renamed when complete,
    so a cut-short write never replaces a good file), with the text of ``run_dir``'s log files
    (``LOG_FILES`` that exist: the run's learning curves, which the continued run takes over).
    Returns the path."""
    path = Path(path)
    arrays = portable_arrays(ts)
    logs = {}
    for name in LOG_FILES if run_dir is not None else ():
        f = Path(run_dir) / name
        if f.is_file():
            logs[LOG_PREFIX + name] = np.frombuffer(f.read_bytes(), np.uint8)
    meta = {"format": FORMAT, "version": VERSION, "iteration": int(np.asarray(jax.device_get(ts.iteration))),
            "config": json.loads(json.dumps(config, default=str)), "library": config.get("library"),
            "per_world_left_out": list(PER_WORLD), "jax": jax.__version__,
            "arrays": {k: [list(v.shape), str(v.dtype)] for k, v in arrays.items()},
            "logs": sorted(k[len(LOG_PREFIX):] for k in logs)}
    if META_KEY in arrays or any(k.startswith(LOG_PREFIX) for k in arrays):
        raise ValueError(f"a training-state leaf is named {META_KEY!r} or starts with {LOG_PREFIX!r}")
    blob = np.frombuffer(json.dumps(meta, sort_keys=True).encode(), np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays, **logs, **{META_KEY: blob})
    os.replace(tmp, path)
    return path


def load(path) -> tuple[dict[str, np.ndarray], dict]:
    """``(arrays, metadata)`` of a portable state file; a ``PortableError`` naming the file when it is
    missing, truncated or corrupt, not a portable state, or of another format version."""
    path = Path(path)
    if not path.is_file():
        raise PortableError(f"{path}: no such portable training state file")
    try:
        stored = safe_load.read_npz(path)   # every member read: a CRC error shows here; no pickles
    except safe_load.UntrustedFileError as e:
        raise PortableError(f"{path}: not a readable portable training state, the file is truncated or "
                            f"corrupt ({e.problem[:200]})") from None
    if META_KEY not in stored:
        raise PortableError(f"{path}: an .npz without {META_KEY!r} metadata, not a pmx portable training state "
                            f"(written by python -m pmx.train_policy --export-portable)")
    try:
        meta = json.loads(stored.pop(META_KEY).tobytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise PortableError(f"{path}: its {META_KEY!r} metadata is not JSON ({e})") from e
    if meta.get("format") != FORMAT:
        raise PortableError(f"{path}: format {meta.get('format')!r}, expected {FORMAT!r}")
    if meta.get("version") not in READABLE_VERSIONS:
        raise PortableError(f"{path}: portable state version {meta.get('version')!r}; this pmx reads versions "
                            f"{', '.join(map(str, READABLE_VERSIONS))}")
    logs = {k[len(LOG_PREFIX):]: stored.pop(k).tobytes() for k in list(stored) if k.startswith(LOG_PREFIX)}
    if sorted(logs) != sorted(meta.get("logs", [])):
        raise PortableError(f"{path}: its log files {sorted(logs)} are not those its metadata lists "
                            f"{sorted(meta.get('logs', []))}")
    meta["log_texts"] = logs
    listed = meta.get("arrays", {})
    if sorted(listed) != sorted(stored):
        raise PortableError(f"{path}: its arrays are not those its metadata lists (missing "
                            f"{sorted(set(listed) - set(stored))[:5]}, unlisted {sorted(set(stored) - set(listed))[:5]})")
    return stored, meta


def restore_logs(meta: dict, run_dir, iteration: int) -> list[str]:
    """Write the log files a portable state carried (``load``'s ``meta``) into the new run directory
    ``run_dir``, keeping the rows up to ``iteration`` (the state's), so that the continued run's
    ``metrics.jsonl`` / ``clips.jsonl`` hold the whole learning curve. Returns the names written."""
    written = []
    for name, text in sorted((meta.get("log_texts") or {}).items()):
        if name not in LOG_FILES:
            raise PortableError(f"a portable state carries an unknown log file {name!r}")
        f = Path(run_dir) / name
        f.write_bytes(text)
        drop_rows_after(f, "iteration", int(iteration))
        written.append(name)
    return written


def restore(trainer, arrays: dict[str, np.ndarray], where) -> object:
    """A ``TrainingState`` for ``trainer`` (``pmx.rl.train.Trainer``) from the portable ``arrays``
    (``load``): every portable leaf as stored (checked against the trainer's state: the same keys,
    shapes and dtypes, else a ``PortableError`` naming ``where``), fresh worlds reset from
    ``fold_in(rng, RESET_SALT)`` with the restored task parameters, and empty curriculum records."""

    template = trainer.init()
    leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
    expected = portable_arrays(template)
    missing, extra = sorted(set(expected) - set(arrays)), sorted(set(arrays) - set(expected))
    if missing or extra:
        raise PortableError(f"{where}: the portable state's arrays are not those of this run's training state "
                            f"(another pmx version or policy settings): it lacks {missing[:5] or 'none'} and holds "
                            f"{extra[:5] or 'none'}")
    for k, v in expected.items():
        if arrays[k].shape != v.shape or arrays[k].dtype != v.dtype:
            raise PortableError(f"{where}: {k} is {arrays[k].dtype}{list(arrays[k].shape)}, this run's state has "
                                f"{v.dtype}{list(v.shape)} (another motion library or network size?)")
    out = []
    for path, leaf in leaves:
        key = jax.tree_util.keystr(path)
        out.append(jax.numpy.asarray(arrays[key]) if key in arrays else leaf)
    ts = jax.tree_util.tree_unflatten(treedef, out)
    worlds = trainer.reset_worlds(jax.random.fold_in(ts.rng, RESET_SALT), task_params(ts))
    return trainer.place(strong_types(ts.replace(env_state=worlds)))


def size_note(path) -> str:
    """``"<size> MiB"`` of a written file, with a warning when it exceeds the GPU machine's
    transfer limit."""
    size = Path(path).stat().st_size
    note = f"{size / 2 ** 20:.2f} MiB"
    if size > TRANSFER_LIMIT:
        note += f" (more than the {TRANSFER_LIMIT // 2 ** 20} MiB a file may weigh to come back from the GPU machine)"
    return note


def describe(meta: dict) -> str:
    """One line on what a portable state holds (for the resume message)."""
    cfg = meta.get("config", {})
    clips = len((meta.get("library") or {}).get("clips", []))
    return (f"iteration {meta.get('iteration')}, {cfg.get('policy')} on {clips} clip{'s' * (clips != 1)}, "
            f"written with jax {meta.get('jax')}")

