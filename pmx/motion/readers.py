"""Readers of motion files, and ``load_motion``, the one entry point that dispatches on the extension.

Unitree CSV (the retargeting community's layout, e.g. G1 Moves): no header, one frame per line,
36 comma-separated columns: root x y z (m, z up), root quaternion x y z w, then the 29 joint angles
(rad) in the Unitree order (= ``pmx.g1.constants.JOINT_NAMES``). The file has no frame rate; the caller
must give it.

qpos-layout npz (what holosoma's ``convert_data_format_mj.py`` writes, e.g. holosoma 0.0.3's
``data/motions/g1_29dof/whole_body_tracking/*.npz``): the MuJoCo state of a whole model per frame,

    fps          (1,)            frames per second
    joint_pos    (T, 7 + 29)     qpos: root x y z (m), root quaternion w x y z (MuJoCo's order), joints
    joint_vel    (T, 6 + 29)     qvel (optional here: pmx recomputes velocities by finite differences)
    joint_names  (29,)           hinge joint names in the qpos column order (optional; else the G1 order)
    body_names   (B,)            every body of the writer's model (holosoma's includes ``world``)
    body_pos_w   (T, B, 3), body_quat_w (T, B, 4, w x y z)   xpos / xquat of those bodies (optional)

It is told from a BeyondMimic / pmx npz by the column count of ``joint_pos``. pmx rebuilds the
bodies by forward kinematics of the qpos on its own model (the robot it simulates) and checks the
file's bodies against them wherever a body name is one of pmx's (the others, e.g. ``world``, are
ignored); a disagreement (another robot model, or a root quaternion stored x y z w) is an error.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from pmx import rotations
from pmx.motion import build, format as motion_format
from pmx.motion.format import Motion, MotionFileError
from pmx.g1 import constants as g1

CSV_COLUMNS = 3 + 4 + g1.NUM_JOINTS  # 36
QPOS_COLUMNS = 3 + 4 + g1.NUM_JOINTS  # 36: the free joint's qpos, then the hinges
QVEL_COLUMNS = 3 + 3 + g1.NUM_JOINTS  # 35
QPOS_QUAT_NORM_TOL = 1e-2  # a stored root quaternion must be unit to this (float32 files: ~1e-7)
# The file's bodies against pmx's FK of the file's qpos. Same model: float32 rounding (~1e-7 m);
# a wrong link offset, joint order or quaternion order moves some body by centimetres.
BODY_CHECK_POS_TOL_M = 1e-3
BODY_CHECK_ROT_TOL_RAD = 1e-2


class RootJointTrajectory(NamedTuple):
    root_pos: np.ndarray   # (T, 3)
    root_quat: np.ndarray  # (T, 4) w x y z, unit
    joint_pos: np.ndarray  # (T, 29) in g1.JOINT_NAMES order


def check_fps(path, fps: float | None) -> float:
    """The caller's frame rate of a file that has none; ``MotionFileError`` if missing or not > 0."""
    if fps is None:
        raise MotionFileError(path, "fps missing: a Unitree CSV has no frame rate; pass fps "
                                    "(CLI: --input-fps, e.g. 60 for G1 Moves)")
    if not np.isfinite(fps) or fps <= 0:
        raise MotionFileError(path, f"fps must be positive, got {fps}")
    return float(fps)


def read_unitree_csv(path, fps: float | None) -> RootJointTrajectory:
    """Parse a Unitree CSV recorded at ``fps`` (required: the file does not say; checked here).

    Raises ``MotionFileError`` naming the file (and line, column) of any problem.
    """
    path = Path(path)
    check_fps(path, fps)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise MotionFileError(path, f"cannot read ({exc})") from None
    rows = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        cells = line.split(",")
        if len(cells) != CSV_COLUMNS:
            raise MotionFileError(path, f"line {lineno}: {len(cells)} columns, expected {CSV_COLUMNS} "
                                        "(root xyz, root quaternion xyzw, 29 joints)")
        row = []
        for col, cell in enumerate(cells, start=1):
            try:
                value = float(cell)
            except ValueError:
                raise MotionFileError(path, f"line {lineno}, column {col}: not a number: {cell.strip()!r}") from None
            if not np.isfinite(value):
                raise MotionFileError(path, f"line {lineno}, column {col}: non-finite value {cell.strip()!r}")
            row.append(value)
        quat_norm = float(np.linalg.norm(row[3:7]))
        if quat_norm < 0.5 or quat_norm > 1.5:
            raise MotionFileError(path, f"line {lineno}: root quaternion norm {quat_norm:.4g} is not ~1")
        rows.append(row)
    if not rows:
        raise MotionFileError(path, "no frames (empty file)")
    a = np.asarray(rows, dtype=np.float64)
    quat = rotations.quat_normalize(rotations.xyzw_to_wxyz(a[:, 3:7]))
    return RootJointTrajectory(a[:, 0:3], quat, a[:, 7:])


