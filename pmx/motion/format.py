"""The pmx motion: a reference trajectory of the G1, and its npz file.

File layout (``np.savez``, no pickles): the BeyondMimic / mjlab keys

    fps             (1,)        float64, frames per second (> 0)
    joint_pos       (T, 29)     float32, rad, columns named by ``joint_names``
    joint_vel       (T, 29)     float32, rad/s
    body_pos_w      (T, B, 3)   float32, m, world frame
    body_quat_w     (T, B, 4)   float32, unit quaternions w x y z, world frame
    body_lin_vel_w  (T, B, 3)   float32, m/s, world frame
    body_ang_vel_w  (T, B, 3)   float32, rad/s, world frame

plus the pmx keys

    joint_names     (29,)       str
    body_names      (B,)        str, the MuJoCo body names
    pressure_offset (T,)        float32, ``pmx.pressure.pressure_offset`` of the reference
    foot_contact    (T, 2)      bool, [left, right]
    metadata        ()          str, a JSON object

Frame ``i`` is at time ``i / fps``. A BeyondMimic file (no pmx keys) loads too: joints are then
taken in the G1 order, bodies in the model's MuJoCo order, and the contacts and pressure offset
are derived from the foot geometry (``pmx.motion.contacts``); ``metadata`` says which.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np

from pmx import safe_load
from pmx.motion import contacts
from pmx.g1 import constants as g1

BEYONDMIMIC_KEYS: tuple[str, ...] = (
    "fps", "joint_pos", "joint_vel", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w",
)
PMX_KEYS: tuple[str, ...] = ("joint_names", "body_names", "pressure_offset", "foot_contact", "metadata")
QUAT_NORM_TOL = 1e-3
OFFSET_MAX = 2.0 + 1e-3  # the airborne value of the pressure offset (k = 2), plus rounding


class MotionFileError(ValueError):
    """A motion file that cannot be read; the message is ``"<file>: <problem>"``."""

    def __init__(self, path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


_FLOAT_FIELDS = ("joint_pos", "joint_vel", "body_pos_w", "body_quat_w", "body_lin_vel_w",
                 "body_ang_vel_w", "pressure_offset")


@dataclasses.dataclass(frozen=True, eq=False)
class Motion:
    """One reference motion; arrays are numpy (float32, contacts bool), frame ``i`` at ``i / fps``."""

    fps: float
    joint_names: tuple[str, ...]
    body_names: tuple[str, ...]
    joint_pos: np.ndarray        # (T, 29)
    joint_vel: np.ndarray        # (T, 29)
    body_pos_w: np.ndarray       # (T, B, 3)
    body_quat_w: np.ndarray      # (T, B, 4) w x y z
    body_lin_vel_w: np.ndarray   # (T, B, 3)
    body_ang_vel_w: np.ndarray   # (T, B, 3)
    pressure_offset: np.ndarray  # (T,)
    foot_contact: np.ndarray     # (T, 2) [left, right]
    metadata: dict

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "fps", float(self.fps))
        set_(self, "joint_names", tuple(str(n) for n in self.joint_names))
        set_(self, "body_names", tuple(str(n) for n in self.body_names))
        for name in _FLOAT_FIELDS:
            set_(self, name, np.asarray(getattr(self, name), dtype=np.float32))
        set_(self, "foot_contact", np.asarray(self.foot_contact, dtype=bool))
        set_(self, "metadata", dict(self.metadata))
        try:
            json.dumps(self.metadata)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"invalid Motion: metadata is not JSON-serialisable ({exc})") from None
        problem = array_problem(self.fps, self.joint_names, self.body_names,
                                {f: getattr(self, f) for f in _FLOAT_FIELDS + ("foot_contact",)})
        if problem:
            raise ValueError(f"invalid Motion: {problem}")

    @property
    def num_frames(self) -> int:
        return int(self.joint_pos.shape[0])

    @property
    def dt(self) -> float:
        return 1.0 / self.fps

    @property
    def duration(self) -> float:
        """Time of the last frame, ``(num_frames - 1) / fps`` seconds."""
        return (self.num_frames - 1) / self.fps

    def body_index(self, name: str) -> int:
        return self.body_names.index(name)

    def replace(self, **changes) -> "Motion":
        return dataclasses.replace(self, **changes)

    def save(self, path) -> Path:
        return save(self, path)


def array_problem(fps, joint_names, body_names, arrays: dict) -> str | None:
    """The first thing wrong with a motion's arrays (shapes, T and B across keys, finiteness,
    quaternion norms, offset range), or None."""
    if not np.isfinite(fps) or fps <= 0:
        return f"fps must be a positive number, got {fps}"
    jp = arrays["joint_pos"]
    if jp.ndim != 2 or jp.shape[1] != g1.NUM_JOINTS:
        return f"joint_pos has shape {jp.shape}, expected (T, {g1.NUM_JOINTS})"
    t = jp.shape[0]
    if t < 1:
        return "the motion has no frames"
    if len(joint_names) != jp.shape[1]:
        return f"{len(joint_names)} joint names for {jp.shape[1]} joint columns"
    b = arrays["body_pos_w"].shape[1] if arrays["body_pos_w"].ndim == 3 else -1
    if len(body_names) != b:
        return f"{len(body_names)} body names for body_pos_w of shape {arrays['body_pos_w'].shape}"
    expected = {
        "joint_vel": (t, g1.NUM_JOINTS), "body_pos_w": (t, b, 3), "body_quat_w": (t, b, 4),
        "body_lin_vel_w": (t, b, 3), "body_ang_vel_w": (t, b, 3), "pressure_offset": (t,),
        "foot_contact": (t, 2),
    }
    for key, shape in expected.items():
        if key in arrays and arrays[key].shape != shape:
            return (f"{key} has shape {arrays[key].shape}, expected {shape} "
                    f"(T={t} frames from joint_pos, B={b} bodies from body_pos_w)")
    for key, value in arrays.items():
        if value.dtype != bool and not np.all(np.isfinite(value)):
            bad = np.argwhere(~np.isfinite(value))[0]
            return f"{key} has a non-finite value (NaN or inf) at index {tuple(int(i) for i in bad)}"
    norms = np.linalg.norm(arrays["body_quat_w"].astype(np.float64), axis=-1)
    if norms.size and np.max(np.abs(norms - 1.0)) > QUAT_NORM_TOL:
        fi, bi = np.unravel_index(np.argmax(np.abs(norms - 1.0)), norms.shape)
        return (f"body_quat_w is not unit: norm {norms[fi, bi]:.6f} at frame {fi}, "
                f"body {body_names[bi]!r}")
    if "pressure_offset" in arrays:
        o = arrays["pressure_offset"]
        if o.size and (o.min() < 0.0 or o.max() > OFFSET_MAX):
            return f"pressure_offset outside [0, 2]: min {o.min():.4g}, max {o.max():.4g}"
    return None


def check_control_rate_motion(motion: Motion, ctrl_dt: float, where=None) -> None:
    """``MotionFileError`` naming ``where`` (default: the motion's source file) unless ``motion`` is
    a G1 motion at the control rate ``1 / ctrl_dt`` with at least two frames, joints and bodies in
    the model order: what the tracking environment and the CPU evaluation can run (the one
    definition; ``pmx.sim.reference_state.check_motion`` calls it)."""
    if where is None:
        meta = getattr(motion, "metadata", None) or {}
        where = meta.get("source_file") or meta.get("source") or "the motion"
    fps = float(motion.fps)
    rate = 1.0 / ctrl_dt
    if abs(fps * ctrl_dt - 1.0) > 1e-6:
        raise MotionFileError(where, f"motion is at {fps:g} fps but the control rate is {rate:g} Hz; resample it "
                                     f"with `python -m pmx.motion convert IN --out OUT.npz --fps {rate:g}`")
    if tuple(motion.joint_names) != g1.JOINT_NAMES:
        raise MotionFileError(where, "motion joints are not the G1 joints in model order (load it with pmx.motion)")
    if tuple(motion.body_names) != g1.BODY_NAMES:
        raise MotionFileError(where, "motion bodies are not the G1 bodies in model order (load it with pmx.motion)")
    check_frame_count(motion, where)


def check_frame_count(motion: Motion, where) -> None:
    """``MotionFileError`` naming ``where`` for a motion of fewer than two frames, which neither the
    tracking environment nor an evaluation runs (nor ``pmx.motion convert`` writes)."""
    frames = int(motion.joint_pos.shape[0])
    if frames < 2:
        raise MotionFileError(where, f"motion has {frames} frame(s), at least 2 are needed")


def save(motion: Motion, path) -> Path:
    """Write ``motion`` to ``path`` (an npz, the layout in the module docstring), atomically."""
    path = Path(path)
    payload = {
        "fps": np.asarray([motion.fps], dtype=np.float64),
        "joint_pos": motion.joint_pos, "joint_vel": motion.joint_vel,
        "body_pos_w": motion.body_pos_w, "body_quat_w": motion.body_quat_w,
        "body_lin_vel_w": motion.body_lin_vel_w, "body_ang_vel_w": motion.body_ang_vel_w,
        "joint_names": np.asarray(motion.joint_names, dtype=str),
        "body_names": np.asarray(motion.body_names, dtype=str),
        "pressure_offset": motion.pressure_offset, "foot_contact": motion.foot_contact,
        "metadata": np.asarray(json.dumps(motion.metadata, sort_keys=True)),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            np.savez(f, **payload)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def names_array(path, data, key: str) -> tuple[str, ...]:
    value = data[key]
    if value.dtype.kind not in "US" or value.ndim != 1:
        raise MotionFileError(path, f"{key} must be a 1-D array of strings, got {value.dtype} {value.shape}")
    names = tuple(str(n) for n in value)
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise MotionFileError(path, f"{key} has duplicates: {dup}")
    return names


def order_by_name(path, key: str, names: tuple[str, ...], expected: tuple[str, ...]) -> np.ndarray:
    """Indices that take the file's columns named ``names`` to the order ``expected``."""
    unknown = [n for n in names if n not in expected]
    missing = [n for n in expected if n not in names]
    if unknown or missing:
        parts = []
        if unknown:
            parts.append(f"unknown {key} {unknown}")
        if missing:
            parts.append(f"missing {key} {missing}")
        raise MotionFileError(path, "; ".join(parts) + f" (expected the {len(expected)} G1 names)")
    return np.asarray([names.index(n) for n in expected])


def read_npz(path) -> dict[str, np.ndarray]:
    """Every array of the npz at ``path`` (no pickles, ``pmx.safe_load``); ``MotionFileError`` if it
    cannot be read or holds an object array."""
    path = Path(path)
    if not path.is_file():
        raise MotionFileError(path, "no such file")
    try:
        return safe_load.read_npz(path)
    except safe_load.UntrustedFileError as exc:
        raise MotionFileError(path, exc.problem) from None


def file_fps(path, data: dict) -> float:
    """The frame rate stored under the npz key ``fps`` (one positive number)."""
    if "fps" not in data:
        raise MotionFileError(path, "fps missing (key 'fps' absent)")
    fps_arr = np.asarray(data["fps"])
    if fps_arr.size != 1 or fps_arr.dtype.kind not in "iuf":
        raise MotionFileError(path, f"fps must be one number, got {fps_arr.dtype} of shape {fps_arr.shape}")
    fps = float(fps_arr.reshape(()))
    if not np.isfinite(fps) or fps <= 0:
        raise MotionFileError(path, f"fps must be a positive number, got {fps}")
    return fps


def load(path) -> Motion:
    """Read and validate a motion npz (pmx or BeyondMimic layout); raises ``MotionFileError``.

    Joint columns and bodies are reordered by name to ``pmx.g1.constants.JOINT_NAMES`` and
    ``pmx.g1.constants.BODY_NAMES``. Missing ``pressure_offset`` / ``foot_contact`` are derived from the
    foot geometry and ``metadata["derived"]`` lists them.
    """
    return motion_from_npz_arrays(path, read_npz(path))


def motion_from_npz_arrays(path, data: dict) -> Motion:
    """``load`` on the arrays ``data`` already read from the npz at ``path`` (named in errors)."""
    path = Path(path)
    fps = file_fps(path, data)
    missing = [k for k in BEYONDMIMIC_KEYS if k not in data]
    if missing:
        raise MotionFileError(path, f"missing keys {missing}")

    metadata: dict = {}
    if "metadata" in data:
        try:
            metadata = json.loads(str(data["metadata"]))
        except json.JSONDecodeError as exc:
            raise MotionFileError(path, f"metadata is not JSON ({exc})") from None
        if not isinstance(metadata, dict):
            raise MotionFileError(path, "metadata must be a JSON object")
    else:
        metadata = {"source_file": str(path), "source_format": "beyondmimic_npz"}

    arrays = {k: np.asarray(data[k]) for k in BEYONDMIMIC_KEYS[1:]}
    for key in ("pressure_offset", "foot_contact"):
        if key in data:
            arrays[key] = np.asarray(data[key])
    for key, value in arrays.items():
        if value.dtype.kind not in ("b" if key == "foot_contact" else "iuf"):
            raise MotionFileError(path, f"{key} has dtype {value.dtype}, expected numbers")
    jp = arrays["joint_pos"]
    if jp.ndim != 2 or jp.shape[1] != g1.NUM_JOINTS:
        raise MotionFileError(path, f"joint_pos has shape {jp.shape}, expected (T, {g1.NUM_JOINTS})")
    bp = arrays["body_pos_w"]
    if bp.ndim != 3:
        raise MotionFileError(path, f"body_pos_w has shape {bp.shape}, expected (T, B, 3)")

    if "joint_names" in data:
        joint_order = order_by_name(path, "joint names", names_array(path, data, "joint_names"), g1.JOINT_NAMES)
    else:
        joint_order = np.arange(g1.NUM_JOINTS)
        metadata.setdefault("joint_order", "assumed pmx.g1.constants.JOINT_NAMES (file has no joint_names)")
    if "body_names" in data:
        names = names_array(path, data, "body_names")
        if len(names) != bp.shape[1]:
            raise MotionFileError(path, f"{len(names)} body names for body_pos_w of shape {bp.shape}")
        body_order = order_by_name(path, "body names", names, g1.BODY_NAMES)
        file_body_names = names
    else:
        if bp.shape[1] != len(g1.BODY_NAMES):
            raise MotionFileError(path, f"no body_names and {bp.shape[1]} bodies; without names the "
                                        f"file must hold the model's {len(g1.BODY_NAMES)} bodies")
        body_order = np.arange(len(g1.BODY_NAMES))
        file_body_names = g1.BODY_NAMES
        metadata.setdefault("body_order", "assumed the model's MuJoCo order (file has no body_names)")

    problem = array_problem(fps, g1.JOINT_NAMES, file_body_names, arrays)
    if problem:
        raise MotionFileError(path, problem)

    for key in ("joint_pos", "joint_vel"):
        arrays[key] = arrays[key][:, joint_order]
    for key in ("body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w"):
        arrays[key] = arrays[key][:, body_order]

    have = [k for k in ("pressure_offset", "foot_contact") if k in arrays]
    if len(have) < 2:
        arrays, metadata = contacts.derive_missing_contacts(fps, arrays, metadata)
    try:
        return Motion(fps=fps, joint_names=g1.JOINT_NAMES, body_names=g1.BODY_NAMES, metadata=metadata,
                      **arrays)
    except ValueError as exc:
        raise MotionFileError(path, str(exc)) from None
