"""BVH motion capture (CMU, LAFAN1, Mixamo-style skeletons) to SMPL's joint set.

Parser: ``read_bvh(path) -> BvhClip`` reads the HIERARCHY (ROOT / JOINT / End Site, OFFSET, CHANNELS
in any order and count) and MOTION blocks. End sites become zero-channel joints named
``<parent>_End``. Rotation channels compose intrinsically in the listed order (``Zrotation
Xrotation Yrotation`` -> ``Rz @ Rx @ Ry``, degrees); position channels replace the matching offset
component. ``bvh_fk(clip)`` gives global positions (T, J, 3) and rotations (T, J, 3, 3) in the file's
frame and units.

Mapping (``bvh_to_human``): named BVH joints (or midpoints of two) give SMPL joint positions; they are
scaled to metres (``units``: "auto", "m", "cm", "inch", "cmu" = (1/0.45) * 2.54 / 100 m per unit,
or a number), turned from BVH's y up to pmx's z up (``SMPL_TO_ZUP``: BVH z forward -> x, x -> y,
y up -> z), and stood on the floor (``contacts.ground_height``, the 5th percentile over frames of
the lowest sole point, moved to z = 0). The body is the
built-in skeleton at the height fitted to the BVH bone lengths (least squares; or ``height``).
SMPL world rotations: per frame, joints with one mapped child turn the built-in rest bone onto the
observed bone direction by the smallest rotation applied after the BVH joint's own global rotation
(calibrated once against the BVH rest pose), which keeps the BVH twist; joints with several mapped
children (pelvis, spine3) take the Kabsch rotation of their child bones; leaves follow their BVH
joint. FK of the result reproduces the mapped positions up to bone-length differences between the
BVH skeleton and the built-in one: the residual is reported in metadata (``fk_residual_*_m``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, get_args

import numpy as np

from pmx import rotations as rot
from pmx.body import kinematics, skeleton as _skeleton
from pmx.body.smpl_tree import JOINT_INDEX, JOINT_NAMES, NUM_JOINTS, PARENTS, SMPL_TO_ZUP, children
from pmx.data.contacts import ground_height
from pmx.data.human import HumanMotion
from pmx.data.resample import resample_human
from pmx.data.textio import read_text

CMU_UNIT_M = (1.0 / 0.45) * 2.54 / 100.0
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "cmu": CMU_UNIT_M}


class BvhError(ValueError):
    pass


@dataclass(frozen=True)
class BvhClip:
    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray                      # (J, 3) file units
    channels: tuple[tuple[str, ...], ...]    # per joint, e.g. ("Xposition", ..., "Zrotation")
    motion: np.ndarray                       # (T, C) raw channel values (degrees for rotations)
    frame_time: float
    source: str = ""

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def num_frames(self) -> int:
        return int(self.motion.shape[0])

    def index(self, name: str) -> int:
        return self.names.index(name)


def parse_bvh(text: str, source: str = "<bvh>") -> BvhClip:
    tokens = text.split()
    names, parents, offsets, channels = [], [], [], []
    stack: list[int] = []
    i = 0
    pending = None

    def need(k):
        if i + k > len(tokens):
            raise BvhError(f"{source}: file ends inside the HIERARCHY block")

    if not tokens or tokens[0].upper() != "HIERARCHY":
        raise BvhError(f"{source}: does not start with HIERARCHY")
    i = 1
    while i < len(tokens) and tokens[i].upper() != "MOTION":
        t = tokens[i]
        if t in ("ROOT", "JOINT"):
            need(2)
            pending = tokens[i + 1]
            i += 2
        elif t == "End":
            need(2)
            pending = (names[stack[-1]] if stack else "root") + "_End"
            i += 2
        elif t == "{":
            if pending is None:
                raise BvhError(f"{source}: '{{' without a joint name (token {i})")
            names.append(pending)
            parents.append(stack[-1] if stack else -1)
            offsets.append(np.zeros(3))
            channels.append(())
            stack.append(len(names) - 1)
            pending = None
            i += 1
        elif t == "}":
            if not stack:
                raise BvhError(f"{source}: unbalanced '}}' in HIERARCHY")
            stack.pop()
            i += 1
        elif t == "OFFSET":
            need(4)
            try:
                offsets[stack[-1]] = np.array([float(x) for x in tokens[i + 1:i + 4]])
            except (ValueError, IndexError) as e:
                raise BvhError(f"{source}: bad OFFSET near token {i}") from e
            i += 4
        elif t == "CHANNELS":
            need(2)
            n = int(tokens[i + 1])
            ch = tuple(tokens[i + 2:i + 2 + n])
            for c in ch:
                if not re.fullmatch(r"[XYZ](position|rotation)", c):
                    raise BvhError(f"{source}: unknown channel {c!r} of joint {names[stack[-1]]}")
            channels[stack[-1]] = ch
            i += 2 + n
        else:
            raise BvhError(f"{source}: unexpected token {t!r} in HIERARCHY")
    if stack:
        raise BvhError(f"{source}: unbalanced braces in HIERARCHY")
    if i >= len(tokens):
        raise BvhError(f"{source}: no MOTION block")
    try:
        assert tokens[i + 1].rstrip(":") == "Frames"
        nframes = int(tokens[i + 2])
        assert tokens[i + 3] == "Frame" and tokens[i + 4].rstrip(":") == "Time"
        frame_time = float(tokens[i + 5])
    except (AssertionError, IndexError, ValueError) as e:
        raise BvhError(f"{source}: MOTION header must read 'Frames: N' and 'Frame Time: dt'") from e
    if nframes < 1:
        raise BvhError(f"{source}: MOTION has {nframes} frames ('Frames: {nframes}'), at least 1 is needed")
    data = tokens[i + 6:]
    nch = sum(len(c) for c in channels)
    if len(data) != nframes * nch:
        raise BvhError(f"{source}: MOTION has {len(data)} values, expected {nframes} frames x {nch} channels")
    motion = np.asarray(data, dtype=np.float64).reshape(nframes, nch)
    if not np.all(np.isfinite(motion)):
        raise BvhError(f"{source}: MOTION contains NaN or inf")
    if frame_time <= 0:
        raise BvhError(f"{source}: Frame Time must be positive, got {frame_time}")
    return BvhClip(tuple(names), tuple(parents), np.asarray(offsets), tuple(channels), motion, frame_time, source)


def read_bvh(path) -> BvhClip:
    """Read a ``.bvh`` file (or a gzip-compressed ``.bvh.gz``)."""

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such BVH file")
    return parse_bvh(read_text(path), str(path))


def bvh_fk(clip: BvhClip, frames=None):
    """Global positions (T, J, 3) (file units) and rotations (T, J, 3, 3) of every joint."""
    M = clip.motion if frames is None else clip.motion[frames]
    T = M.shape[0]
    J = len(clip.names)
    pos = np.zeros((T, J, 3))
    R = np.zeros((T, J, 3, 3))
    col = 0
    for j in range(J):  # the fixed tree, in file order (parents precede children)
        ch = clip.channels[j]
        vals = M[:, col:col + len(ch)]
        col += len(ch)
        local_t = np.broadcast_to(clip.offsets[j], (T, 3)).copy()
        rot_axes = ""
        rot_cols = []
        for k, c in enumerate(ch):
            axis = "XYZ".index(c[0])
            if c.endswith("position"):
                local_t[:, axis] = vals[:, k]
            else:
                rot_axes += c[0]
                rot_cols.append(k)
        local_R = np.broadcast_to(np.eye(3), (T, 3, 3)).copy()
        if len(rot_axes) == 3:
            local_R = rot.euler_to_mat(np.deg2rad(vals[:, rot_cols]), rot_axes)
        else:  # one or two rotation channels: compose them in order
            for k, ax in zip(rot_cols, rot_axes):
                aa = np.zeros((T, 3))
                aa[:, "XYZ".index(ax)] = np.deg2rad(vals[:, k])
                local_R = local_R @ rot.axis_angle_to_mat(aa)
        p = clip.parents[j]
        if p < 0:
            R[:, j] = local_R
            pos[:, j] = local_t
        else:
            R[:, j] = R[:, p] @ local_R
            pos[:, j] = pos[:, p] + np.einsum("tij,tj->ti", R[:, p], local_t)
    return pos, R


# SMPL joint -> candidate BVH sources (first present wins). A source is a joint name or a pair of
# names (their midpoint). OWNERS names the BVH joint whose global rotation gives a joint's twist when
# it is not the (first) source joint itself.
def _sym(table: dict) -> dict:
    out = {}
    for k, v in table.items():
        out[k] = v
        if k.startswith("left_"):
            def flip(s):
                if isinstance(s, tuple):
                    return tuple(flip(x) for x in s)
                if s is None:
                    return None
                return s.replace("Left", "Right").replace("LHip", "RHip").replace("LFing", "RFing").replace("LThumb", "RThumb")
            out["right_" + k[5:]] = [flip(c) for c in v]
    return out


CMU_MAP = _sym({
    "pelvis": ["Hips"], "left_hip": ["LeftUpLeg"], "spine1": ["Spine"], "left_knee": ["LeftLeg"],
    "spine2": [("Spine", "Spine1")], "left_ankle": ["LeftFoot"], "spine3": ["Spine1"],
    "left_foot": ["LeftToeBase"], "neck": ["Neck1"], "left_collar": [("Spine1", "LeftArm")],
    "head": ["Head"], "left_shoulder": ["LeftArm"], "left_elbow": ["LeftForeArm"], "left_wrist": ["LeftHand"],
    "left_hand": ["LFingers", "LeftFingerBase"],
})
CMU_OWNERS = {"left_collar": "LeftShoulder", "right_collar": "RightShoulder"}
LAFAN1_MAP = _sym({
    "pelvis": ["Hips"], "left_hip": ["LeftUpLeg"], "spine1": ["Spine"], "left_knee": ["LeftLeg"],
    "spine2": ["Spine1"], "left_ankle": ["LeftFoot"], "spine3": ["Spine2"],
    "left_foot": ["LeftToe", "LeftToeBase"], "neck": ["Neck"], "left_collar": ["LeftShoulder"], "head": ["Head"],
    "left_shoulder": ["LeftArm"], "left_elbow": ["LeftForeArm"], "left_wrist": ["LeftHand"],
    "left_hand": ["LeftHandMiddle1", "LeftHand_End", None],
})
SKELETONS = {"cmu": (CMU_MAP, CMU_OWNERS), "lafan1": (LAFAN1_MAP, {})}
BvhRest = Literal["builtin", "scaled", "bvh"]   # the SMPL fit's skeleton for a BVH clip (load_human's bvh_rest)
REST_CHOICES = get_args(BvhRest)


def detect_skeleton(clip: BvhClip) -> str:
    return _detect(clip.names, clip.source)


def _detect(joint_names, where: str) -> str:
    names = set(_strip(n) for n in joint_names)
    if {"LHipJoint", "LowerBack"} <= names:
        return "cmu"
    if {"Hips", "LeftUpLeg", "Spine1", "LeftArm", "LeftForeArm"} <= names:
        return "lafan1"
    raise BvhError(f"{where}: not a human skeleton pmx can map to SMPL: its joints {sorted(names)[:12]}"
                   f"{'...' if len(names) > 12 else ''} are neither CMU's (LHipJoint, LowerBack, ...) nor "
                   "LAFAN1's (Hips, LeftUpLeg, Spine1, LeftArm, LeftForeArm, ...)")


def _strip(name: str) -> str:
    return name.split(":")[-1]


def _rest_positions(clip: BvhClip) -> np.ndarray:
    zero = BvhClip(clip.names, clip.parents, clip.offsets, clip.channels,
                   np.zeros((1, clip.motion.shape[1])), clip.frame_time, clip.source)
    return bvh_fk(zero)[0][0]


def _resolve(joint_names, where: str, skeleton_name: str):
    table, owners = SKELETONS[skeleton_name]
    idx = {_strip(n): k for k, n in enumerate(joint_names)}
    src, own = {}, {}
    for name in JOINT_NAMES:
        chosen = None
        for cand in table[name]:
            if cand is None:
                chosen = None
                break
            parts = cand if isinstance(cand, tuple) else (cand,)
            if all(p in idx for p in parts):
                chosen = tuple(idx[p] for p in parts)
                break
        else:
            if name in ("pelvis",) or not name.endswith("hand"):
                raise BvhError(f"{where}: {skeleton_name} skeleton needs one of {table[name]} for SMPL "
                               f"joint {name}")
        if chosen is not None:
            src[name] = chosen
            o = owners.get(name)
            own[name] = idx[o] if o in idx else chosen[0]
    return src, own


def _mapped(pos, src) -> np.ndarray:
    out = np.full(pos.shape[:-2] + (NUM_JOINTS, 3), np.nan)
    for name, parts in src.items():
        out[..., JOINT_INDEX[name], :] = pos[..., list(parts), :].mean(axis=-2)
    return out


def fit_height(mapped_rest: np.ndarray) -> float:
    """Height (file units) whose built-in skeleton's bone lengths best match the mapped rest pose."""
    unit = _skeleton.rest_joints(1.0)
    num = den = 0.0
    for i, p in enumerate(PARENTS):
        if p >= 0 and np.all(np.isfinite(mapped_rest[[i, p]])):
            lb = np.linalg.norm(mapped_rest[i] - mapped_rest[p])
            lu = np.linalg.norm(unit[i] - unit[p])
            num += lb * lu
            den += lu * lu
    return num / den


