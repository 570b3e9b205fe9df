"""One entry point for human motion: ``load_human(path)`` and the pmx human ``.npz`` layout.

    from pmx.data.load import load_human, save_human
    m = load_human("01_01.bvh", fps=30)          # BVH / AMASS .npz / MotionPRO folder / pmx .npz
    m = load_human("01_01.amc")                  # CMU ASF/AMC (01.asf found beside it, or asf=...)
    save_human(m, "01_01_human.npz")

Dispatch (``format="auto"``): a folder holding ``pressure.npz`` -> MotionPRO; ``*.bvh`` -> BVH;
``*.amc`` -> ASF/AMC (``pmx.data.asf_amc``; its skeleton is ``asf`` or found beside it, its frame rate
``amc_fps``, default 120: AMC files store none); ``.bvh.gz`` / ``.amc.gz`` are read gunzipped; an
``.npz`` with ``poses``/``trans`` or ``root_orient``/``pose_body`` -> AMASS; an ``.npz`` with
``global_orient`` and ``joints`` -> the pmx layout below ("smpl"; "estimate" is the same layout as
written by the estimator). Then: resampled to ``fps`` when given, contacts / foot loads / the
pressure offset filled in when missing (from the mat when there is one, ``contact_source="mat"``;
otherwise from geometry, ``"geometry"``: ``contacts.geometric_contacts`` and the robot's CoM-split
loads), and ``HumanMotion.validate()``.

pmx human npz (``save_human``; all arrays float32 unless said): ``fps`` (), ``global_orient`` (T,3),
``body_pose`` (T,23,3), ``transl`` (T,3), ``betas`` (10,), ``height`` (), ``joints`` (T,24,3),
``joint_rot`` (T,24,3,3), and when present ``contact`` (T,24) bool, ``foot_load`` (T,2),
``pressure_offset`` (T,), ``pressure`` (T,rows,cols) uint8 counts (/255), ``mat`` (JSON str);
``contact_source``, ``source`` (str), ``metadata`` (JSON str), ``format`` = "pmx-human-1".
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Literal, get_args

import numpy as np

from pmx import pressure as pressure_mod, safe_load
from pmx.body.model import BodyModel
from pmx.data import amass, asf_amc, bvh, contacts, mat as matmod, motionpro
from pmx.data.asf_amc import DEFAULT_AMC_FPS
from pmx.data.bvh import BvhRest
from pmx.data.human import HumanMotion, MatGeometry
from pmx.data.resample import resample_human
from pmx.data.textio import motion_suffix

FORMAT_TAG = "pmx-human-1"
Format = Literal["auto", "smpl", "amass", "bvh", "amc", "motionpro", "estimate"]
FORMATS = get_args(Format)


def save_human(motion: HumanMotion, path) -> Path:
    """Write ``motion`` (validated first) in the pmx human npz layout."""
    motion.validate()
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(".npz")
    path.parent.mkdir(parents=True, exist_ok=True)
    f32 = lambda a: np.asarray(a, dtype=np.float32)  # noqa: E731
    out = {
        "format": np.asarray(FORMAT_TAG), "fps": np.asarray(float(motion.fps)),
        "global_orient": f32(motion.global_orient), "body_pose": f32(motion.body_pose),
        "transl": f32(motion.transl), "betas": f32(motion.betas), "height": np.asarray(float(motion.height)),
        "joints": f32(motion.joints), "joint_rot": f32(motion.joint_rot),
        "contact_source": np.asarray(motion.contact_source), "source": np.asarray(motion.source),
        "metadata": np.asarray(json.dumps(motion.metadata, default=_json_default)),
    }
    if motion.contact is not None:
        out["contact"] = np.asarray(motion.contact, dtype=bool)
    if motion.foot_load is not None:
        out["foot_load"] = f32(motion.foot_load)
    if motion.pressure_offset is not None:
        out["pressure_offset"] = f32(motion.pressure_offset)
    if motion.pressure is not None:
        out["pressure"] = np.clip(np.rint(np.asarray(motion.pressure) * 255.0), 0, 255).astype(np.uint8)
    if motion.mat is not None:
        out["mat"] = np.asarray(json.dumps(motion.mat.to_dict()))
    np.savez_compressed(path, **out)
    return path


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    return str(o)


def read_pmx_human(path) -> HumanMotion:
    path = Path(path)
    d = safe_load.read_npz(path)
    need = ("fps", "global_orient", "body_pose", "transl", "joints", "joint_rot")
    missing = [k for k in need if k not in d]
    if missing:
        raise ValueError(f"{path}: not a pmx human npz, missing {missing} (has {sorted(d)})")
    f64 = lambda k: None if k not in d else np.asarray(d[k], dtype=np.float64)  # noqa: E731
    return HumanMotion(
        fps=float(d["fps"]), global_orient=f64("global_orient"), body_pose=f64("body_pose"),
        transl=f64("transl"), joints=f64("joints"), joint_rot=f64("joint_rot"),
        betas=f64("betas") if "betas" in d else np.zeros(10),
        height=float(d["height"]) if "height" in d else 1.70,
        contact=None if "contact" not in d else d["contact"].astype(bool),
        foot_load=f64("foot_load"), pressure_offset=f64("pressure_offset"),
        pressure=None if "pressure" not in d else d["pressure"].astype(np.float64) / 255.0,
        mat=MatGeometry(**json.loads(str(d["mat"]))) if "mat" in d else None,
        contact_source=str(d.get("contact_source", "none")), source=str(path),
        metadata=json.loads(str(d["metadata"])) if "metadata" in d else {},
    ).validate()


def detect_format(path) -> str:
    path = Path(path)
    if path.is_dir():
        if (path / "pressure.npz").is_file():
            return "motionpro"
        raise ValueError(f"{path}: a folder without pressure.npz is no MotionPRO sequence "
                         "(use pmx.data.motionpro.list_sequences for a dataset root)")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file or folder")

    suffix = motion_suffix(path)
    if suffix == ".bvh":
        return "bvh"
    if suffix == ".amc":
        return "amc"
    if suffix == ".asf":
        raise ValueError(f"{path}: an ASF file holds only the skeleton; read its AMC motion "
                         "(load_human(TRIAL.amc, asf=...) or python -m pmx.retarget SUBJECT.asf TRIAL.amc)")
    if path.suffix.lower() == ".npz":
        keys = set(safe_load.npz_keys(path))   # the zip's directory only: no array is read
        if {"global_orient", "joints", "fps"} <= keys:
            return "smpl"
        if "poses" in keys or {"root_orient", "pose_body"} <= keys:
            return "amass"
        raise ValueError(f"{path}: npz with keys {sorted(keys)} is neither AMASS (poses, trans) nor pmx "
                         "(global_orient, joints, fps)")
    raise ValueError(f"{path}: unknown motion file type {path.suffix!r} (.bvh, .amc, .npz, or a MotionPRO folder)")


def add_contacts(motion: HumanMotion) -> HumanMotion:
    """Fill missing ``contact`` / ``foot_load`` / ``pressure_offset`` (mat when present, else geometry)."""

    m = motion
    where = m.source
    if m.pressure is not None:
        mat = m.mat or MatGeometry()
        contact = m.contact if m.contact is not None else contacts.contact_labels(m.joints, m.pressure, mat, where=where)
        loads = m.foot_load if m.foot_load is not None else matmod.foot_pressure_sums(
            m.pressure, m.joints, mat, m.joint_rot, m.height, where=where)
        offset = m.pressure_offset if m.pressure_offset is not None else matmod.human_pressure_offset(loads=loads)
        src = m.contact_source if m.contact is not None and m.contact_source != "none" else "mat"
        return m.replace(contact=contact, foot_load=loads, pressure_offset=offset, mat=mat, contact_source=src)
    if m.contact is not None and m.foot_load is not None and m.pressure_offset is not None:
        return m

    contact = m.contact
    md = dict(m.metadata)
    if contact is None:
        contact = contacts.geometric_contacts(m.joints, m.joint_rot, m.fps, m.height, where=where)
        md.update(contact_rule="geometry", contact_ground_m=contacts.ground_height(m.joints, m.joint_rot, m.height),
                  contact_margin_m=contacts.GEOMETRY_MARGIN_M, contact_speed_mps=contacts.GEOMETRY_SPEED_MPS)
    loads = m.foot_load if m.foot_load is not None else contacts.geometric_foot_loads(
        m.joints, m.joint_rot, contact, m.height)
    offset = m.pressure_offset if m.pressure_offset is not None else pressure_mod.pressure_offset(
        loads[:, 0], loads[:, 1])
    src = m.contact_source if m.contact is not None and m.contact_source != "none" else "geometry"
    return m.replace(contact=contact, foot_load=loads, pressure_offset=offset, contact_source=src, metadata=md)


def load_human(path, format: Format = "auto", fps: float | None = None, height: float | None = None,
               body_model=None, mat: MatGeometry | str | None = None, units="auto", skeleton: str = "auto",
               bvh_rest: BvhRest = "builtin", asf=None, amc_fps: float = DEFAULT_AMC_FPS,
               gender: amass.Gender | None = None) -> HumanMotion:
    """Read any supported human motion into a validated ``HumanMotion`` (see the module docstring).

    ``height`` sets the built-in skeleton's height for AMASS and BVH (default: 1.70 m for AMASS,
    fitted to the bone lengths for BVH); ``body_model`` (``BodyModel.from_file``) replaces it.
    ``mat``: a MotionPRO folder's mat geometry, a ``MatGeometry`` or a preset name
    ("motionpro", "motionpro_cropped"). ``bvh_rest``: ``pmx.data.bvh.bvh_to_human``'s ``rest``
    ("builtin", "scaled" or "bvh"), also used for ASF/AMC. ``asf``: the skeleton of an AMC (default:
    ``SUBJECT.asf`` beside ``SUBJECT_TRIAL.amc``, see ``asf_amc.find_asf``); ``amc_fps``: its frame
    rate (AMC files store none; CMU's are 120 fps). ``gender``: an AMASS subject's, instead of the
    file's (required when the file stores it as a pickled object, ``amass.file_gender``).

    No file is unpickled (``pmx.safe_load``): an npz's object arrays are refused, MotionPRO's
    ``smpl.npy`` goes through the restricted unpickler.
    """

    if format not in FORMATS:
        raise ValueError(f"format {format!r} not in {FORMATS}")
    fmt = detect_format(path) if format == "auto" else format
    if fmt == "motionpro":
        seq = motionpro.read_sequence(path, mat=MatGeometry() if mat is None else mat)
        m = motionpro.sequence_to_human(seq, body_model)
    elif fmt == "bvh":
        m = bvh.bvh_to_human(bvh.read_bvh(path), skeleton=skeleton, height=height, units=units, rest=bvh_rest)
    elif fmt == "amc":
        m = asf_amc.load_asf_amc(path, asf, fps=amc_fps, skeleton=skeleton, height=height, units=units,
                                 rest=bvh_rest)
    elif fmt == "amass":
        body = body_model if body_model is not None else (BodyModel.builtin(height) if height else None)
        m = amass.read_amass(path, body_model=body, gender=gender)
    else:
        m = read_pmx_human(path)
        if fmt == "estimate":
            m = m.replace(metadata={**m.metadata, "format": "estimate"})
    if fps is not None:
        m = resample_human(m, fps, body_model=body_model if fmt in ("amass", "motionpro") else None)
    return add_contacts(m).validate()
