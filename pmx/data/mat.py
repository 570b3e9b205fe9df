"""The pressure mat: cell <-> world mapping, foot regions, per-foot pressure sums and o_ref(t).

Geometry is ``MatGeometry``: the mat lies on the floor (z = 0); cell (r, c) covers
``x in origin_x + [r, r+1) * cell_m`` and ``y in origin_y + [c, c+1) * cell_m``. Pressure maps are
(T, rows, cols) floats in [0, 1] (MotionPRO's 8-bit counts / 255).

Foot regions: each foot is a capsule on the floor around its projected sole axis (heel -> toe sole
points of ``pmx.body.feet`` when world rotations are given; otherwise the projected ankle -> toe-base
segment, extended back to the heel and forward to the toe tip) with radius half a foot width plus
``margin``. A cell belongs to the nearer foot's capsule; cells in neither (hands, knees, noise) are
not counted. The pressure offset is ``pmx.pressure.pressure_offset`` of the per-foot sums, after
sums below ``min_load`` (in cell units: one fully loaded cell = 1) are treated as no load, so sensor
noise in flight still gives the airborne value k.
"""

from __future__ import annotations

import numpy as np

from pmx import pressure as pressure_mod
from pmx.body import feet, skeleton
from pmx.body.smpl_tree import JOINT_INDEX, NUM_JOINTS
from pmx.data.human import MatGeometry

DEFAULT_MARGIN_M = 0.04
DEFAULT_MIN_LOAD = 0.5
_CHUNK = 128


def world_to_cell(xy, mat: MatGeometry):
    """Fractional cell coordinates (..., 2) [row, col] of world points (..., >=2) (x, y used)."""
    xy = np.asarray(xy, dtype=np.float64)
    return np.stack([(xy[..., 0] - mat.origin_x) / mat.cell_m, (xy[..., 1] - mat.origin_y) / mat.cell_m], -1)


def cell_index(xy, mat: MatGeometry):
    """Integer cell (..., 2) [row, col] containing each world point, and an on-mat mask (...,)."""
    rc = np.floor(world_to_cell(xy, mat)).astype(np.int64)
    inside = (rc[..., 0] >= 0) & (rc[..., 0] < mat.rows) & (rc[..., 1] >= 0) & (rc[..., 1] < mat.cols)
    return rc, inside


def cell_centres(mat: MatGeometry) -> np.ndarray:
    """(rows, cols, 2) world xy of every cell centre (m)."""
    x = mat.origin_x + (np.arange(mat.rows) + 0.5) * mat.cell_m
    y = mat.origin_y + (np.arange(mat.cols) + 0.5) * mat.cell_m
    return np.stack(np.meshgrid(x, y, indexing="ij"), axis=-1)


def cell_to_world(rc, mat: MatGeometry) -> np.ndarray:
    """World xy (..., 2) of the centres of cells ``rc`` (..., 2) [row, col] (fractional allowed)."""
    rc = np.asarray(rc, dtype=np.float64)
    return np.stack([mat.origin_x + (rc[..., 0] + 0.5) * mat.cell_m,
                     mat.origin_y + (rc[..., 1] + 0.5) * mat.cell_m], -1)


def check_pressure(pressure, mat: MatGeometry, num_frames: int | None = None, where: str = "") -> np.ndarray:
    """The pressure maps as float64 (T, rows, cols), or ValueError naming ``where`` and the problem."""
    w = where or "<pressure>"
    p = np.asarray(pressure, dtype=np.float64)
    if p.ndim != 3:
        raise ValueError(f"{w}: pressure has shape {p.shape}, expected (T, rows, cols)")
    if p.shape[1:] != (mat.rows, mat.cols):
        raise ValueError(f"{w}: pressure maps are {p.shape[1]}x{p.shape[2]} cells, the mat geometry says "
                         f"{mat.rows}x{mat.cols} (pass MatGeometry(rows=..., cols=..., cell_m=...))")
    if num_frames is not None and p.shape[0] != num_frames:
        raise ValueError(f"{w}: pressure has {p.shape[0]} frames, the motion has {num_frames}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{w}: pressure contains NaN or inf")
    return p


