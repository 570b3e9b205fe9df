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

It is told from a BeyondMimic / pmx npz by the column count of ``joint_pos``. The qpos is the
motion: pmx rebuilds the bodies by forward kinematics of it on its own model (the robot it
simulates). The file's bodies whose names are pmx's (the others, e.g. ``world``, are ignored) are
then compared with that FK, and how depends on what a disagreement means:

* what the qpos alone fixes is checked, and a disagreement is an error naming it: the root body's
  position and orientation (the free joint's qpos; a root quaternion stored x y z w is named), and
  every body's orientation relative to the root (the joint angles turned through the joint axes,
  which every description of the G1 shares; a wrong joint order, or every quaternion of the file
  stored x y z w, turns bodies by tenths of a radian);
* the other bodies' positions also depend on the link offsets of the writer's robot description,
  which need not be pmx's (holosoma 0.0.3's own files: ``waist_roll_link`` 9 mm lower, so the torso
  and arms sit 5 to 10.6 mm from pmx's FK): they are reported per body
  (``metadata["fk_body_pos_offset_m"]``; ``body_offset_warning``), and refused only beyond
  ``BODY_OFFSET_MAX_M``, far more than two descriptions of one robot differ.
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
# The file's bodies against pmx's FK of the file's qpos (module docstring). Same qpos: float rounding
# (~1e-7 m, ~1e-7 rad); a quaternion or joint order that is wrong turns bodies by tenths of a radian.
BODY_POS_TOL_M = 1e-3      # the root's position must agree to this; other bodies beyond it are reported
BODY_ROT_TOL_RAD = 1e-2    # the root's orientation, and every body's relative to the root
BODY_OFFSET_MAX_M = 0.05   # any body farther is refused: 5x the 10.6 mm between holosoma's G1 and pmx's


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


def _relative_rotation_error(file_root, file_quat, fk_root, fk_quat) -> np.ndarray:
    """(T, M) angle between each body's orientation relative to its root in the file and in pmx's FK:
    what the joint angles fix, whatever the root."""
    def relative(root, quat):
        return rotations.quat_mul(rotations.quat_conj(root)[:, None], quat)
    return rotations.quat_error_angle(relative(file_root, file_quat), relative(fk_root, fk_quat))


def _worst(err: np.ndarray) -> tuple[int, int]:
    """(frame, column) of the largest entry of a (T, M) error."""
    f, b = np.unravel_index(np.argmax(err), err.shape)
    return int(f), int(b)


def _check_root_rotation(path, file_root, qpos_root) -> np.ndarray:
    """(T,) angle between the file's root body and the qpos root quaternion; an error beyond
    ``BODY_ROT_TOL_RAD``, which names a quaternion stored x y z w when that reading agrees."""
    err = rotations.quat_error_angle(file_root, qpos_root)
    if err.max() <= BODY_ROT_TOL_RAD:
        return err
    f = int(np.argmax(err))
    if rotations.quat_error_angle(file_root, rotations.xyzw_to_wxyz(qpos_root)).max() <= BODY_ROT_TOL_RAD:
        raise MotionFileError(path, "quaternion order: joint_pos columns 3:7 hold the root quaternion x y z w "
                                    f"(read so, they give the file's {g1.ROOT_BODY!r} orientation on every frame; "
                                    f"read w x y z, as MuJoCo's qpos is, frame {f} is {err[f]:.4g} rad off)")
    raise MotionFileError(path, f"root orientation: the file's {g1.ROOT_BODY!r} body at frame {f} is rotated "
                                f"{err[f]:.4g} rad from joint_pos columns 3:7 (the root quaternion w x y z; "
                                f"tolerance {BODY_ROT_TOL_RAD:g} rad): the qpos is not the motion of the file's bodies")


