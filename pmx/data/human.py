"""The containers that flow between pmx's human-side stages (readers, synthesis, FRAPPE++, retargeting).

World convention: pmx's world, x forward, y left, z up, metres, like the G1 scene. SMPL parameters
follow AMASS: ``global_orient`` maps SMPL's canonical rest frame (y up, x left, z forward) into the
z-up world, so the rest pose with ``global_orient = axis_angle(SMPL_TO_ZUP)`` stands upright facing +x.
``joint_rot[t, i]`` is joint i's world rotation as forward kinematics gives it (``Posed.rotations``);
in that upright rest pose every joint's rotation equals ``SMPL_TO_ZUP``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from pmx.body.smpl_tree import NUM_BODY_JOINTS, NUM_JOINTS

# Default pressure-mat geometry of MotionPRO (REFERENCE.md section 1).
MAT_ROWS = 160
MAT_COLS = 120
MAT_CELL_M = 0.0125

# Named mat geometries (rows, cols, cell_m), centred on the world origin by ``MatGeometry.preset``:
# "motionpro" the full mat (about 2.0 m x 1.5 m); "motionpro_cropped" the later release's
# 37 x 110 window of cells of about 13.15 mm (about 0.49 m x 1.45 m).
MAT_PRESETS = {
    "motionpro": (MAT_ROWS, MAT_COLS, MAT_CELL_M),
    "motionpro_cropped": (37, 110, 0.01315),
}


@dataclass(frozen=True)
class MatGeometry:
    """A pressure mat on the floor (z = 0). Cell (r, c) covers x in origin_x + [r, r+1) * cell_m and
    y in origin_y + [c, c+1) * cell_m (rows along world x, columns along world y)."""

    rows: int = MAT_ROWS
    cols: int = MAT_COLS
    cell_m: float = MAT_CELL_M
    origin_x: float = -0.5 * MAT_ROWS * MAT_CELL_M
    origin_y: float = -0.5 * MAT_COLS * MAT_CELL_M

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @property
    def size_m(self) -> tuple[float, float]:
        """(extent along world x, extent along world y) in metres."""
        return self.rows * self.cell_m, self.cols * self.cell_m

    @classmethod
    def centred(cls, rows: int, cols: int, cell_m: float) -> "MatGeometry":
        """A mat of ``rows`` x ``cols`` cells of ``cell_m`` m whose centre is the world origin."""
        if int(rows) < 1 or int(cols) < 1 or not (float(cell_m) > 0):
            raise ValueError(f"mat geometry needs rows, cols >= 1 and cell_m > 0, got {rows}, {cols}, {cell_m}")
        return cls(int(rows), int(cols), float(cell_m), -0.5 * int(rows) * float(cell_m),
                   -0.5 * int(cols) * float(cell_m))

    @classmethod
    def preset(cls, name: str) -> "MatGeometry":
        """A named geometry from ``MAT_PRESETS`` ("motionpro" = the default, "motionpro_cropped")."""
        if name not in MAT_PRESETS:
            raise ValueError(f"unknown mat preset {name!r}; known: {sorted(MAT_PRESETS)}")
        return cls.centred(*MAT_PRESETS[name])

    @classmethod
    def matching(cls, shape) -> str | None:
        """The preset name whose (rows, cols) is ``shape`` (a map's last two axes), else None."""
        for name, (r, c, _) in MAT_PRESETS.items():
            if tuple(shape)[-2:] == (r, c):
                return name
        return None


@dataclass(frozen=True)
class HumanMotion:
    """A human motion on SMPL's 24-joint set, at one frame rate, with optional pressure signals.

    Shapes (T frames): ``global_orient`` (T, 3) axis-angle; ``body_pose`` (T, 23, 3) axis-angle;
    ``transl`` (T, 3) m; ``betas`` (10,) (zeros when unknown); ``joints`` (T, 24, 3) world positions;
    ``joint_rot`` (T, 24, 3, 3) world rotations; ``contact`` (T, 24) bool, meaningful on
    ``smpl_tree.CONTACT_JOINTS`` (False elsewhere); ``foot_load`` (T, 2) per-foot pressure sums
    [left, right] (mat units, or normalised loads when made from geometry); ``pressure_offset`` (T,)
    from ``pmx.pressure.pressure_offset``; ``pressure`` (T, rows, cols) float in [0, 1] when a mat
    was recorded. ``contact_source`` says where contacts came from: "mat", "geometry" or "none".
    """

    fps: float
    global_orient: np.ndarray
    body_pose: np.ndarray
    transl: np.ndarray
    joints: np.ndarray
    joint_rot: np.ndarray
    betas: np.ndarray = field(default_factory=lambda: np.zeros(10))
    height: float = 1.70
    contact: np.ndarray | None = None
    foot_load: np.ndarray | None = None
    pressure_offset: np.ndarray | None = None
    pressure: np.ndarray | None = None
    mat: MatGeometry | None = None
    contact_source: str = "none"
    source: str = ""
    metadata: dict = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return int(self.joints.shape[0])

    @property
    def duration(self) -> float:
        return self.num_frames / float(self.fps)

    def validate(self) -> "HumanMotion":
        """Raise ValueError naming ``source`` and the problem; return self when consistent."""
        where = self.source or "<human motion>"
        T = self.num_frames
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"{where}: fps must be positive, got {self.fps!r}")
        expect = {
            "global_orient": (T, 3), "body_pose": (T, NUM_BODY_JOINTS, 3), "transl": (T, 3),
            "joints": (T, NUM_JOINTS, 3), "joint_rot": (T, NUM_JOINTS, 3, 3),
        }
        for key, shape in expect.items():
            a = np.asarray(getattr(self, key))
            if a.shape != shape:
                raise ValueError(f"{where}: {key} has shape {a.shape}, expected {shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{where}: {key} contains NaN or inf")
        optional = {"contact": (T, NUM_JOINTS), "foot_load": (T, 2), "pressure_offset": (T,)}
        for key, shape in optional.items():
            a = getattr(self, key)
            if a is not None and np.asarray(a).shape != shape:
                raise ValueError(f"{where}: {key} has shape {np.asarray(a).shape}, expected {shape}")
            if a is not None and not np.all(np.isfinite(np.asarray(a, dtype=float))):
                raise ValueError(f"{where}: {key} contains NaN or inf")
        if self.pressure is not None:
            p = np.asarray(self.pressure)
            if p.ndim != 3 or p.shape[0] != T:
                raise ValueError(f"{where}: pressure has shape {p.shape}, expected ({T}, rows, cols)")
            if self.mat is not None and p.shape[1:] != (self.mat.rows, self.mat.cols):
                raise ValueError(f"{where}: pressure maps are {p.shape[1:]}, the mat geometry says "
                                 f"{(self.mat.rows, self.mat.cols)}")
        if self.contact_source not in ("mat", "geometry", "none"):
            raise ValueError(f"{where}: contact_source {self.contact_source!r} is not mat/geometry/none")
        return self

    def replace(self, **changes) -> "HumanMotion":
        return dataclasses.replace(self, **changes)
