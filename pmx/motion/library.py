"""A motion library: many clips, each a ``Motion`` at the control rate, named, sourced and hashed.

    lib = load_library(["../shared/data/g1_moves"], input_fps=60)   # folders, files, globs
    lib.names[0], lib.frame_counts, lib.record()                    # "dance/B_LongDance", (C,), {...}

``motion_files`` expands what the user typed into ``(path, name)`` pairs; ``load_library`` loads and
checks every clip (the environment's own check, ``format.check_control_rate_motion``) and raises
one ``MotionLibraryError`` listing every bad file with its problem, so nothing is skipped silently.
``clip_sha256`` is the content hash that names a clip in checkpoints and policy bundles (the one
definition); ``MotionLibrary.default()`` is the one-clip library of the bundled default motion, which
runs record as ``DEFAULT_MOTION_SOURCE``.
"""

from __future__ import annotations

import dataclasses
import glob
import hashlib
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from pmx.control_rate import CONTROL_FPS
from pmx.motion import readers
from pmx.motion.format import Motion, MotionFileError, check_control_rate_motion
from pmx.motion.synthetic import default_motion
from pmx.progress import progress as progress_bar

MOTION_SUFFIXES = (".csv", ".npz")
DEFAULT_MOTION_NAME = "default_motion"
DEFAULT_MOTION_SOURCE = "pmx.motion.default_motion()"   # the source runs record for the bundled default motion
_GLOB_CHARS = "*?["


class MotionLibraryError(MotionFileError):
    """Several clips of a library cannot be used; ``errors`` holds ``(file, problem)`` for each."""

    def __init__(self, where: str, errors: list[tuple[str, str]], total: int):
        self.errors = list(errors)
        lines = "\n".join(f"  {f}: {p}" for f, p in self.errors)
        super().__init__(where, f"{len(self.errors)} of {total} clips cannot be used:\n{lines}")


# The grid clip_sha256 rounds a clip's values to before hashing: 2^-14 (61 micrometres, 61 microradians,
# 6e-5 of a quaternion component), far below any difference between two clips that matters and far above
# the last-bit differences two processors give the same computation (a resampling slerp or an FK pass
# through SIMD and scalar trigonometric code): a clip loaded on another machine hashes the same unless one
# of its ~1e5 values lies within such a last-bit difference of a rounding boundary (about 1e-6 per clip).
HASH_GRID = 2.0 ** -14
HASH_ARRAYS = ("joint_pos", "body_pos_w", "body_quat_w")


def clip_sha256(motion: Motion) -> str:
    """Hex SHA-256 of a clip's content: its fps (as text) and ``joint_pos``, ``body_pos_w`` and
    ``body_quat_w`` (C order, joints and bodies in pmx's order) rounded to ``HASH_GRID`` (as int64).
    It depends on nothing else: not the file's name, format or npz zip metadata, nor the derived
    velocities and contacts. The same clip loaded twice hashes the same, on this machine and on another
    (see ``HASH_GRID``), and so does a Unitree CSV loaded at the same ``--input-fps`` (the hash is of
    the clip as the environment sees it, at the control rate). Records written before this hash
    (2026-12-23) hold ``float32_clip_sha256``; ``clip_hashes`` gives both, to match either."""
    h = hashlib.sha256(f"pmx-clip-v2 fps={float(motion.fps)!r} grid={HASH_GRID!r}".encode())
    for key in HASH_ARRAYS:
        x = np.asarray(getattr(motion, key), dtype=np.float64)
        h.update(np.ascontiguousarray(np.rint(x / HASH_GRID), dtype=np.int64).tobytes())
    return h.hexdigest()


def float32_clip_sha256(motion: Motion) -> str:
    """The content hash that records written before ``clip_sha256`` hold: SHA-256 of the fps (as text)
    and the float32 bytes of the same arrays (exact bits, so another processor's last-bit differences
    could change it)."""
    h = hashlib.sha256(f"fps={float(motion.fps)!r}".encode())
    for key in HASH_ARRAYS:
        h.update(np.ascontiguousarray(getattr(motion, key), dtype=np.float32).tobytes())
    return h.hexdigest()


def clip_hashes(motion: Motion) -> tuple[str, str]:
    """Every content hash a record may hold for this clip: ``clip_sha256``, then the older
    ``float32_clip_sha256``. A recorded hash matches the clip when it is one of them."""
    return clip_sha256(motion), float32_clip_sha256(motion)


