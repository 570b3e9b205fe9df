"""MotionPRO sequence folders, exactly as the public FRAPPE release lays them out (REFERENCE.md 1).

    root/<date>/<subject>/<motion>/
        color/*.png|jpg      RGB frames (sorted by name)
        pressure.npz         key "pressure": (N, rows, cols) 8-bit counts (read as counts / 255)
        smpl.npy             pickled dict: betas (first 10 used), body_pose (N, 69),
                             global_orient (N, 3), transl (N, 3); read through
                             pmx.safe_load's restricted unpickler (arrays and containers only)
        bbox.npy             (N, >=5) person boxes [i, x1, y1, x2, y2, score, ...]   (optional)
        features.npy         (N, D) per-frame image features (D = 2048 in FRAPPE)   (optional)
        keypoints.npy        (N, 24, 3) SMPL joints                                  (optional)
        contact.npy          (N, 24) or (N, 10) per-joint contact labels             (optional)
        meta.json            written by pmx only: fps, mat geometry, features file name, source,
                             world_from_smpl (the release leaves these implicit: 30 Hz, 160 x 120);
                             synthetic sequences add subject_height_m and, for a motion with its
                             own skeleton (BVH rest="scaled"/"bvh"), rest_joints (24, 3)

All streams are at one rate (the release resamples everything to 30 Hz) and must have the same
number of frames N. ``betas`` may be (K,), (1, K) or per-frame (N, K): the first 10 of the (mean)
row are used.

World frame. pmx's world is z up with the mat on z = 0. ``world_from_smpl`` (a 3x3 rotation, or
a 4x4 transform) maps the SMPL parameters' frame into it; None means: take it from ``meta.json``,
else detect the up axis from the posed skeleton (pelvis -> head direction averaged over the clip;
z up -> identity, y up -> ``SMPL_TO_ZUP``). What was used is recorded in the HumanMotion metadata.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pmx import safe_load
from pmx.body import kinematics
from pmx.body.model import BodyModel
from pmx.body.smpl_tree import CONTACT_JOINTS, NUM_BODY_JOINTS, NUM_JOINTS, SMPL_TO_ZUP
from pmx.data import contacts, mat as matmod
from pmx.data.human import HumanMotion, MatGeometry

DEFAULT_FPS = 30.0
SMPL_KEYS = ("betas", "body_pose", "global_orient", "transl")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


class MotionProError(ValueError):
    """A MotionPRO folder that cannot be read as released; the message names the file."""


@dataclass
class MotionProSequence:
    folder: Path
    pressure: np.ndarray                 # (T, rows, cols) float in [0, 1]
    smpl: dict                           # betas (10,), body_pose (T, 69), global_orient (T, 3), transl (T, 3)
    fps: float = DEFAULT_FPS
    rgb_paths: list = field(default_factory=list)
    bbox: np.ndarray | None = None
    features: np.ndarray | None = None
    keypoints: np.ndarray | None = None
    contact: np.ndarray | None = None
    mat: MatGeometry = field(default_factory=MatGeometry)
    metadata: dict = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return int(self.pressure.shape[0])


def _finite(path, name, a):
    if a.dtype.kind in "fc" and not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a.reshape(a.shape[0], -1)).all(-1))[:5, 0].tolist() if a.ndim else []
        raise MotionProError(f"{path}: {name} contains NaN or inf (first bad frames {bad})")


def _read_smpl(path: Path) -> dict:
    raw = safe_load.read_npy_pickle(path)   # the release's pickled dict, through the restricted unpickler
    if isinstance(raw, np.ndarray) and raw.dtype == object and raw.shape == ():
        raw = raw.item()
    if not isinstance(raw, dict):
        raise MotionProError(f"{path}: expected a pickled dict (np.save of a dict), got {type(raw).__name__}")
    bad = [k for k in SMPL_KEYS if k in raw and np.asarray(raw[k]).dtype.hasobject]
    if bad:
        raise MotionProError(f"{path}: {bad[0]} holds Python objects, expected numbers")
    missing = [k for k in SMPL_KEYS if k not in raw]
    if missing:
        raise MotionProError(f"{path}: missing SMPL keys {missing} (has {sorted(raw)})")
    out = {k: np.asarray(raw[k], dtype=np.float64) for k in SMPL_KEYS}
    b = out["betas"]
    b = b.reshape(-1, b.shape[-1]).mean(0) if b.ndim > 1 else b
    if b.shape[0] < 10:
        b = np.concatenate([b, np.zeros(10 - b.shape[0])])
    out["betas"] = b[:10]
    bp = out["body_pose"]
    if bp.ndim == 3 and bp.shape[1:] == (NUM_BODY_JOINTS, 3):
        bp = bp.reshape(bp.shape[0], -1)
    if bp.ndim != 2 or bp.shape[1] != 3 * NUM_BODY_JOINTS:
        raise MotionProError(f"{path}: body_pose has shape {out['body_pose'].shape}, expected (N, 69)")
    out["body_pose"] = bp
    for k in ("global_orient", "transl"):
        if out[k].ndim != 2 or out[k].shape[1] != 3:
            raise MotionProError(f"{path}: {k} has shape {out[k].shape}, expected (N, 3)")
    for k in SMPL_KEYS:
        _finite(path, k, out[k])
    return out


def resolve_mat(mat) -> MatGeometry:
    """``mat`` as a ``MatGeometry``: one already, or a preset name ("motionpro", "motionpro_cropped")."""
    if isinstance(mat, MatGeometry):
        return mat
    if isinstance(mat, str):
        return MatGeometry.preset(mat)
    raise TypeError(f"mat must be a MatGeometry or a preset name, got {type(mat).__name__}")


def bbox_xyxy(bbox) -> np.ndarray:
    """(N, 4) pixel boxes ``[x1, y1, x2, y2]`` from ``bbox.npy`` rows ``[i, x1, y1, x2, y2, score, ...]``."""
    return np.asarray(bbox, dtype=np.float64)[:, 1:5]


def bbox_score(bbox) -> np.ndarray:
    """(N,) detection scores (column 5 of ``bbox.npy``; ones when the file has no score column)."""
    b = np.asarray(bbox, dtype=np.float64)
    return b[:, 5] if b.shape[1] > 5 else np.ones(b.shape[0])


def _check_bbox(path: Path, b: np.ndarray) -> None:
    if b.ndim != 2 or b.shape[1] < 5:
        raise MotionProError(f"{path}: shape {b.shape}, expected (N, >=5) rows [i, x1, y1, x2, y2, score, ...]")
    i = b[:, 0]
    if b.shape[0] and (np.any(i != np.round(i)) or np.any(np.diff(i) <= 0)):
        raise MotionProError(f"{path}: column 0 must be increasing integer frame indices i "
                             f"(rows [i, x1, y1, x2, y2, score, ...]), got {i[:5].tolist()}...")
    xy = b[:, 1:5]
    bad = np.flatnonzero((xy[:, 2] < xy[:, 0]) | (xy[:, 3] < xy[:, 1]))
    if bad.size:
        raise MotionProError(f"{path}: boxes with x2 < x1 or y2 < y1 at rows {bad[:5].tolist()} "
                             "(expected [i, x1, y1, x2, y2, ...], corners in pixels)")


def read_sequence(folder, mat: MatGeometry | str = MatGeometry(), fps: float | None = None,
                  features_name: str = "features.npy", world_from_smpl=None) -> MotionProSequence:
    """Read one sequence folder; clear errors (MotionProError) name the file and the problem.

    ``fps`` None: ``meta.json``'s value, else 30 Hz. ``mat``: the geometry the maps must match, a
    ``MatGeometry`` or a preset name (``MatGeometry.preset``: "motionpro" 160 x 120 of 12.5 mm, the
    default; "motionpro_cropped" 37 x 110 of 13.15 mm); ``meta.json``'s geometry wins over the
    default when present.
    """
    mat = resolve_mat(mat)
    folder = Path(folder)
    if not folder.is_dir():
        raise MotionProError(f"{folder}: not a directory")
    meta = {}
    meta_path = folder / "meta.json"
    if meta_path.is_file():
        meta = json.loads(meta_path.read_text())
        if "mat" in meta and mat == MatGeometry():
            mat = MatGeometry(**meta["mat"])
        features_name = meta.get("features_name", features_name)
        if world_from_smpl is None and meta.get("world_from_smpl") is not None:
            world_from_smpl = np.asarray(meta["world_from_smpl"], dtype=np.float64)
    if fps is None:
        fps = float(meta.get("fps", DEFAULT_FPS))
    ppath = folder / "pressure.npz"
    if not ppath.is_file():
        raise MotionProError(f"{ppath}: missing (a MotionPRO sequence folder holds pressure.npz)")
    z = safe_load.read_npz(ppath)
    if "pressure" not in z:
        raise MotionProError(f"{ppath}: no key 'pressure' (has {sorted(z)})")
    counts = z["pressure"]
    if counts.ndim != 3:
        raise MotionProError(f"{ppath}: pressure has shape {counts.shape}, expected (N, rows, cols)")
    if counts.shape[1:] != (mat.rows, mat.cols):
        preset = MatGeometry.matching(counts.shape)
        hint = (f"mat={preset!r} (MatGeometry.preset({preset!r}))" if preset
                else "mat=MatGeometry.centred(rows, cols, cell_m) or MatGeometry(rows=..., cols=..., cell_m=...)")
        raise MotionProError(f"{ppath}: pressure maps are {counts.shape[1]}x{counts.shape[2]}, the mat geometry "
                             f"is {mat.rows}x{mat.cols} (pass {hint})")
    _finite(ppath, "pressure", counts)
    if counts.size and (counts.min() < 0 or counts.max() > 255):
        raise MotionProError(f"{ppath}: pressure counts must be 8-bit (0..255), got range "
                             f"[{counts.min()}, {counts.max()}]")
    if (counts.dtype.kind == "f" and counts.size and 0 < counts.max() <= 1.0
            and np.any(counts != np.round(counts))):
        raise MotionProError(f"{ppath}: pressure holds fractions in [0, 1] (max {counts.max():.3g}); the release "
                             "stores 8-bit counts 0..255 that the reader divides by 255 (already normalised?)")
    pressure = counts.astype(np.float64) / 255.0

    spath = folder / "smpl.npy"
    if not spath.is_file():
        raise MotionProError(f"{spath}: missing")
    smpl = _read_smpl(spath)

    def optional(name):
        p = folder / name
        if not p.is_file():
            return None
        a = safe_load.read_npy(p)
        _finite(p, name, a)
        return a

    bbox = optional("bbox.npy")
    if bbox is not None:
        _check_bbox(folder / "bbox.npy", bbox)
    features = optional(features_name)
    if features is not None and features.ndim != 2:
        features = features.reshape(features.shape[0], -1)
    keypoints = optional("keypoints.npy")
    if keypoints is not None and keypoints.shape[1:] != (NUM_JOINTS, 3):
        raise MotionProError(f"{folder / 'keypoints.npy'}: shape {keypoints.shape}, expected (N, 24, 3)")
    contact = optional("contact.npy")
    if contact is not None and (contact.ndim != 2 or contact.shape[1] not in (NUM_JOINTS, len(CONTACT_JOINTS))):
        raise MotionProError(f"{folder / 'contact.npy'}: shape {contact.shape}, expected (N, 24) or (N, 10)")
    if contact is not None and contact.dtype != bool and not np.isin(contact, (0, 1)).all():
        raise MotionProError(f"{folder / 'contact.npy'}: per-joint labels must be 0/1, got values "
                             f"{np.unique(contact)[:6].tolist()}")
    color = folder / "color"
    rgb = sorted(p for p in color.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES) if color.is_dir() else []

    lengths = {"pressure.npz": pressure.shape[0], "smpl.npy body_pose": smpl["body_pose"].shape[0],
               "smpl.npy global_orient": smpl["global_orient"].shape[0],
               "smpl.npy transl": smpl["transl"].shape[0]}
    for name, a in (("bbox.npy", bbox), (features_name, features), ("keypoints.npy", keypoints),
                    ("contact.npy", contact)):
        if a is not None:
            lengths[name] = a.shape[0]
    if rgb:
        lengths["color/ frames"] = len(rgb)
    if len(set(lengths.values())) != 1:
        detail = ", ".join(f"{k}: {v}" for k, v in lengths.items())
        raise MotionProError(f"{folder}: streams have different lengths ({detail})")
    md = {"source": meta.get("source", "motionpro"), "features_name": features_name}
    if meta.get("subject_height_m") is not None:
        md["subject_height_m"] = float(meta["subject_height_m"])
    if meta.get("rest_joints") is not None:
        md["rest_joints"] = meta["rest_joints"]
    if world_from_smpl is not None:
        md["world_from_smpl"] = np.asarray(world_from_smpl, dtype=np.float64).tolist()
    return MotionProSequence(folder=folder, pressure=pressure, smpl=smpl, fps=float(fps), rgb_paths=rgb,
                             bbox=bbox, features=features, keypoints=keypoints,
                             contact=None if contact is None else contact.astype(bool), mat=mat, metadata=md)


def write_sequence(folder, seq: MotionProSequence, source: str | None = None) -> Path:
    """Write ``seq`` in the released layout (+ meta.json). RGB frames are not copied: an image
    writer (pmx.data.synth) puts them into ``folder/color`` itself; ``seq.rgb_paths`` already there
    are kept."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    p = np.asarray(seq.pressure, dtype=np.float64)
    if p.shape[1:] != (seq.mat.rows, seq.mat.cols):
        raise MotionProError(f"{folder}: pressure maps are {p.shape[1:]}, the mat geometry is "
                             f"{(seq.mat.rows, seq.mat.cols)}")
    if not np.all(np.isfinite(p)):
        raise MotionProError(f"{folder}: pressure contains NaN or inf")
    np.savez_compressed(folder / "pressure.npz", pressure=np.clip(np.rint(p * 255.0), 0, 255).astype(np.uint8))
    smpl = {k: np.asarray(seq.smpl[k], dtype=np.float32) for k in SMPL_KEYS}
    np.save(folder / "smpl.npy", smpl, allow_pickle=True)
    features_name = seq.metadata.get("features_name", "features.npy")
    for name, a in (("bbox.npy", seq.bbox), (features_name, seq.features), ("keypoints.npy", seq.keypoints),
                    ("contact.npy", seq.contact)):
        if a is not None:
            np.save(folder / name, np.asarray(a))
    meta = {"fps": float(seq.fps), "mat": seq.mat.to_dict(), "features_name": features_name,
            "source": source or seq.metadata.get("source", "pmx"),
            "world_from_smpl": seq.metadata.get("world_from_smpl")}
    (folder / "meta.json").write_text(json.dumps(meta, indent=1))
    return folder


