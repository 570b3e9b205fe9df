"""AMASS motion files (``.npz``) to ``HumanMotion``.

Keys read, both spellings:

* SMPL+H (AMASS's release): ``poses`` (T, 156) = root 3 + 21 body joints x 3 + 2 x 15 hand joints x 3;
  ``trans`` (T, 3); ``betas`` (16,); ``mocap_framerate``; ``gender``.
* SMPL-X (AMASS's SMPL-X release): ``poses`` (T, 165) = root 3 + 21 body x 3 + jaw, 2 eyes (9) +
  hands (90), or split ``root_orient`` (T, 3), ``pose_body`` (T, 63), ``pose_hand``; ``trans``;
  ``betas``; ``mocap_frame_rate``.
* plain SMPL: ``poses`` (T, 72) = root 3 + 23 joints x 3.

Nothing is unpickled (``pmx.safe_load``): a file whose ``gender`` is an object array (a pickled
string) is read from its numeric keys, and the gender then comes from the caller (``--gender``).

SMPL-H and SMPL-X share SMPL's first 22 joints (pelvis ... right_wrist) in the same order, so their
21 body joints map onto SMPL's ``body_pose`` joints 1-21 directly; SMPL's two hand joints (22, 23:
left_hand, right_hand) have no counterpart there and are set to zero rotation (the hand articulation
is dropped). AMASS's world is already z up, as pmx's. ``betas`` beyond the body model's are dropped;
with the built-in skeleton (no model file) betas are carried in the result but ignored by FK.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal, get_args

import numpy as np

from pmx import safe_load
from pmx.body.model import BodyModel
from pmx.body.smpl_tree import NUM_BODY_JOINTS
from pmx.data.human import HumanMotion
from pmx.data.resample import resample_human


class AmassError(ValueError):
    pass


Gender = Literal["female", "male", "neutral"]   # an AMASS subject's gender (SMPL's three model files)
GENDERS = get_args(Gender)
# every key read as numbers; an object array under one of them is an error, other object keys are ignored
NUMERIC_KEYS = ("poses", "root_orient", "pose_body", "trans", "betas", "mocap_framerate", "mocap_frame_rate")


def _get(z, *names):
    for n in names:
        if n in z:
            return z[n], n
    return None, None


def amass_pose(z: dict, where: str):
    """(global_orient (T, 3), body_pose (T, 23, 3), layout name) from an AMASS key dict."""
    root, _ = _get(z, "root_orient")
    body, _ = _get(z, "pose_body")
    poses, _ = _get(z, "poses")
    if root is not None and body is not None:
        root, body = np.asarray(root, float), np.asarray(body, float)
        if body.ndim != 2 or body.shape[1] not in (63, 69):
            raise AmassError(f"{where}: pose_body has shape {body.shape}, expected (T, 63)")
        layout = "smplx-split"
    elif poses is not None:
        poses = np.asarray(poses, float)
        if poses.ndim != 2 or poses.shape[1] not in (72, 156, 165):
            raise AmassError(f"{where}: poses has shape {poses.shape}, expected (T, 72 | 156 | 165)")
        root = poses[:, :3]
        body = poses[:, 3:72] if poses.shape[1] == 72 else poses[:, 3:66]
        layout = {72: "smpl", 156: "smplh", 165: "smplx"}[poses.shape[1]]
    else:
        raise AmassError(f"{where}: no pose keys: need 'poses' or 'root_orient' + 'pose_body' (has {sorted(z)})")
    T = root.shape[0]
    if root.shape != (T, 3) or body.shape[0] != T:
        raise AmassError(f"{where}: root orientation {root.shape} and body pose {body.shape} disagree")
    bp = np.zeros((T, NUM_BODY_JOINTS, 3))
    n = body.shape[1] // 3
    bp[:, :n] = body.reshape(T, n, 3)
    return root, bp, layout


def file_gender(path, z: dict, objects, gender: Gender | None) -> str | None:
    """The subject's gender: ``gender`` when given, else the file's string ``gender`` (None without
    one). A ``gender`` stored as an object array cannot be read without unpickling it: an error
    asking for ``gender`` (``--gender``) unless it is given."""
    if gender is not None:
        if gender not in GENDERS:
            raise AmassError(f"{path}: gender {gender!r} not in {GENDERS}")
        return gender
    if "gender" in objects:
        raise AmassError(f"{path}: 'gender' is stored as an object array (a pickled Python object), which pmx does "
                         f"not unpickle; pass the subject's gender (--gender {'|'.join(GENDERS)})")
    g = z.get("gender")
    if g is None:
        return None
    g = np.asarray(g)
    if g.dtype.kind not in "US" or g.size != 1:
        raise AmassError(f"{path}: 'gender' is {g.dtype} of shape {g.shape}, expected one string")
    value = g.reshape(()).item()
    return value.decode("latin1") if isinstance(value, bytes) else str(value)


def read_amass(path, body_model=None, fps: float | None = None, gender: Gender | None = None) -> HumanMotion:
    """Read an AMASS ``.npz`` without unpickling anything (``pmx.safe_load``: object arrays are never
    read; the pose keys must hold numbers); resample to ``fps`` when given (rotation-correct,
    ``resample_human``). ``gender`` overrides the file's (``file_gender``)."""

    path = Path(path)
    where = str(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such AMASS file")
    z, objects = safe_load.read_npz_without_objects(path)
    used = [k for k in objects if k in NUMERIC_KEYS]
    if used:
        raise AmassError(f"{where}: {used[0]!r} is an object array (pickled Python objects), expected numbers; "
                         "pmx does not unpickle data files")
    go, bp, layout = amass_pose(z, where)
    trans, _ = _get(z, "trans")
    if trans is None:
        raise AmassError(f"{where}: missing 'trans' (has {sorted(z)})")
    trans = np.asarray(trans, float)
    T = go.shape[0]
    if trans.shape != (T, 3):
        raise AmassError(f"{where}: trans has shape {trans.shape}, poses have {T} frames")
    rate, rate_key = _get(z, "mocap_framerate", "mocap_frame_rate")
    if rate is None:
        raise AmassError(f"{where}: no frame rate (mocap_framerate / mocap_frame_rate)")
    src_fps = float(rate)
    betas, _ = _get(z, "betas")
    betas = np.zeros(10) if betas is None else np.asarray(betas, float).reshape(-1)
    betas = np.concatenate([betas, np.zeros(max(0, 10 - betas.size))])[:max(10, body_model.num_betas if body_model else 10)]
    for name, a in (("poses", go), ("poses", bp), ("trans", trans), ("betas", betas)):
        if not np.all(np.isfinite(a)):
            raise AmassError(f"{where}: {name} contains NaN or inf")
    body = BodyModel.builtin() if body_model is None else body_model
    b = betas[: body.num_betas] if body.has_mesh else betas[:10]
    posed = body.forward(go, bp, trans, b if body.has_mesh else None)
    md = {"format": "amass", "layout": layout, "frame_rate_key": rate_key,
          "gender": file_gender(where, z, objects, gender), "object_keys_ignored": sorted(set(objects) - {"gender"}),
          "hands": "dropped (SMPL joints 22, 23 set to zero)" if layout != "smpl" else "from poses"}
    md.update(body.describe())
    m = HumanMotion(fps=src_fps, global_orient=go, body_pose=bp, transl=trans, joints=np.asarray(posed.joints),
                    joint_rot=np.asarray(posed.rotations), betas=betas[:10], height=body.height(b if body.has_mesh else None),
                    source=where, metadata=md).validate()
    if fps is not None:
        m = resample_human(m, fps, body_model=body_model).validate()
    return m