@dataclasses.dataclass(frozen=True, eq=False)
class MotionLibrary:
    """The clips of a library, in name order (tuples of equal length, one entry per clip)."""

    names: tuple[str, ...]        # unique: path relative to the folder given, no extension (or file stem)
    motions: tuple[Motion, ...]   # at one frame rate (the control rate when loaded), bodies in model order
    sources: tuple[str, ...]      # resolved source file paths
    hashes: tuple[str, ...]       # clip_sha256 of each motion

    def __post_init__(self):
        set_ = object.__setattr__
        for key in ("names", "motions", "sources", "hashes"):
            set_(self, key, tuple(getattr(self, key)))
        sizes = {len(self.names), len(self.motions), len(self.sources), len(self.hashes)}
        if len(sizes) != 1:
            raise ValueError(f"invalid MotionLibrary: {len(self.names)} names, {len(self.motions)} motions, "
                             f"{len(self.sources)} sources, {len(self.hashes)} hashes")
        if not self.names:
            raise ValueError("invalid MotionLibrary: no clips")
        dup = sorted({n for n in self.names if self.names.count(n) > 1})
        if dup:
            raise ValueError(f"invalid MotionLibrary: duplicate clip names {dup}")
        rates = sorted({m.fps for m in self.motions})
        if len(rates) != 1:
            raise ValueError(f"invalid MotionLibrary: clips at different frame rates {rates}")

    @classmethod
    def single(cls, motion: Motion, name: str, source: str = "") -> "MotionLibrary":
        """A one-clip library (how a single ``Motion`` enters code written for libraries)."""
        return cls((str(name),), (motion,), (str(source),), (clip_sha256(motion),))

    @classmethod
    def default(cls) -> "MotionLibrary":
        """The bundled default motion (``pmx.motion.default_motion()``) as the one-clip library a run
        without ``--motion`` trains on."""
        return cls.single(default_motion(), DEFAULT_MOTION_NAME, DEFAULT_MOTION_SOURCE)

    @property
    def num_clips(self) -> int:
        return len(self.motions)

    @property
    def frame_counts(self) -> np.ndarray:
        """(C,) int frames of each clip."""
        return np.asarray([m.num_frames for m in self.motions], dtype=np.int64)

    @property
    def durations(self) -> np.ndarray:
        """(C,) float seconds of each clip (``Motion.duration``: the time of its last frame)."""
        return np.asarray([m.duration for m in self.motions], dtype=np.float64)

    @property
    def max_frames(self) -> int:
        return int(self.frame_counts.max())

    @property
    def fps(self) -> float:
        return float(self.motions[0].fps)

    def record(self) -> dict:
        """What checkpoints, bundles and run configs store to identify the library."""
        # sha256_float32: the older hash too, so that a record of a run from before clip_sha256 still
        # matches this library's (pmx.rl.train.library_differences)
        return {"clips": [{"name": n, "frames": int(m.num_frames), "sha256": h,
                           "sha256_float32": float32_clip_sha256(m), "source": s}
                          for n, m, s, h in zip(self.names, self.motions, self.sources, self.hashes)]}

    def index(self, name_or_hash: str) -> int:
        """The clip of this name, else of this content hash; ``KeyError`` naming the library."""
        key = str(name_or_hash)
        if key in self.names:
            return self.names.index(key)
        if key in self.hashes:
            return self.hashes.index(key)
        shown = ", ".join(self.names[:5]) + (", ..." if self.num_clips > 5 else "")
        raise KeyError(f"{key!r} is neither a clip name nor a clip sha256 of the library of "
                       f"{self.num_clips} clips ({shown})")


def _is_glob(spec: str) -> bool:
    return any(c in spec for c in _GLOB_CHARS)


def _glob_base(spec: str) -> Path:
    """The folder part of a glob before its first wildcard (names are relative to it)."""
    parts = Path(spec).parts
    fixed = []
    for p in parts:
        if _is_glob(p):
            break
        fixed.append(p)
    return Path(*fixed) if fixed else Path(".")


def _is_motion_file(path: Path) -> bool:
    return path.is_file() and path.suffix.lower() in MOTION_SUFFIXES


def _folder_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if _is_motion_file(p) and not p.name.startswith("."))


def _name(path: Path, base: Path | None) -> str:
    """Clip name: ``path`` relative to ``base`` without extension (posix), or its stem."""
    if base is None:
        return path.stem
    return path.relative_to(base).with_suffix("").as_posix()


def _unique_names(entries: list[tuple[Path, str]]) -> list[tuple[Path, str]]:
    """Colliding names of different files get parent folders prefixed until they differ; where
    that is not enough (``a.csv`` beside ``a.npz``) the extension is kept too."""
    out = [n for _, n in entries]
    for name in sorted(set(out)):
        group = [i for i, n in enumerate(out) if n == name]
        if len(group) < 2:
            continue
        deepest = max(len(entries[i][0].parent.parts) for i in group)
        tries = [(d, "") for d in range(1, deepest + 1)] + [(d, "ext") for d in range(0, deepest + 1)]
        for depth, ext in tries:
            cand = {}
            for i in group:
                p = entries[i][0]
                parents = p.parent.parts[max(0, len(p.parent.parts) - depth):] if depth else ()
                cand[i] = "/".join(parents + (p.stem + (p.suffix.lower() if ext else ""),)).lstrip("/")
            if len(set(cand.values())) == len(group):
                break
        for i in group:
            out[i] = cand[i]
    return [(p, n) for (p, _), n in zip(entries, out)]