def list_sequences(root) -> list[Path]:
    """Every sequence folder under ``root`` (``root/<date>/<subject>/<motion>/`` or any folder that
    holds a pressure.npz), sorted."""
    root = Path(root)
    if not root.is_dir():
        raise MotionProError(f"{root}: not a directory")
    return sorted(p.parent for p in root.rglob("pressure.npz"))


def _detect_world(seq: MotionProSequence, body_model) -> np.ndarray:
    s = seq.smpl
    posed = body_model.forward(s["global_orient"], s["body_pose"], s["transl"], s["betas"])
    up = (posed.joints[:, 15] - posed.joints[:, 0]).mean(0)
    axis = int(np.argmax(np.abs(up)))
    if axis == 2 and up[2] > 0:
        return np.eye(3)
    if axis == 1 and up[1] > 0:
        return SMPL_TO_ZUP.copy()
    raise MotionProError(f"{seq.folder}: cannot tell the up axis of smpl.npy (mean pelvis->head {up.round(3)}); "
                         "pass world_from_smpl")


def sequence_to_human(seq: MotionProSequence, body_model=None) -> HumanMotion:
    """The sequence as a HumanMotion in pmx's world (z up, mat on z = 0).

    Contacts: ``contact.npy`` when present, else the paper's rule on the mat (``contacts.contact_labels``);
    foot loads and the pressure offset from the mat (``pmx.data.mat``); ``contact_source`` "mat".
    """

    h = float(seq.metadata.get("subject_height_m", 1.70))
    if body_model is not None:
        body = body_model
    elif seq.metadata.get("rest_joints") is not None:   # pmx-written: the motion's own skeleton
        body = BodyModel.from_rest(np.asarray(seq.metadata["rest_joints"], dtype=np.float64), h)
    else:
        body = BodyModel.builtin(h)
    s = seq.smpl
    where = str(seq.folder)
    wfs = seq.metadata.get("world_from_smpl")
    detected = wfs is None
    W = _detect_world(seq, body) if wfs is None else np.asarray(wfs, dtype=np.float64)
    t = np.zeros(3)
    if W.shape == (4, 4):
        W, t = W[:3, :3], W[:3, 3]
    if W.shape != (3, 3) or not np.allclose(W @ W.T, np.eye(3), atol=1e-6):
        raise MotionProError(f"{where}: world_from_smpl must be a rotation (3x3) or a 4x4 rigid transform")
    rest = body.rest_joints(s["betas"])
    go, tr = kinematics.change_world(s["global_orient"], s["transl"], rest[0], W, t)
    bp = s["body_pose"].reshape(-1, NUM_BODY_JOINTS, 3)
    posed = body.forward(go, bp, tr, s["betas"])
    J, R = np.asarray(posed.joints), np.asarray(posed.rotations)
    height = body.height(s["betas"])
    if seq.contact is not None:
        c = seq.contact
        if c.shape[1] == len(CONTACT_JOINTS):
            full = np.zeros((c.shape[0], NUM_JOINTS), dtype=bool)
            full[:, list(CONTACT_JOINTS)] = c
            c = full
        contact = c.astype(bool)
        csrc = "contact.npy"
    else:
        contact = contacts.contact_labels(J, seq.pressure, seq.mat, where=where)
        csrc = "mat rule (height <= tau2 0.15 m, 6x6 window sum >= tau1 0.1)"
    loads = matmod.foot_pressure_sums(seq.pressure, J, seq.mat, R, height, where=where)
    offset = matmod.human_pressure_offset(loads=loads)
    md = dict(seq.metadata)
    md.update(body.describe())
    md.update(world_from_smpl=W.tolist(), world_from_smpl_detected=detected, contact_labels=csrc,
              num_rgb_frames=len(seq.rgb_paths), has_features=seq.features is not None)
    if seq.keypoints is not None:
        md["keypoints_vs_fk_mean_m"] = float(np.linalg.norm(seq.keypoints - J, axis=-1).mean())
    return HumanMotion(
        fps=seq.fps, global_orient=np.asarray(go), body_pose=bp, transl=np.asarray(tr), joints=J, joint_rot=R,
        betas=s["betas"], height=height, contact=contact, foot_load=loads, pressure_offset=offset,
        pressure=seq.pressure, mat=seq.mat, contact_source="mat", source=where, metadata=md,
    ).validate()