def foot_axes(joints, joint_rot=None, height: float = skeleton.DEFAULT_HEIGHT_M) -> np.ndarray:
    """(T, 2, 2, 2) floor segments [foot][heel end, toe end][x, y] of each foot."""
    J = np.asarray(joints, dtype=np.float64)
    if joint_rot is not None:
        sp = feet.sole_points(J, np.asarray(joint_rot, dtype=np.float64), height)  # (T, 2, P, 3)
        heel = sp[..., feet.SOLE_POINT_NAMES.index("heel"), :2]
        toe = sp[..., feet.SOLE_POINT_NAMES.index("toe"), :2]
        return np.stack([heel, toe], axis=-2)
    segs = []
    for side in feet.FEET:
        a = J[:, JOINT_INDEX[f"{side}_ankle"], :2]
        f = J[:, JOINT_INDEX[f"{side}_foot"], :2]
        d = f - a
        segs.append(np.stack([a - 0.4 * d, f + 0.6 * d], axis=-2))
    return np.stack(segs, axis=1)


def _segment_distance(p, a, b):
    """Distance from points p (..., N, 2) to segments a-b (..., 2)."""
    ab = (b - a)[..., None, :]
    ap = p - a[..., None, :]
    t = np.clip(np.sum(ap * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-12), 0.0, 1.0)
    return np.linalg.norm(ap - t[..., None] * ab, axis=-1)


def foot_regions(joints, mat: MatGeometry, joint_rot=None, height: float = skeleton.DEFAULT_HEIGHT_M,
                 margin: float = DEFAULT_MARGIN_M) -> np.ndarray:
    """(T, 2, rows, cols) bool: the cells under each foot [left, right] (see the module docstring)."""
    axes = foot_axes(joints, joint_rot, height)
    centres = cell_centres(mat).reshape(-1, 2)
    radius = 0.5 * skeleton.FOOT_WIDTH * height + margin
    T = axes.shape[0]
    out = np.zeros((T, 2, mat.rows * mat.cols), dtype=bool)
    for s in range(0, T, _CHUNK):  # chunks of frames bound the memory; no per-frame loop
        ax = axes[s:s + _CHUNK]
        d = np.stack([_segment_distance(centres[None], ax[:, k, 0], ax[:, k, 1]) for k in range(2)], 1)
        near_left = d[:, 0] <= d[:, 1]
        out[s:s + _CHUNK, 0] = (d[:, 0] <= radius) & near_left
        out[s:s + _CHUNK, 1] = (d[:, 1] <= radius) & ~near_left
    return out.reshape(T, 2, mat.rows, mat.cols)


def foot_pressure_sums(pressure, joints, mat: MatGeometry, joint_rot=None,
                       height: float = skeleton.DEFAULT_HEIGHT_M, margin: float = DEFAULT_MARGIN_M,
                       where: str = "") -> np.ndarray:
    """(T, 2) [left, right] sums of the normalised pressure in each foot's region (cell units)."""
    J = np.asarray(joints, dtype=np.float64)
    if J.ndim != 3 or J.shape[1:] != (NUM_JOINTS, 3):
        raise ValueError(f"{where or '<joints>'}: joints have shape {J.shape}, expected (T, 24, 3)")
    p = check_pressure(pressure, mat, J.shape[0], where)
    regions = foot_regions(J, mat, joint_rot, height, margin)
    return np.einsum("trc,tfrc->tf", p, regions.astype(np.float64))


def human_pressure_offset(pressure=None, joints=None, mat: MatGeometry = MatGeometry(), joint_rot=None,
                          height: float = skeleton.DEFAULT_HEIGHT_M, loads=None,
                          min_load: float = DEFAULT_MIN_LOAD, k: float = pressure_mod.K_AIRBORNE,
                          eps: float = pressure_mod.EPS, where: str = "") -> np.ndarray:
    """o_ref(t) (T,) of a human sequence: ``pmx.pressure.pressure_offset`` of the per-foot sums.

    Give either ``loads`` (T, 2) (e.g. from ``foot_pressure_sums``) or ``pressure`` and ``joints``.
    Per-foot sums at or below ``min_load`` count as zero; an empty map (flight) gives exactly ``k``.
    """
    if loads is None:
        if pressure is None or joints is None:
            raise ValueError(f"{where or '<pressure>'}: give loads, or pressure and joints")
        loads = foot_pressure_sums(pressure, joints, mat, joint_rot, height, where=where)
    loads = np.asarray(loads, dtype=np.float64)
    loads = np.where(loads > min_load, loads, 0.0)
    return pressure_mod.pressure_offset(loads[..., 0], loads[..., 1], k=k, eps=eps)