def _check_joint_rotations(path, names, file_root, file_quat, fk_root, fk_quat) -> np.ndarray:
    """(T, M) relative-rotation error of the bodies ``names``; an error beyond ``BODY_ROT_TOL_RAD``,
    which names the quaternion order when the file's quaternions read x y z w agree."""
    err = _relative_rotation_error(file_root, file_quat, fk_root, fk_quat)
    if err.max() <= BODY_ROT_TOL_RAD:
        return err
    f, b = _worst(err)
    as_xyzw = _relative_rotation_error(rotations.xyzw_to_wxyz(file_root), rotations.xyzw_to_wxyz(file_quat),
                                       fk_root, fk_quat)
    if as_xyzw.max() <= BODY_ROT_TOL_RAD:
        raise MotionFileError(path, "quaternion order: the file's quaternions (joint_pos columns 3:7, body_quat_w) "
                                    "are x y z w (read so, every body agrees with pmx's forward kinematics; read "
                                    f"w x y z, as MuJoCo writes them, body {names[b]!r} at frame {f} is "
                                    f"{err[f, b]:.4g} rad off)")
    raise MotionFileError(path, f"joint angles: body {names[b]!r} at frame {f} is rotated {err[f, b]:.4g} rad, "
                                f"relative to {g1.ROOT_BODY!r}, from pmx's forward kinematics of joint_pos "
                                f"(tolerance {BODY_ROT_TOL_RAD:g} rad): the joint columns are not pmx's joints "
                                "(wrong joint order or joint_names, or another robot's joints)")


def _check_root_position(path, offset: np.ndarray) -> None:
    """``offset`` (T,): the file's root body to the qpos root position; an error beyond ``BODY_POS_TOL_M``."""
    if offset.max() > BODY_POS_TOL_M:
        f = int(np.argmax(offset))
        raise MotionFileError(path, f"root position: the file's {g1.ROOT_BODY!r} body at frame {f} is "
                                    f"{offset[f]:.4g} m from joint_pos columns 0:3 (the root position; "
                                    f"tolerance {BODY_POS_TOL_M:g} m): the qpos is not the motion of the file's bodies")


def _check_offset_limit(path, names, offset: np.ndarray) -> None:
    """``offset`` (T, M): the file's bodies ``names`` to pmx's FK; an error beyond ``BODY_OFFSET_MAX_M``."""
    if offset.max() > BODY_OFFSET_MAX_M:
        f, b = _worst(offset)
        raise MotionFileError(path, f"body {names[b]!r} at frame {f} is {offset[f, b]:.4g} m from pmx's forward "
                                    f"kinematics of joint_pos, more than two descriptions of the G1 differ "
                                    f"(limit {BODY_OFFSET_MAX_M:g} m): the file's qpos and bodies disagree (wrong "
                                    "joint order or joint_names, a root quaternion stored x y z w, or another robot)")


def _check_file_bodies(path, root_quat, motion: Motion, bodies) -> dict:
    """The file's bodies whose names are pmx bodies against pmx's FK ``motion`` of the file's qpos
    (root quaternion ``root_quat``, w x y z): checked where a disagreement means a wrong qpos, the
    position offsets reported (module docstring). Returns the report (metadata keys)."""
    names, pos, quat = bodies
    matched = [(i, motion.body_index(n)) for i, n in enumerate(names) if n in g1.BODY_NAMES]
    report = {"fk_bodies_checked": len(matched),
              "file_bodies_ignored": [n for n in names if n not in g1.BODY_NAMES]}
    if not matched:
        return report
    fi, mi = (np.asarray(x) for x in zip(*matched))
    checked = [names[i] for i in fi]
    root = checked.index(g1.ROOT_BODY) if g1.ROOT_BODY in checked else None
    offset = np.linalg.norm(pos[:, fi] - motion.body_pos_w[:, mi], axis=-1)
    if root is not None:
        _check_root_position(path, offset[:, root])
    if quat is not None:
        file_quat = rotations.quat_normalize(quat[:, fi])
        file_root = root_quat if root is None else file_quat[:, root]  # no root body: the qpos's
        root_err = _check_root_rotation(path, file_root, root_quat)
        joint_err = _check_joint_rotations(path, checked, file_root, file_quat, root_quat,
                                           motion.body_quat_w[:, mi].astype(np.float64))
        report["fk_body_rot_max_error_rad"] = float(max(root_err.max(), joint_err.max()))
    _check_offset_limit(path, checked, offset)
    report["fk_body_pos_max_error_m"] = float(offset.max())
    report["fk_body_pos_offset_m"] = {n: float(v) for n, v in zip(checked, offset.max(axis=0))}
    return report