def motion_files(specs: Sequence[str | Path]) -> list[tuple[Path, str]]:
    """Files, folders (searched recursively for .csv / .npz) and globs to ``(path, name)`` pairs,
    sorted by name, each file once; a spec that matches no motion file is a ``MotionFileError``.

    Names: a folder's files are named by their path relative to it without extension
    (``dance/B_LongDance``); a glob's by their path relative to the folder before its first
    wildcard; a file given alone by its stem. Names that collide get parent folders prefixed.
    """
    if isinstance(specs, (str, Path)):
        specs = [specs]
    if not specs:
        raise MotionFileError("motion library", "no motion files given")
    found: dict[Path, str] = {}
    for spec in specs:
        spec_s = str(spec)
        path = Path(os.path.expanduser(spec_s))
        if path.is_dir():
            files = [(p, _name(p, path)) for p in _folder_files(path)]
            if not files:
                raise MotionFileError(spec_s, "folder holds no .csv or .npz motion file (searched recursively)")
        elif path.is_file():
            if path.suffix.lower() not in MOTION_SUFFIXES:
                raise MotionFileError(spec_s, f"not a motion file (expected {' or '.join(MOTION_SUFFIXES)})")
            files = [(path, _name(path, None))]
        elif _is_glob(spec_s):
            base = _glob_base(os.path.expanduser(spec_s))
            files = []
            for hit in sorted(glob.glob(os.path.expanduser(spec_s), recursive=True)):
                hp = Path(hit)
                if hp.is_dir():
                    files += [(p, _name(p, base)) for p in _folder_files(hp)]
                elif _is_motion_file(hp):
                    files.append((hp, _name(hp, base)))
            if not files:
                raise MotionFileError(spec_s, "the pattern matches no .csv or .npz motion file")
        else:
            raise MotionFileError(spec_s, "no such file or folder")
        for p, n in files:
            found.setdefault(p.resolve(), n)  # a file named twice keeps its first name
    entries = _unique_names(list(found.items()))
    names = [n for _, n in entries]
    clash = sorted({n for n in names if names.count(n) > 1})
    if clash:
        raise MotionFileError(library_label(specs), f"clip names collide after prefixing folders: {clash}")
    return sorted(entries, key=lambda e: e[1])


def load_clip(path, input_fps: float | None = None, target_fps: float | None = CONTROL_FPS) -> Motion:
    """One library clip: ``load_motion`` at ``target_fps``, ``input_fps`` given to ``.csv`` files only
    (an npz carries its own rate). Any failure is a ``MotionFileError`` naming the file."""
    path = Path(path)
    try:
        fps = input_fps if path.suffix.lower() == ".csv" else None
        return readers.load_motion(path, fps=fps, target_fps=target_fps)
    except MotionFileError:
        raise
    except (ValueError, OSError) as exc:  # a file that reads but builds no Motion
        raise MotionFileError(path, str(exc)) from None


def library_label(specs) -> str:
    """How errors name a library: the specs it was given."""
    specs = [specs] if isinstance(specs, (str, Path)) else list(specs)
    return "motion library " + " ".join(str(s) for s in specs)


def load_library(specs, input_fps: float | None = None, progress: bool = True) -> MotionLibrary:
    """Every clip of ``specs`` (``motion_files``) loaded at the control rate (``CONTROL_FPS``) and
    checked as the environment checks a motion (``check_control_rate_motion``); ``input_fps`` is the
    frame rate of the ``.csv`` clips (npz files carry their own). All bad clips are collected into
    one ``MotionLibraryError`` listing each file and its problem. Progress bar on stderr
    (``progress=False`` silences it)."""
    files = motion_files(specs)
    names, motions, sources, errors = [], [], [], []
    for path, name in progress_bar(files, desc="load motions", enabled=None if progress else False):
        try:
            motion = load_clip(path, input_fps, CONTROL_FPS)
            check_control_rate_motion(motion, 1.0 / CONTROL_FPS, where=path)
        except MotionFileError as exc:
            errors.append((exc.path, exc.problem))
            continue
        names.append(name)
        motions.append(motion)
        sources.append(str(path))
    if errors:
        raise MotionLibraryError(library_label(specs), errors, len(files))
    return MotionLibrary(tuple(names), tuple(motions), tuple(sources), tuple(clip_sha256(m) for m in motions))


__all__ = ["DEFAULT_MOTION_NAME", "DEFAULT_MOTION_SOURCE", "MotionLibrary", "MotionLibraryError", "clip_sha256", "load_clip",
           "load_library", "motion_files"]
