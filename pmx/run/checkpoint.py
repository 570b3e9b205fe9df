"""Orbax checkpoints of a whole training-state pytree (the policy trainer's ``TrainingState``: params,
optimiser, normaliser, curriculum, task parameters, environment state, RNG, iteration; the
estimator's train state), written synchronously and atomically: orbax writes
step N into ``N.orbax-checkpoint-tmp`` and renames it to ``N`` once complete, so a save cut short
(a second Ctrl-C, a kill) leaves a temporary folder that is never counted as a checkpoint, every
finished checkpoint stays, and ``--resume`` continues bit-for-bit from the newest finished one (a
resumed trainer deletes the temporary folder, ``remove_unfinished``). A finished checkpoint whose
files were damaged afterwards (cut short by a full disk or a copy, overwritten) is reported by
``resume``, which sets it aside (``<step>.damaged``) and continues from the newest intact one.

A failed orbax read leaves tensorstore callbacks aimed at the event loop orbax has closed; their
"Event loop is closed" errors, asyncio's "Future exception was never retrieved" lines for the failed
tensorstore reads (logged whenever the garbage collector meets their futures), and orbax's absl log
lines about the unreadable files are kept off stderr (``_quiet_failed_reads``): the
``CheckpointError`` says what happened."""

from __future__ import annotations

import contextlib
import logging
import shutil
import sys
from pathlib import Path

import jax
import numpy as np
import orbax.checkpoint as ocp


class CheckpointError(RuntimeError):
    pass


class DamagedCheckpointError(CheckpointError):
    """A finished checkpoint whose files cannot be read (another, older one may be intact)."""


DAMAGED_SUFFIX = ".damaged"   # a damaged checkpoint set aside by ``resume``; orbax counts no such folder
_CLOSED_LOOP = "Event loop is closed"


def _drop_closed_loop_errors(previous):
    """An ``sys.unraisablehook`` that drops the closed-loop errors of a failed orbax read (only
    those) and passes everything else to ``previous``."""
    def hook(unraisable):
        exc = unraisable.exc_value
        if not (isinstance(exc, RuntimeError) and str(exc) == _CLOSED_LOOP):
            previous(unraisable)
    hook.pmx_drops_closed_loop = True
    return hook


_NEVER_RETRIEVED = ("Future exception was never retrieved", "Task exception was never retrieved")


class _DropUnretrievedReadErrors(logging.Filter):
    """Drops asyncio's log records about the never-retrieved exception of a tensorstore read (the
    failed read of a damaged checkpoint, whose error ``restore`` has already turned into a
    ``CheckpointError``); every other record passes."""

    def filter(self, record: logging.LogRecord) -> bool:
        if not str(record.msg).startswith(_NEVER_RETRIEVED):
            return True
        exc = record.exc_info[1] if record.exc_info else None
        return not (exc is not None and "tensorstore" in str(exc))


@contextlib.contextmanager
def _quiet_failed_reads():
    """While orbax reads: its absl log lines off stderr; and, for the rest of the process (the
    callbacks and futures of a failed read outlive it), tensorstore's "Event loop is closed" errors
    and asyncio's never-retrieved lines about its failed reads dropped."""
    if not getattr(sys.unraisablehook, "pmx_drops_closed_loop", False):
        sys.unraisablehook = _drop_closed_loop_errors(sys.unraisablehook)
    aio = logging.getLogger("asyncio")
    if not any(isinstance(f, _DropUnretrievedReadErrors) for f in aio.filters):
        aio.addFilter(_DropUnretrievedReadErrors())
    absl = logging.getLogger("absl")
    level = absl.level
    absl.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        absl.setLevel(level)