def body_offset_warning(metadata: dict) -> str | None:
    """The warning for a motion whose source file's bodies sit more than ``BODY_POS_TOL_M`` from pmx's
    FK of its qpos (``metadata["fk_body_pos_offset_m"]``, the qpos-layout reader's report), or None."""
    offsets = metadata.get("fk_body_pos_offset_m") or {}
    over = {n: v for n, v in offsets.items() if v > BODY_POS_TOL_M}
    if not over:
        return None
    worst = max(over, key=over.get)
    return (f"{metadata.get('source_file', 'the motion')}: {len(over)} of the file's {len(offsets)} bodies are "
            f"more than {BODY_POS_TOL_M * 1000:g} mm from pmx's forward kinematics of its qpos (up to "
            f"{over[worst] * 1000:.1f} mm, {worst}): the file's body frames come from another description of "
            "the robot; the motion is its qpos, its bodies are rebuilt on pmx's model "
            "(`python -m pmx.motion info` lists the offsets)")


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
    the file's bodies checked against it by name and their offsets reported in the metadata (module
    docstring), optionally resampled."""
    path = Path(path)
    traj, file_rate, meta = read_qpos_npz(path, data)
    if fps is not None and float(fps) != file_rate:
        raise MotionFileError(path, f"the file says fps {file_rate:g}, the caller says {fps:g}")
    bodies = _file_bodies(path, data, traj.joint_pos.shape[0])
    motion = build.motion_from_trajectory(*traj, fps=file_rate, target_fps=None, metadata=meta)
    if bodies is not None:
        meta.update(_check_file_bodies(path, traj.root_quat, motion, bodies))
    if target_fps is not None and float(target_fps) != file_rate:
        return build.motion_from_trajectory(*traj, fps=file_rate, target_fps=target_fps, metadata=meta)
    return motion.replace(metadata={**motion.metadata, **meta})


def check_bodies_follow_joints(path, motion: Motion) -> None:
    """A BeyondMimic / pmx npz stores the joint angles and the bodies both; they must describe one
    motion: every body's orientation relative to the root is pmx's FK of ``joint_pos`` within
    ``BODY_ROT_TOL_RAD``, and every body sits within ``BODY_OFFSET_MAX_M`` of it. ``joint_names``
    that do not name ``joint_pos``'s columns (reversed, shuffled) or another robot's bodies are an
    error naming the file, the body and the frame."""
    root = motion.body_index(g1.ROOT_BODY)
    fk = build.motion_kinematics(motion)
    file_quat = rotations.quat_normalize(motion.body_quat_w.astype(np.float64))
    _check_joint_rotations(path, motion.body_names, file_quat[:, root], file_quat, fk.body_quat_w[:, root],
                           fk.body_quat_w)
    _check_offset_limit(path, motion.body_names, np.linalg.norm(motion.body_pos_w - fk.body_pos_w, axis=-1))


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
        check_bodies_follow_joints(path, motion)
        if fps is not None and float(fps) != motion.fps:
            raise MotionFileError(path, f"the file says fps {motion.fps:g}, the caller says {fps:g}")
        if target_fps is not None:
            motion = build.resample_motion(motion, target_fps)
        return motion
    raise MotionFileError(path, f"unknown motion file type {ext!r} (expected .csv or .npz)")
