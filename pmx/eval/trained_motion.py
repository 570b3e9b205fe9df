"""The motion a policy bundle was trained on: the default of ``--motion``, and the check that an
evaluation's clips are the run's.

A bundle of a run since motion libraries records every clip it trained on (``policy.json["library"]``,
``MotionLibrary.record()``): its name, its source (a file, or ``DEFAULT_MOTION_SOURCE`` for the
bundled default motion) and its content hash (``pmx.motion.library.clip_sha256``: of the clip at
the control rate, after resampling, whatever its file's name or format). An older bundle records
only the ``motion`` it was given (a path or the default) and no hash: its clips are matched by file
name, and the evaluation says so (``recorded_clips``).

``trained_library``: the run's own clips, loaded as training loaded them (the bundled default
regenerated, files at the bundle's ``input_fps``), each checked against its recorded hash: a file
that is gone or whose content changed is a ``TrainedMotionError`` naming the file and the flag to
pass. ``check_clips``: the clips of an evaluation's library must be among the run's (by content
hash; for an older bundle by file name); another clip is a ``TrainedMotionError`` naming both,
unless the caller allows other motions (``--allow-other-motion``: a policy evaluated on purpose on
another reference, e.g. a ground truth it never saw)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from pmx.control_rate import CONTROL_FPS
from pmx.motion.format import MotionFileError, check_control_rate_motion
from pmx.motion.library import (DEFAULT_MOTION_NAME, DEFAULT_MOTION_SOURCE, MotionLibrary, clip_hashes,
                               load_clip)

MOTION_FLAG = "--motion FILE"
OTHER_FLAG = "--allow-other-motion"


class TrainedMotionError(ValueError):
    """The run's motion cannot be had, or an evaluation's clip is not the run's: the message names
    the file(s) and the flag that would do."""


@dataclasses.dataclass(frozen=True)
class RecordedClip:
    """A clip a bundle records having trained on."""
    name: str
    source: str                # a file path, or DEFAULT_MOTION_SOURCE
    sha256: str | None = None  # clip_sha256 (None: an older bundle, matched by file name)

    @property
    def file_name(self) -> str:
        """The name the clip is matched by without a hash: its file's stem (the default motion's name)."""
        return DEFAULT_MOTION_NAME if self.source == DEFAULT_MOTION_SOURCE else Path(self.source).stem

    def describe(self) -> str:
        return f"{self.name} ({self.source}" + (f", content sha256 {self.sha256[:12]}...)" if self.sha256 else ")")


def bundle_name(bundle) -> str:
    """How messages name a bundle: its policy.json when loaded from one."""
    src = getattr(bundle, "source", None)
    return str(src) if src is not None else "the policy bundle"


def recorded_clips(bundle) -> list[RecordedClip]:
    """The clips the bundle records having trained on, in training's library order: from
    ``policy.json["library"]`` with their content hashes, else (an older bundle) from its ``motion``
    (a path, a list of paths, or the default) without; [] when it records no motion (a hand-built
    bundle, ``pmx.eval.reference_bundle``)."""
    meta = bundle.meta
    if meta.get("library"):
        return [RecordedClip(str(c["name"]), str(c.get("source", "")), c.get("sha256") or None)
                for c in meta["library"]["clips"]]
    motion = meta.get("motion")
    sources = [motion] if isinstance(motion, str) and motion else list(motion) if isinstance(motion, list) else []
    return [RecordedClip(DEFAULT_MOTION_NAME if s == DEFAULT_MOTION_SOURCE else Path(s).stem, str(s)) for s in sources]


def describe_clips(clips, what: str) -> str:
    if len(clips) == 1:
        return clips[0].describe()
    shown = ", ".join(c.name for c in clips[:4]) + (", ..." if len(clips) > 4 else "")
    return f"{len(clips)} {what} ({shown})"


def _fps_hint(source: str, input_fps) -> str:
    return " --input-fps N" if source.lower().endswith(".csv") and input_fps is None else ""


def trained_library(bundle, input_fps: float | None = None, clips: list[RecordedClip] | None = None
                    ) -> tuple[MotionLibrary, str]:
    """The run's own clips (``clips``, default every recorded one) as a ``MotionLibrary`` with the
    recorded names, and a line saying what was taken. ``.csv`` clips are read at ``input_fps``,
    default the bundle's recorded ``input_fps``. Each clip's content hash must be the recorded one
    (an older bundle's, which records none, is taken as it is, and the line says so)."""
    where = bundle_name(bundle)
    clips = recorded_clips(bundle) if clips is None else clips
    if not clips:
        raise TrainedMotionError(f"{where}: the bundle records no motion it was trained on: pass {MOTION_FLAG}")
    fps = input_fps if input_fps is not None else bundle.meta.get("input_fps")
    motions, hashes = [], []
    for c in clips:
        if c.source == DEFAULT_MOTION_SOURCE:
            motion = MotionLibrary.default().motions[0]
        else:
            path = Path(c.source)
            if not path.is_file():
                raise TrainedMotionError(f"{c.source}: the run's motion (recorded in {where}) is not here: pass "
                                         f"{MOTION_FLAG}{_fps_hint(c.source, fps)} (the same clip)")
            if path.suffix.lower() == ".csv" and fps is None:
                raise TrainedMotionError(f"{c.source}: the run's motion is a .csv and {where} records no input_fps: "
                                         f"pass --input-fps N (its frame rate)")
            try:
                motion = load_clip(path, fps, CONTROL_FPS)
                check_control_rate_motion(motion, 1.0 / CONTROL_FPS, where=path)
            except MotionFileError as e:
                raise TrainedMotionError(f"{e} (the run's motion, recorded in {where}): pass {MOTION_FLAG}") from None
        its = clip_hashes(motion)
        sha = its[0]
        if c.sha256 and c.sha256 not in its:
            raise TrainedMotionError(
                f"{c.source}: not the clip {c.name!r} the run was trained on (content sha256 {sha[:12]}..., {where} "
                f"records {c.sha256[:12]}...; changed since, or another --input-fps): pass {MOTION_FLAG}"
                f"{_fps_hint(c.source, fps)} (the run's clip)")
        motions.append(motion)
        hashes.append(sha)
    library = MotionLibrary(tuple(c.name for c in clips), tuple(motions), tuple(c.source for c in clips), tuple(hashes))
    how = ("its content hash as recorded" if all(c.sha256 for c in clips) else
           "by its recorded path only: the bundle records no content hash")
    return library, f"the run's own motion, {describe_clips(clips, 'clips')}, {how}"


def check_clips(bundle, library, allow_other: bool = False) -> list[str]:
    """Notes on how the clips of ``library`` (a ``MotionLibrary``) were matched to the ones the
    bundle trained on: by content hash, or for an older bundle by file name (the source's stem). A
    clip that is none of the run's is a ``TrainedMotionError`` naming it and the run's motion,
    unless ``allow_other`` (then a note lists them)."""
    where = bundle_name(bundle)
    recorded = recorded_clips(bundle)
    if not recorded:
        return [f"{where} records no motion it was trained on: the clips are not checked against it"]
    hashed = {c.sha256 for c in recorded if c.sha256}
    names = {c.file_name for c in recorded}
    if hashed:
        other = [i for i, m in enumerate(library.motions) if not hashed & set(clip_hashes(m))]
        notes = [f"{library.num_clips - len(other)} of {library.num_clips} clip(s) matched to the run's by content hash"]
    else:
        other = [i for i, s in enumerate(library.sources)
                 if RecordedClip(library.names[i], s).file_name not in names]
        notes = [f"clips matched to the run's by file name: {where} records no content hash (written before "
                 f"bundles recorded one)"]
    if other:
        theirs = [RecordedClip(library.names[i], library.sources[i], library.hashes[i]) for i in other]
        msg = (f"{describe_clips(theirs, 'clips')}: not the motion {where} was trained on, "
               f"{describe_clips(recorded, 'clips')}")
        if not allow_other:
            raise TrainedMotionError(f"{msg}; pass {OTHER_FLAG} to evaluate it on another motion")
        notes.append(f"{msg} ({OTHER_FLAG})")
    return notes