def motion_from_unitree_csv(path, fps: float | None, target_fps: float | None = None) -> Motion:
    """A full ``Motion`` from a Unitree CSV recorded at ``fps`` (required), optionally resampled."""
    path = Path(path)
    traj = read_unitree_csv(path, fps)
    meta = {"source_file": str(path), "source_format": "unitree_csv", "source_fps": float(fps)}
    return build.motion_from_trajectory(*traj, fps=fps, target_fps=target_fps, metadata=meta)


def _finite(path, key: str, value: np.ndarray) -> np.ndarray:
    if value.dtype.kind not in "iuf":
        raise MotionFileError(path, f"{key} has dtype {value.dtype}, expected numbers")
    value = value.astype(np.float64)
    if not np.all(np.isfinite(value)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(value))[0])
        raise MotionFileError(path, f"{key} has a non-finite value (NaN or inf) at index {bad} (frame {bad[0]})")
    return value


def _qpos_joint_order(path, data: dict, meta: dict) -> np.ndarray:
    """Columns of the file's 29 hinge joints that give ``g1.JOINT_NAMES`` order."""
    if "joint_names" not in data:
        meta["joint_order"] = "assumed pmx.g1.constants.JOINT_NAMES (file has no joint_names)"
        return np.arange(g1.NUM_JOINTS)
    names = motion_format.names_array(path, data, "joint_names")
    if len(names) == g1.NUM_JOINTS + 1 and names[0] not in g1.JOINT_NAMES:
        names = names[1:]  # the free joint's name listed first
    if len(names) != g1.NUM_JOINTS:
        raise MotionFileError(path, f"{len(names)} joint names for the {g1.NUM_JOINTS} hinge columns of joint_pos")
    return motion_format.order_by_name(path, "joint names", names, g1.JOINT_NAMES)


def _file_bodies(path, data: dict, t: int):
    """(names, pos (T, B, 3), quat (T, B, 4) or None) of the file's bodies, or None without bodies."""
    if "body_pos_w" not in data:
        if "body_quat_w" in data:
            raise MotionFileError(path, "body_quat_w without body_pos_w")
        return None
    if "body_names" not in data:
        raise MotionFileError(path, "missing keys ['body_names']: the bodies of a qpos-layout npz are matched by "
                                    "name, and this file names none")
    names = motion_format.names_array(path, data, "body_names")
    pos = _finite(path, "body_pos_w", np.asarray(data["body_pos_w"]))
    if pos.shape != (t, len(names), 3):
        raise MotionFileError(path, f"body_pos_w has shape {pos.shape}, expected ({t}, {len(names)}, 3) "
                                    f"(T from joint_pos, B from body_names)")
    quat = None
    if "body_quat_w" in data:
        quat = _finite(path, "body_quat_w", np.asarray(data["body_quat_w"]))
        if quat.shape != (t, len(names), 4):
            raise MotionFileError(path, f"body_quat_w has shape {quat.shape}, expected ({t}, {len(names)}, 4)")
    return names, pos, quat


def _check_file_bodies(path, motion: Motion, bodies, meta: dict) -> None:
    """The file's bodies whose names are pmx bodies against pmx's FK of the file's qpos."""
    names, pos, quat = bodies
    matched = [(i, motion.body_index(n)) for i, n in enumerate(names) if n in g1.BODY_NAMES]
    meta["fk_bodies_checked"] = len(matched)
    meta["file_bodies_ignored"] = [n for n in names if n not in g1.BODY_NAMES]
    if not matched:
        return
    fi, mi = (np.asarray(x) for x in zip(*matched))
    pos_err = np.linalg.norm(pos[:, fi] - motion.body_pos_w[:, mi], axis=-1)
    meta["fk_body_pos_max_error_m"] = float(pos_err.max())
    hint = ("the file's qpos and its bodies disagree: another robot model, other joint names, or a root "
            "quaternion stored x y z w (pmx reads qpos as MuJoCo writes it, w x y z)")
    if pos_err.max() > BODY_CHECK_POS_TOL_M:
        f, b = np.unravel_index(np.argmax(pos_err), pos_err.shape)
        raise MotionFileError(path, f"body {names[fi[b]]!r} at frame {f} is {pos_err[f, b]:.4g} m from pmx's "
                                    f"forward kinematics of joint_pos (tolerance {BODY_CHECK_POS_TOL_M:g} m): {hint}")
    if quat is not None:
        rot_err = rotations.quat_error_angle(rotations.quat_normalize(quat[:, fi]),
                                             motion.body_quat_w[:, mi].astype(np.float64))
        meta["fk_body_rot_max_error_rad"] = float(rot_err.max())
        if rot_err.max() > BODY_CHECK_ROT_TOL_RAD:
            f, b = np.unravel_index(np.argmax(rot_err), rot_err.shape)
            raise MotionFileError(path, f"body {names[fi[b]]!r} at frame {f} is rotated {rot_err[f, b]:.4g} rad from "
                                        f"pmx's forward kinematics of joint_pos (tolerance "
                                        f"{BODY_CHECK_ROT_TOL_RAD:g} rad): {hint}")