def resolve_units(units, raw_height: float, where: str) -> tuple[str, float]:
    if isinstance(units, (int, float)):
        return f"{float(units)} m/unit", float(units)
    if units != "auto":
        if units not in UNITS:
            raise BvhError(f"{where}: units {units!r} not in {sorted(UNITS)} or a number")
        return units, UNITS[units]
    for name in ("m", "cmu", "inch", "cm", "mm"):
        if 1.0 <= raw_height * UNITS[name] <= 2.3:
            return name, UNITS[name]
    raise BvhError(f"{where}: cannot infer units from a skeleton {raw_height:.3g} units tall; pass units=")


def bvh_to_human(clip: BvhClip, skeleton: str = "auto", height: float | None = None, units="auto",
                 fps: float | None = None, rest: str = "builtin") -> HumanMotion:
    """Map a BVH clip onto SMPL's joints as a HumanMotion (see the module docstring).

    ``rest="builtin"``: the built-in skeleton at the fitted (or given) height, so the result is
    consistent with ``BodyModel.builtin(motion.height)``. ``rest="bvh"``: the BVH's own proportions
    (its mapped T-pose), stored as ``metadata["rest_joints"]`` (rebuild the body with
    ``BodyModel.from_rest``); FK then reproduces the mocap joint positions much more closely.
    """
    pos, G = bvh_fk(clip)
    return skeleton_motion_to_human(clip.names, _rest_positions(clip), pos, G, clip.fps, clip.source or "<bvh>",
                                    skeleton=skeleton, height=height, units=units, fps=fps, rest=rest)