class Checkpointer:
    def __init__(self, directory: Path, max_to_keep: int = 3,
                 mismatch_hint: str = "the run's settings differ from the checkpoint's"):
        """``mismatch_hint`` ends the error for a leaf of the wrong shape: what the caller's user
        most likely changed (the policy trainer names --num-envs and the motion)."""
        self.directory = Path(directory).absolute()
        self.mismatch_hint = mismatch_hint
        with _quiet_failed_reads():   # the manager reads every checkpoint's metadata
            self.manager = ocp.CheckpointManager(
                self.directory, item_handlers=ocp.StandardCheckpointHandler(),   # so a new manager reads metadata
                options=ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True,
                                                     enable_async_checkpointing=False))

    def latest_step(self) -> int | None:
        """The newest finished checkpoint on disk (read again, not orbax's in-memory list, which
        counts a step before its save has finished)."""
        with _quiet_failed_reads():
            self.manager.reload()
            return self.manager.latest_step()

    def unfinished(self) -> list[Path]:
        """Temporary folders of saves that did not finish (ignored by ``latest_step``/``restore``)."""
        if not self.directory.is_dir():
            return []
        return sorted(p for p in self.directory.iterdir() if p.is_dir() and ocp.utils.TMP_DIR_SUFFIX in p.name)

    def remove_unfinished(self) -> list[Path]:
        """Delete the temporary folders of saves that were cut short; only for the process that owns
        the directory (a resumed trainer), never for a reader, as a save may be in progress."""
        cut = self.unfinished()
        for p in cut:
            shutil.rmtree(p)
        return cut

    def final_note(self) -> str:
        """For the message after a stop: which checkpoint ``--resume`` will use (the newest finished
        one on disk) and any unfinished save that it ignores."""
        latest = self.latest_step()
        text = (f"checkpoint {latest} ({self.directory / str(latest)}) is the final one (continue with --resume)"
                if latest is not None else f"no finished checkpoint in {self.directory}")
        cut = self.unfinished()
        if cut:
            text += f"; the unfinished {', '.join(p.name for p in cut)} is ignored"
        return text

    @staticmethod
    def _flat(state) -> dict:
        """Leaves keyed by their pytree path; orbax cannot store empty arrays, so those (e.g. the
        activations of a model without activation states) are left to the template on restore."""
        leaves, _ = jax.tree_util.tree_flatten_with_path(state)
        return {jax.tree_util.keystr(path): np.asarray(leaf) for path, leaf in leaves if np.size(leaf) > 0}

    def save(self, step: int, state) -> None:
        self.manager.save(step, args=ocp.args.StandardSave(self._flat(state)), force=True)
        self.manager.wait_until_finished()

    def restore(self, template, step: int | None = None, migrate=None):
        """``(state, step)``: the checkpoint ``step`` (default the newest finished one) in the structure
        of ``template``. Every array on disk is read; ``migrate(arrays, where)`` (optional) may map a
        checkpoint of an older layout, a dict keyed by pytree path, to the template's. A
        ``CheckpointError`` naming the checkpoint when it cannot be read, when its arrays are not the
        template's (the paths missing or extra), or when a shape differs."""
        step = self.latest_step() if step is None else step
        if step is None:
            raise CheckpointError(f"{self.directory}: no checkpoint to resume from")
        where = self.directory / str(step)
        flat_template = self._flat(template)
        try:
            with _quiet_failed_reads():
                stored = self.manager.item_metadata(step)
                stored = getattr(stored, "tree", stored)   # orbax returns the tree or a TreeMetadata around it
                if stored is None:
                    raise ValueError("orbax found no readable metadata of the arrays")
                abstract = {k: np.zeros(m.shape, m.dtype) for k, m in stored.items()}
                restored = self.manager.restore(step, args=ocp.args.StandardRestore(abstract))
        except Exception as e:  # orbax raises several types for truncated / foreign files
            raise DamagedCheckpointError(f"{where}: cannot restore checkpoint "
                                         f"({type(e).__name__}: {str(e)[:300]})") from e
        if migrate is not None:
            restored = migrate(dict(restored), where)
        missing, extra = sorted(set(flat_template) - set(restored)), sorted(set(restored) - set(flat_template))
        if missing or extra:
            raise CheckpointError(f"{where}: the checkpoint's arrays are not those of the run's state (written by "
                                  f"another version or for other settings): it lacks {missing[:5] or 'none'}, and "
                                  f"holds {extra[:5] or 'none'} that the state has not")
        leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
        out = []
        for path, leaf in leaves:
            key = jax.tree_util.keystr(path)
            if key in restored:
                value = np.asarray(restored[key])
                if value.shape != np.shape(leaf):
                    raise CheckpointError(f"{where}: {key} has shape {value.shape}, "
                                          f"the run expects {np.shape(leaf)} ({self.mismatch_hint})")
                out.append(jax.numpy.asarray(value, dtype=np.asarray(leaf).dtype))
            else:
                out.append(leaf)
        return jax.tree_util.tree_unflatten(treedef, out), step

    def resume(self, template, migrate=None, report=None):
        """``(state, step, damaged)`` for the process that owns the directory (a resumed trainer):
        ``restore`` of the newest checkpoint that can be read. Each newer one that cannot
        (``DamagedCheckpointError``) is set aside as ``<step>.damaged`` (so that the run saves that
        step again), reported through ``report(message)`` and listed in ``damaged``; a checkpoint
        that reads but does not fit ``template`` is an error, as in ``restore``. ``CheckpointError``
        when no checkpoint is intact."""
        damaged = []
        while True:
            step = self.latest_step()
            if step is None:
                if damaged:
                    raise CheckpointError(f"{self.directory}: no intact checkpoint to resume from (damaged, set "
                                          f"aside: {', '.join(map(str, damaged))})")
                raise CheckpointError(f"{self.directory}: no checkpoint to resume from")
            try:
                state, step = self.restore(template, step, migrate)
                return state, step, damaged
            except DamagedCheckpointError as e:
                aside = self._set_aside(step)
                damaged.append(step)
                if report is not None:
                    report(f"{e}; set aside as {aside}, trying the checkpoint before it")

    def _set_aside(self, step: int) -> Path:
        """Rename the checkpoint ``step`` to ``<step>.damaged`` (``.damaged2`` ... if taken)."""
        src = self.directory / str(step)
        dst, n = src.with_name(src.name + DAMAGED_SUFFIX), 1
        while dst.exists():
            n += 1
            dst = src.with_name(f"{src.name}{DAMAGED_SUFFIX}{n}")
        src.rename(dst)
        with _quiet_failed_reads():   # reload reads the other checkpoints' metadata, damaged ones too
            self.manager.reload()
        return dst

    def close(self):
        self.manager.close()