def read_qpos_npz(path, data: dict) -> tuple[RootJointTrajectory, float, dict]:
    """The root + joint trajectory, frame rate and metadata of a qpos-layout npz (arrays ``data``),
    every array checked (column counts, frame counts, finiteness, unit root quaternions)."""
    path = Path(path)
    fps = motion_format.file_fps(path, data)
    qpos = _finite(path, "joint_pos", np.asarray(data["joint_pos"]))
    if qpos.ndim != 2 or qpos.shape[1] != QPOS_COLUMNS:
        raise MotionFileError(path, f"joint_pos has shape {qpos.shape}, expected (T, {QPOS_COLUMNS}) "
                                    "(qpos: root xyz, root quaternion wxyz, 29 joints)")
    t = qpos.shape[0]
    if t < 1:
        raise MotionFileError(path, "the motion has no frames")
    if "joint_vel" in data:
        qvel = _finite(path, "joint_vel", np.asarray(data["joint_vel"]))
        if qvel.shape != (t, QVEL_COLUMNS):
            raise MotionFileError(path, f"joint_vel has shape {qvel.shape}, expected ({t}, {QVEL_COLUMNS}) "
                                        "(qvel: root linear, root angular, 29 joints)")
    norms = np.linalg.norm(qpos[:, 3:7], axis=-1)
    worst = int(np.argmax(np.abs(norms - 1.0)))
    if abs(norms[worst] - 1.0) > QPOS_QUAT_NORM_TOL:
        raise MotionFileError(path, f"joint_pos columns 3:7 (root quaternion) have norm {norms[worst]:.6g} at frame "
                                    f"{worst}, expected 1")
    meta = {"source_file": str(path), "source_format": "qpos_npz", "source_fps": fps,
            "velocities": "recomputed by finite differences (the file's joint_vel is not used)"}
    order = _qpos_joint_order(path, data, meta)
    traj = RootJointTrajectory(qpos[:, 0:3], rotations.quat_normalize(qpos[:, 3:7]), qpos[:, 7:][:, order])
    return traj, fps, meta


def motion_from_qpos_npz(path, data: dict, fps: float | None = None, target_fps: float | None = None) -> Motion:
    """A full ``Motion`` from a qpos-layout npz (arrays ``data`` read from ``path``): FK on pmx's model,
    the file's bodies checked against it by name (module docstring), optionally resampled."""
    path = Path(path)
    traj, file_rate, meta = read_qpos_npz(path, data)
    if fps is not None and float(fps) != file_rate:
        raise MotionFileError(path, f"the file says fps {file_rate:g}, the caller says {fps:g}")
    bodies = _file_bodies(path, data, traj.joint_pos.shape[0])
    motion = build.motion_from_trajectory(*traj, fps=file_rate, target_fps=None, metadata=meta)
    if bodies is not None:
        _check_file_bodies(path, motion, bodies, meta)
    if target_fps is not None and float(target_fps) != file_rate:
        return build.motion_from_trajectory(*traj, fps=file_rate, target_fps=target_fps, metadata=meta)
    return motion.replace(metadata={**motion.metadata, **meta})


def load_motion(path, fps: float | None = None, target_fps: float | None = None) -> Motion:
    """Load any supported motion file; ``target_fps`` resamples (None keeps the file's rate).

    ``.csv``: Unitree CSV, needs ``fps``. ``.npz``: pmx or BeyondMimic npz (``joint_pos`` (T, 29)), or
    the qpos layout (``joint_pos`` (T, 7 + 29), module docstring); ``fps`` from the file, a different
    ``fps`` argument is an error.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext == ".csv":
        return motion_from_unitree_csv(path, fps, target_fps)
    if ext == ".npz":
        data = motion_format.read_npz(path)
        jp = np.asarray(data.get("joint_pos", np.zeros((0, g1.NUM_JOINTS))))
        if jp.ndim == 2 and jp.shape[1] == QPOS_COLUMNS:
            return motion_from_qpos_npz(path, data, fps, target_fps)
        if "joint_pos" in data and (jp.ndim != 2 or jp.shape[1] != g1.NUM_JOINTS):
            raise MotionFileError(path, f"joint_pos has shape {jp.shape}: expected (T, {g1.NUM_JOINTS}) joint angles "
                                        f"(BeyondMimic / pmx npz) or (T, {QPOS_COLUMNS}) qpos (root xyz, root "
                                        "quaternion wxyz, 29 joints: the holosoma / mjlab qpos layout)")
        motion = motion_format.motion_from_npz_arrays(path, data)
        if fps is not None and float(fps) != motion.fps:
            raise MotionFileError(path, f"the file says fps {motion.fps:g}, the caller says {fps:g}")
        if target_fps is not None:
            motion = build.resample_motion(motion, target_fps)
        return motion
    raise MotionFileError(path, f"unknown motion file type {ext!r} (expected .csv or .npz)")