def skeleton_motion_to_human(joint_names, rest_positions, pos, G, source_fps: float, where: str,
                             skeleton: str = "auto", height: float | None = None, units="auto",
                             fps: float | None = None, rest: str = "builtin", fmt: str = "bvh") -> HumanMotion:
    """``bvh_to_human`` from any mocap skeleton's forward kinematics in the BVH joint naming (the CMU
    or LAFAN1 names): ``rest_positions`` (J, 3) of the zero pose, ``pos`` (T, J, 3) global joint
    positions and ``G`` (T, J, 3, 3) global joint rotations, in the file's frame (y up) and units.
    The ASF/AMC reader (``pmx.data.asf_amc``) enters here; ``fmt`` is recorded as metadata["format"]."""

    name = _detect(joint_names, where) if skeleton == "auto" else skeleton
    if name not in SKELETONS:
        raise BvhError(f"{where}: skeleton {name!r} not in {sorted(SKELETONS)} or 'auto'")
    src, own = _resolve(joint_names, where, name)
    is_mapped = np.array([n in src for n in JOINT_NAMES])
    rest_raw = _mapped(np.asarray(rest_positions, dtype=np.float64), src)
    raw_h = fit_height(rest_raw)
    unit_name, unit_m = resolve_units(units, raw_h, where)
    H = raw_h * unit_m if height is None else float(height)
    rest_s = _skeleton.rest_joints(H)
    if rest not in REST_CHOICES:
        raise BvhError(f"{where}: rest must be one of {REST_CHOICES}, got {rest!r}")
    A = SMPL_TO_ZUP
    P = np.einsum("ij,tkj->tki", A, _mapped(pos, src) * unit_m)            # (T, 24, 3) world targets
    # Rest frame of the BVH: x left, y up, z forward (canonical), from the mapped rest pose.
    li, ri = JOINT_INDEX["left_hip"], JOINT_INDEX["right_hip"]
    x = rest_raw[li] - rest_raw[ri]
    x /= np.linalg.norm(x)
    y = rest_raw[JOINT_INDEX["spine3"]] - rest_raw[0]
    y -= np.dot(y, x) * x
    y /= np.linalg.norm(y)
    B = np.stack([x, y, np.cross(x, y)])
    e = rest_raw @ B.T                                                        # canonical rest of the BVH
    if rest in ("bvh", "scaled"):
        own_rest = rest_s.copy()
        for i, p in enumerate(PARENTS):  # mapped joints from the BVH, others keep built-in offsets
            if p < 0:
                continue
            bone = rest_s[i] - rest_s[p]
            if is_mapped[i] and is_mapped[p]:
                clip_bone = (e[i] - e[p]) * unit_m
                if rest == "bvh":
                    bone = clip_bone
                else:  # built-in direction, the clip's length
                    n = np.linalg.norm(bone)
                    bone = bone * (np.linalg.norm(clip_bone) / n) if n > 1e-9 else bone
            own_rest[i] = own_rest[p] + bone
        rest_s = own_rest
    T = P.shape[0]
    W = np.zeros((T, NUM_JOINTS, 3, 3))
    Q = np.zeros((T, NUM_JOINTS, 3))       # where FK of the rotations so far puts each joint
    Q[:, 0] = P[:, 0]
    for i in range(NUM_JOINTS):  # the fixed tree; parents first
        p = PARENTS[i]
        if p >= 0:
            Q[:, i] = Q[:, p] + W[:, p] @ (rest_s[i] - rest_s[p])
        ch = [c for c in children(i) if is_mapped[c]]
        if not is_mapped[i]:
            W[:, i] = W[:, p]
            continue
        AGB = A @ G[:, own[JOINT_NAMES[i]]] @ B.T
        # Bones aim from the posed joint (Q), not from its target (P): an offset upstream (a bone
        # length the skeleton lacks, a BVH joint SMPL has no counterpart of) is then not carried
        # down the chain.
        if len(ch) >= 2:
            d = rest_s[ch] - rest_s[i]
            d /= np.linalg.norm(d, axis=-1, keepdims=True)
            t = P[:, ch] - Q[:, i:i + 1]
            t /= np.maximum(np.linalg.norm(t, axis=-1, keepdims=True), 1e-9)
            W[:, i] = rot.rotation_fit(np.broadcast_to(d, t.shape), t)
        elif len(ch) == 1:
            c = ch[0]
            d = rest_s[c] - rest_s[i]
            C = rot.rotation_between_vectors(d, e[c] - e[i])
            W0 = AGB @ C
            W[:, i] = rot.rotation_between_vectors(W0 @ d, P[:, c] - Q[:, i]) @ W0
        else:
            W[:, i] = AGB
    local = np.einsum("tpji,tpjk->tpik", W[:, list(np.maximum(PARENTS, 0))], W)
    local[:, 0] = W[:, 0]
    aa = rot.mat_to_axis_angle(local)
    transl = P[:, 0] - rest_s[0]
    posed = kinematics.forward_kinematics(aa[:, 0], aa[:, 1:], transl, rest_s)
    floor = ground_height(posed.joints, posed.rotations, H)
    transl = transl - np.array([0.0, 0.0, floor])
    joints = posed.joints - np.array([0.0, 0.0, floor])
    P = P - np.array([0.0, 0.0, floor])
    err = np.linalg.norm(joints[:, is_mapped] - P[:, is_mapped], axis=-1)
    md = {
        "format": fmt, "skeleton": name, "units": unit_name, "unit_m": unit_m, "fitted_height_m": raw_h * unit_m,
        "height_m": H, "floor_shift_m": -floor, "source_fps": float(source_fps), "rest": rest,
        "body_model": f"builtin({H:.3f} m)" if rest == "builtin" else f"{rest} rest (metadata rest_joints)",
        "mapping": {k: [joint_names[j] for j in v] for k, v in src.items()},
        "fk_residual_mean_m": float(err.mean()), "fk_residual_max_m": float(err.max()),
        "fk_residual_per_joint_m": {JOINT_NAMES[j]: float(err[:, k].mean())
                                    for k, j in enumerate(np.flatnonzero(is_mapped))},
    }
    if rest != "builtin":
        md["rest_joints"] = rest_s.tolist()
    m = HumanMotion(fps=float(source_fps), global_orient=aa[:, 0], body_pose=aa[:, 1:], transl=transl, joints=joints,
                    joint_rot=np.asarray(posed.rotations), height=H, source=where, metadata=md).validate()
    if fps is not None:
        m = resample_human(m, fps).validate()
    return m
