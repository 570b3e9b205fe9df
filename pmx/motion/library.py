"""A motion library: several clips at the control rate that one policy trains on (LIBRARY_SPEC.md).

``MotionLibrary`` holds the clips in a fixed order with their names, source files and content
hashes; ``record()`` is what checkpoints, run configs and policy bundles store to identify it.
``load_library`` reads a list of files (this minimal reader is replaced by the fuller one that
expands folders and globs and checks every clip).
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path
from typing import Sequence

import numpy as np

from pmx.control_rate import CONTROL_FPS
from pmx.motion.format import Motion


def clip_sha256(motion: Motion) -> str:
    """Hex SHA-256 of the float32 bytes of ``joint_pos``, ``body_pos_w``, ``body_quat_w`` and the
    frame rate as text: the same clip loaded twice hashes the same."""
    h = hashlib.sha256()
    for a in (motion.joint_pos, motion.body_pos_w, motion.body_quat_w):
        h.update(np.ascontiguousarray(np.asarray(a, np.float32)).tobytes())
    h.update(str(float(motion.fps)).encode())
    return h.hexdigest()


@dataclasses.dataclass(frozen=True)
class MotionLibrary:
    """Clips in library order: unique ``names``, the ``motions`` (control rate, bodies in model
    order), their resolved ``sources`` and ``hashes`` (``clip_sha256``)."""
    names: tuple[str, ...]
    motions: tuple[Motion, ...]
    sources: tuple[str, ...]
    hashes: tuple[str, ...]

    def __post_init__(self):
        n = len(self.motions)
        if n == 0:
            raise ValueError("a motion library needs at least one clip")
        if not (len(self.names) == len(self.sources) == len(self.hashes) == n):
            raise ValueError(f"motion library: {len(self.names)} names, {n} motions, {len(self.sources)} sources, "
                             f"{len(self.hashes)} hashes")
        if len(set(self.names)) != n:
            dup = sorted({x for x in self.names if self.names.count(x) > 1})
            raise ValueError(f"motion library: clip names are not unique: {dup}")
        fps = {float(m.fps) for m in self.motions}
        if len(fps) != 1:
            raise ValueError(f"motion library: clips at different frame rates {sorted(fps)}")

    @property
    def num_clips(self) -> int:
        return len(self.motions)

    @property
    def frame_counts(self) -> np.ndarray:
        return np.array([m.num_frames for m in self.motions], int)

    @property
    def durations(self) -> np.ndarray:
        return np.array([m.duration for m in self.motions], float)

    @property
    def max_frames(self) -> int:
        return int(self.frame_counts.max())

    @property
    def fps(self) -> float:
        return float(self.motions[0].fps)

    def record(self) -> dict:
        """What checkpoints, bundles and run configs store to identify the library."""
        return {"clips": [{"name": n, "frames": int(m.num_frames), "sha256": h, "source": s}
                          for n, m, h, s in zip(self.names, self.motions, self.hashes, self.sources)]}

    @classmethod
    def single(cls, motion: Motion, name: str, source: str = "") -> "MotionLibrary":
        return cls(names=(str(name),), motions=(motion,), sources=(str(source),), hashes=(clip_sha256(motion),))

    def index(self, name_or_hash: str) -> int:
        """The position of the clip with this name or content hash."""
        for i, (n, h) in enumerate(zip(self.names, self.hashes)):
            if name_or_hash in (n, h):
                return i
        raise KeyError(f"no clip {name_or_hash!r} in the motion library of {self.num_clips} clips "
                       f"({', '.join(self.names[:8])}{', ...' if self.num_clips > 8 else ''})")


def _unique_names(paths: list[Path]) -> list[str]:
    """File stems, prefixed by parent folders where stems collide."""
    names = [p.stem for p in paths]
    depth = 1
    while len(set(names)) < len(names) and depth < 64:
        depth += 1
        names = ["/".join(p.with_suffix("").parts[-depth:]) for p in paths]
    return names


def load_library(specs: Sequence[str | Path], input_fps: float | None = None, progress: bool = True) -> MotionLibrary:
    """The clips of the motion files ``specs`` (in the given order), each loaded at the control rate."""
    from pmx.motion.readers import load_motion

    paths = [Path(s) for s in specs]
    if not paths:
        raise ValueError("no motion files given")
    motions = tuple(load_motion(p, fps=input_fps, target_fps=CONTROL_FPS) for p in paths)
    return MotionLibrary(names=tuple(_unique_names(paths)), motions=motions,
                         sources=tuple(str(p.resolve()) for p in paths),
                         hashes=tuple(clip_sha256(m) for m in motions))
