"""Acclaim ASF/AMC motion capture (the CMU Graphics Lab database's native format) to SMPL's joints.

    skel = read_asf("01.asf")                    # skeleton: units, root, bones, hierarchy
    clip = read_amc("01_01.amc", skel)           # motion: one block per frame (also .amc.gz)
    human = asf_amc_to_human(skel, clip)         # HumanMotion, 120 fps unless fps= says otherwise
    load_human("01_01.amc")                      # the same; finds 01.asf beside it (or asf=...)

ASF, as read here (keywords and bone names case-insensitive; ``#`` starts a comment, commas and
parentheses are whitespace):

* ``:units``: ``length L`` (CMU/VICON convention: a length of ``x`` file units is ``x / L`` inches, so
  one unit is ``0.0254 / L`` m; CMU's ``length 0.45`` gives 0.05644 m), ``angle deg|rad`` (the unit of
  the ASF's ``axis`` and ``orientation`` angles, and of the AMC's unless it says ``:DEGREES`` /
  ``:RADIANS`` itself); ``mass`` is read and unused.
* ``:root``: ``order`` (the AMC root columns, e.g. ``TX TY TZ RX RY RZ``, in any order, any subset),
  ``axis`` (order of the preset ``orientation``), ``position`` and ``orientation`` presets.
* ``:bonedata``: ``begin`` ... ``end`` blocks with ``name``, ``direction`` (unit vector in the global
  rest frame), ``length``, ``axis ax ay az ORDER`` (the bone's local frame C), ``dof`` (the AMC
  columns of the bone, ``rx ry rz`` in any order and subset; a bone without ``dof`` has no AMC line).
  ``limits`` (and ``id``, ``bodymass``, ``cofmass``) are read past: DOF limits are not enforced.
* ``:hierarchy``: ``begin`` ... ``end`` lines ``parent child child ...``. Other sections
  (``:documentation``, ``:version``, ``:name``, a vendor's ``:skin``) are skipped; their names are
  kept in ``AsfSkeleton.skipped``.

Kinematics (the Acclaim definition; angles about fixed axes, the first listed applied first, so
``XYZ`` means ``Rz @ Ry @ Rx``): a bone's world rotation is ``R_parent @ C @ M @ C^-1`` with
``C`` from its ``axis`` and ``M`` from its AMC values in ``dof`` order; the root's is ``O @ M_root``
(``O`` the preset orientation) and its position ``position + (tx, ty, tz)``. A bone starts where its
parent ends (the root's children at the root) and ends at ``start + R @ (direction * length)``.

AMC: ``:FULLY-SPECIFIED`` (every frame lists every bone with DOFs: a missing line is an error) and
``:DEGREES`` / ``:RADIANS`` header lines, then per frame its number (1, 2, ... consecutive) and one
line ``bone v1 v2 ...`` per bone, the values in the bone's ``dof`` order. Without
``:FULLY-SPECIFIED`` a bone missing from a frame keeps its previous frame's values (its rest pose in
the first frame); the count is reported in ``metadata["amc_held_lines"]``. Translation or length
DOFs (``tx``, ``l``) on bones other than the root are refused. AMC files carry no frame rate: ``fps``
defaults to 120, the rate of the CMU database's captures; pass another for other sources.

Mapping to SMPL: CMU's 31-bone VICON skeleton is named as the CMU BVH conversions name it (``lfemur``
-> ``LeftUpLeg``, ``thorax`` -> ``Spine1``, ...: a BVH joint sits at the start of the ASF bone of the
same place), and the BVH reader's mapping (``pmx.data.bvh.skeleton_motion_to_human``: units to m,
y up to z up, built-in skeleton at the fitted height, floor at z = 0) makes the ``HumanMotion``.
The CMU BVH conversions differ from their ASF in two ways (see ``tests/test_asf_amc.py``): a first
extra frame (a reference pose) and zero-length ``thorax`` and ``lwrist`` / ``rwrist`` bones, so their
neck, shoulders and fingers sit a bone lower than the ASF's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pmx import rotations as rot
from pmx.data.bvh import BvhError, skeleton_motion_to_human
from pmx.data.human import HumanMotion
from pmx.data.textio import read_text

DEFAULT_AMC_FPS = 120.0
INCH_M = 0.0254
ROTATION_DOFS = ("rx", "ry", "rz")
TRANSLATION_DOFS = ("tx", "ty", "tz")

# CMU's VICON bone names -> the names of the CMU BVH conversions (the BVH reader's CMU mapping).
CMU_BVH_NAMES = {"root": "Hips", "lowerback": "LowerBack", "upperback": "Spine", "thorax": "Spine1",
                 "lowerneck": "Neck", "upperneck": "Neck1", "head": "Head"}
for _side, _bvh, _short in (("l", "Left", "L"), ("r", "Right", "R")):
    CMU_BVH_NAMES.update({
        f"{_side}hipjoint": f"{_short}HipJoint", f"{_side}femur": f"{_bvh}UpLeg", f"{_side}tibia": f"{_bvh}Leg",
        f"{_side}foot": f"{_bvh}Foot", f"{_side}toes": f"{_bvh}ToeBase", f"{_side}clavicle": f"{_bvh}Shoulder",
        f"{_side}humerus": f"{_bvh}Arm", f"{_side}radius": f"{_bvh}ForeArm", f"{_side}wrist": f"{_bvh}Hand",
        f"{_side}hand": f"{_bvh}FingerBase", f"{_side}fingers": f"{_short}Fingers",
        f"{_side}thumb": f"{_short}Thumb"})


class AsfAmcError(ValueError):
    pass


@dataclass(frozen=True)
class AsfBone:
    name: str                  # lower case
    direction: np.ndarray      # (3,) unit vector, global rest frame
    length: float              # file units
    axis: np.ndarray           # (3,) radians
    axis_order: str            # e.g. "XYZ"
    dofs: tuple[str, ...]      # e.g. ("rx", "ry", "rz"); () when the bone has no AMC line
    line: int                  # line of its "begin"

    @property
    def vector(self) -> np.ndarray:
        return self.direction * self.length


@dataclass(frozen=True)
class AsfSkeleton:
    bones: tuple[AsfBone, ...]         # parents before children
    parents: tuple[int, ...]           # index into bones, -1 for the root's children
    length_unit: float                 # the ":units length" multiplier
    angle_unit: str                    # "deg" or "rad"
    root_order: tuple[str, ...]        # AMC root columns, lower case ("tx", ..., "rz")
    root_axis_order: str
    root_position: np.ndarray          # (3,) file units
    root_orientation: np.ndarray       # (3,) radians
    name: str = ""
    source: str = ""
    skipped: tuple[str, ...] = ()

    @property
    def unit_m(self) -> float:
        """Metres per file length unit (CMU/VICON: 1 unit = 1 / length inches)."""
        return INCH_M / self.length_unit

    def index(self, name: str) -> int:
        low = name.lower()
        for k, b in enumerate(self.bones):
            if b.name == low:
                return k
        raise KeyError(name)


@dataclass(frozen=True)
class AmcClip:
    root: np.ndarray                   # (T, len(root_order)) values as in the file
    bones: dict                        # bone name -> (T, len(dofs)) values as in the file
    angle_unit: str                    # "deg" or "rad": the unit of the rotation values
    frame_numbers: np.ndarray          # (T,) int
    fully_specified: bool
    held_lines: int = 0                # bone lines missing from a frame and held from the previous one
    source: str = ""
    header: tuple[str, ...] = field(default_factory=tuple)

    @property
    def num_frames(self) -> int:
        return int(self.root.shape[0])


# ---------------------------------------------------------------------------------------------
# parsing


def _lines(text: str):
    """(line number, tokens) of the non-empty lines, comments removed, commas/parentheses as spaces."""
    table = str.maketrans({"(": " ", ")": " ", ",": " "})
    for n, raw in enumerate(text.splitlines(), start=1):
        body = raw.split("#", 1)[0].translate(table).split()
        if body:
            yield n, body


def _floats(tokens, count: int, where: str, what: str) -> np.ndarray:
    if len(tokens) < count:
        raise AsfAmcError(f"{where}: {what} needs {count} numbers, got {len(tokens)}")
    try:
        out = np.array([float(t) for t in tokens[:count]])
    except ValueError:
        raise AsfAmcError(f"{where}: {what} has a non-number among {tokens[:count]}") from None
    if not np.all(np.isfinite(out)):
        raise AsfAmcError(f"{where}: {what} is not finite ({tokens[:count]})")
    return out


def _order(token: str, where: str) -> str:
    order = token.upper()
    if len(order) != 3 or set(order) != set("XYZ"):
        raise AsfAmcError(f"{where}: rotation order {token!r} must be a permutation of XYZ")
    return order


def _angle_unit(token: str, where: str) -> str:
    t = token.lower()
    if t in ("deg", "degree", "degrees"):
        return "deg"
    if t in ("rad", "radian", "radians"):
        return "rad"
    raise AsfAmcError(f"{where}: angle unit {token!r} is neither deg nor rad")


def parse_asf(text: str, source: str = "<asf>") -> AsfSkeleton:
    """Parse ASF text (see the module docstring); errors name ``source`` and the line."""
    units = {"length": 1.0, "angle": "deg"}
    root = {}
    raw_bones: list[dict] = []
    hierarchy: list[tuple[int, list[str]]] = []
    skipped: list[str] = []
    name = ""
    section = None
    bone = None
    in_limits = False
    hier_open = False
    for n, tok in _lines(text):
        where = f"{source}:{n}"
        key = tok[0].lower()
        if key.startswith(":"):
            if bone is not None:
                raise AsfAmcError(f"{where}: {tok[0]} inside the bone block begun on line {bone['line']} (no 'end')")
            section = key
            if key == ":name":
                name = " ".join(tok[1:])
            elif key not in (":version", ":units", ":documentation", ":root", ":bonedata", ":hierarchy"):
                skipped.append(tok[0])
            continue
        if section == ":units":
            if key == "length":
                units["length"] = float(_floats(tok[1:], 1, where, "length")[0])
                if units["length"] <= 0:
                    raise AsfAmcError(f"{where}: :units length must be positive, got {tok[1]}")
            elif key == "angle":
                if len(tok) < 2:
                    raise AsfAmcError(f"{where}: angle needs a unit (deg or rad)")
                units["angle"] = _angle_unit(tok[1], where)
            elif key != "mass":
                skipped.append(f":units {tok[0]}")
        elif section == ":root":
            if key == "order":
                order = tuple(t.lower() for t in tok[1:])
                bad = [t for t in order if t not in ROTATION_DOFS + TRANSLATION_DOFS]
                if bad or len(set(order)) != len(order):
                    raise AsfAmcError(f"{where}: root order {tok[1:]} must list distinct TX TY TZ RX RY RZ")
                root["order"] = order
            elif key == "axis":
                if len(tok) < 2:
                    raise AsfAmcError(f"{where}: root axis needs an order such as XYZ")
                root["axis"] = _order(tok[1], where)
            elif key == "position":
                root["position"] = _floats(tok[1:], 3, where, "root position")
            elif key == "orientation":
                root["orientation"] = _floats(tok[1:], 3, where, "root orientation")
            else:
                raise AsfAmcError(f"{where}: unknown :root entry {tok[0]!r}")
        elif section == ":bonedata":
            if key == "begin":
                if bone is not None:
                    raise AsfAmcError(f"{where}: 'begin' inside the bone block begun on line {bone['line']}")
                bone, in_limits = {"line": n}, False
                continue
            if bone is None:
                raise AsfAmcError(f"{where}: {tok[0]!r} outside a begin/end bone block")
            if key == "end":
                for need in ("name", "direction", "length"):
                    if need not in bone:
                        raise AsfAmcError(f"{source}:{bone['line']}: bone {bone.get('name', '?')!r} has no {need}")
                raw_bones.append(bone)
                bone = None
                continue
            if in_limits and _is_number(tok[0]):
                continue                                   # a continuation line of "limits"
            in_limits = False
            if key == "name":
                if len(tok) < 2:
                    raise AsfAmcError(f"{where}: name needs a bone name")
                bone["name"] = tok[1].lower()
            elif key == "direction":
                bone["direction"] = _floats(tok[1:], 3, where, "direction")
            elif key == "length":
                bone["length"] = float(_floats(tok[1:], 1, where, "length")[0])
            elif key == "axis":
                bone["axis"] = _floats(tok[1:], 3, where, "axis")
                if len(tok) < 5:
                    raise AsfAmcError(f"{where}: axis needs three angles and an order such as XYZ")
                bone["axis_order"] = _order(tok[4], where)
            elif key == "dof":
                dofs = tuple(t.lower() for t in tok[1:])
                for d in dofs:
                    if d in TRANSLATION_DOFS or d == "l":
                        raise AsfAmcError(f"{where}: bone {bone.get('name', '?')!r} has the translation/length "
                                          f"DOF {d!r}: only rotations (rx ry rz) are supported on bones")
                    if d not in ROTATION_DOFS:
                        raise AsfAmcError(f"{where}: unknown DOF {d!r} (rx, ry, rz)")
                if len(set(dofs)) != len(dofs):
                    raise AsfAmcError(f"{where}: repeated DOF in {tok[1:]}")
                bone["dofs"] = dofs
            elif key == "limits":
                in_limits = True
            elif key not in ("id", "bodymass", "cofmass"):
                raise AsfAmcError(f"{where}: unknown bone entry {tok[0]!r}")
        elif section == ":hierarchy":
            if key == "begin":
                hier_open = True
            elif key == "end":
                hier_open = False
            elif not hier_open:
                raise AsfAmcError(f"{where}: hierarchy line outside begin/end")
            else:
                hierarchy.append((n, [t.lower() for t in tok]))
        elif section is None:
            raise AsfAmcError(f"{where}: {tok[0]!r} before the first ':' keyword; is this an ASF file?")
        # other sections (:version, :documentation, skipped ones) are read past
    if bone is not None:
        raise AsfAmcError(f"{source}:{bone['line']}: bone block without 'end'")
    if not root:
        raise AsfAmcError(f"{source}: no :root section")
    if "order" not in root:
        raise AsfAmcError(f"{source}: :root has no 'order' line (the AMC root columns)")
    if not raw_bones:
        raise AsfAmcError(f"{source}: no bones in :bonedata")
    if not hierarchy:
        raise AsfAmcError(f"{source}: no :hierarchy")
    by_name = {}
    for b in raw_bones:
        if b["name"] == "root" or b["name"] in by_name:
            raise AsfAmcError(f"{source}:{b['line']}: bone name {b['name']!r} is used twice (or is 'root')")
        by_name[b["name"]] = b
    parent_of = {}
    for n, tok in hierarchy:
        if tok[0] != "root" and tok[0] not in by_name:
            raise AsfAmcError(f"{source}:{n}: hierarchy parent {tok[0]!r} is not a bone")
        for c in tok[1:]:
            if c not in by_name:
                raise AsfAmcError(f"{source}:{n}: hierarchy child {c!r} is not a bone")
            if c in parent_of:
                raise AsfAmcError(f"{source}:{n}: bone {c!r} has two parents")
            parent_of[c] = tok[0]
    orphans = [b for b in by_name if b not in parent_of]
    if orphans:
        raise AsfAmcError(f"{source}:{by_name[orphans[0]]['line']}: bones {orphans} are not in :hierarchy")
    ordered: list[str] = []
    frontier = ["root"]
    while frontier:
        p = frontier.pop(0)
        kids = [c for _, tok in hierarchy if tok[0] == p for c in tok[1:]]
        ordered.extend(kids)
        frontier.extend(kids)
    if len(ordered) != len(by_name):
        cyc = sorted(set(by_name) - set(ordered))
        raise AsfAmcError(f"{source}: bones {cyc} do not hang from the root (a cycle in :hierarchy)")
    to_rad = np.deg2rad if units["angle"] == "deg" else (lambda a: np.asarray(a, float))
    bones, parents = [], []
    for bname in ordered:
        b = by_name[bname]
        d = np.asarray(b["direction"], float)
        nd = np.linalg.norm(d)
        if b["length"] < 0 or (b["length"] > 0 and nd < 1e-12):
            raise AsfAmcError(f"{source}:{b['line']}: bone {bname!r} has length {b['length']} and direction {d}")
        bones.append(AsfBone(bname, d / nd if nd > 0 else d, float(b["length"]),
                             to_rad(b.get("axis", np.zeros(3))), b.get("axis_order", "XYZ"),
                             b.get("dofs", ()), b["line"]))
        p = parent_of[bname]
        parents.append(-1 if p == "root" else ordered.index(p))
    return AsfSkeleton(tuple(bones), tuple(parents), units["length"], units["angle"], root["order"],
                       root.get("axis", "XYZ"), root.get("position", np.zeros(3)),
                       to_rad(root.get("orientation", np.zeros(3))), name, source, tuple(skipped))


def _is_number(tok: str) -> bool:
    try:
        float(tok)
        return True
    except ValueError:
        return False


def parse_amc(text: str, skel: AsfSkeleton, source: str = "<amc>") -> AmcClip:
    """Parse AMC text against its skeleton (see the module docstring); errors name the line."""
    ncol = {b.name: len(b.dofs) for b in skel.bones if b.dofs}
    nroot = len(skel.root_order)
    header, frames, numbers = [], [], []
    fully = False
    angle = None
    cur = None
    for n, tok in _lines(text):
        where = f"{source}:{n}"
        key = tok[0].lower()
        if key.startswith(":"):
            if frames:
                raise AsfAmcError(f"{where}: header line {tok[0]} after the first frame")
            header.append(tok[0])
            if key == ":fully-specified":
                fully = True
            elif key == ":degrees":
                angle = "deg"
            elif key == ":radians":
                angle = "rad"
            continue
        if len(tok) == 1 and tok[0].isdigit():
            k = int(tok[0])
            if numbers and k != numbers[-1] + 1:
                raise AsfAmcError(f"{where}: frame {k} follows frame {numbers[-1]} (frames must be consecutive)")
            numbers.append(k)
            cur = {"_line": n}
            frames.append(cur)
            continue
        if cur is None:
            raise AsfAmcError(f"{where}: {tok[0]!r} before the first frame number")
        if key != "root" and key not in ncol:
            if any(b.name == key for b in skel.bones):
                raise AsfAmcError(f"{where}: bone {tok[0]!r} has no DOFs in {skel.source} but a line here")
            raise AsfAmcError(f"{where}: bone {tok[0]!r} is not in the skeleton {skel.source}")
        want = nroot if key == "root" else ncol[key]
        if len(tok) - 1 != want:
            dofs = skel.root_order if key == "root" else skel.bones[skel.index(key)].dofs
            raise AsfAmcError(f"{where}: {tok[0]} has {len(tok) - 1} values, its DOFs ({' '.join(dofs)}) "
                              f"need {want}")
        if key in cur:
            raise AsfAmcError(f"{where}: {tok[0]} given twice in frame {numbers[-1]}")
        cur[key] = _floats(tok[1:], want, where, tok[0])
    if not frames:
        raise AsfAmcError(f"{source}: no frames")
    T = len(frames)
    root = np.zeros((T, nroot))
    vals = {b: np.zeros((T, c)) for b, c in ncol.items()}
    held = 0
    for t, fr in enumerate(frames):
        for b in ("root",) + tuple(ncol):
            if b in fr:
                (root if b == "root" else vals[b])[t] = fr[b]
                continue
            if fully:
                raise AsfAmcError(f"{source}:{fr['_line']}: frame {numbers[t]} has no {b} line, but the file "
                                  "says :FULLY-SPECIFIED")
            held += 1
            if t > 0:
                (root if b == "root" else vals[b])[t] = (root if b == "root" else vals[b])[t - 1]
    return AmcClip(root, vals, angle or skel.angle_unit, np.asarray(numbers), fully, held, source, tuple(header))


def read_asf(path) -> AsfSkeleton:

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such ASF file")
    return parse_asf(read_text(path), str(path))


def read_amc(path, skel: AsfSkeleton) -> AmcClip:

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such AMC file")
    return parse_amc(read_text(path), skel, str(path))


def find_asf(amc_path) -> Path:
    """The skeleton of ``amc_path``: ``SUBJECT.asf`` for CMU's ``SUBJECT_TRIAL.amc``, else ``TRIAL.asf``,
    else the only ``.asf`` in its folder."""
    amc_path = Path(amc_path)
    stem = amc_path.name
    for suf in (".gz", ".amc"):
        if stem.lower().endswith(suf):
            stem = stem[: -len(suf)]
    folder = amc_path.parent
    tried = [folder / f"{stem.split('_')[0]}.asf", folder / f"{stem}.asf"]
    for c in tried:
        if c.is_file():
            return c
    others = sorted(p for p in folder.glob("*") if p.suffix.lower() == ".asf" or p.name.lower().endswith(".asf.gz"))
    if len(others) == 1:
        return others[0]
    raise FileNotFoundError(f"{amc_path}: no skeleton found (tried {', '.join(str(t) for t in tried)}; "
                            f"{len(others)} .asf files in {folder}); pass the ASF (asf=, or "
                            "python -m pmx.retarget SUBJECT.asf TRIAL.amc)")


# ---------------------------------------------------------------------------------------------
# kinematics


def _fixed_axes(angles, order: str):
    """Rotation (..., 3, 3) of angles (..., k) (radians) about fixed axes ``order`` (k letters), the
    first applied first: ``XYZ`` -> ``Rz @ Ry @ Rx``."""
    angles = np.asarray(angles, dtype=np.float64)
    out = np.broadcast_to(np.eye(3), angles.shape[:-1] + (3, 3)).copy()
    for k, ax in enumerate(order.upper()):
        aa = np.zeros(angles.shape[:-1] + (3,))
        aa[..., "XYZ".index(ax)] = angles[..., k]
        out = rot.axis_angle_to_mat(aa) @ out
    return out


def asf_fk(skel: AsfSkeleton, clip: AmcClip | None = None):
    """Joint names, parents, positions (T, J, 3) (file units) and world rotations (T, J, 3, 3).

    Joints: the root, then the start of every bone (in ``skel.bones`` order; the joint's rotation is
    the bone's), then the end of every bone without children (``<bone>_end``, the bone's rotation).
    ``clip=None`` gives the rest pose (T = 1): root at its preset position, every DOF zero.
    """
    to_rad = np.deg2rad if (clip.angle_unit if clip else skel.angle_unit) == "deg" else (lambda a: a)
    T = 1 if clip is None else clip.num_frames
    root_vals = np.zeros((T, len(skel.root_order))) if clip is None else clip.root
    t = np.broadcast_to(skel.root_position, (T, 3)).copy()
    rcols = [k for k, d in enumerate(skel.root_order) if d in ROTATION_DOFS]
    for k, d in enumerate(skel.root_order):
        if d in TRANSLATION_DOFS:
            t[:, TRANSLATION_DOFS.index(d)] += root_vals[:, k]
    O = _fixed_axes(skel.root_orientation, skel.root_axis_order)
    M = _fixed_axes(to_rad(root_vals[:, rcols]), "".join(skel.root_order[k][1] for k in rcols))
    nb = len(skel.bones)
    R = np.zeros((T, nb, 3, 3))
    start = np.zeros((T, nb, 3))
    end = np.zeros((T, nb, 3))
    R_root = O @ M
    for k, b in enumerate(skel.bones):  # parents first
        p = skel.parents[k]
        Rp, base = (R_root, t) if p < 0 else (R[:, p], end[:, p])
        C = _fixed_axes(b.axis, b.axis_order)
        if b.dofs:
            vals = np.zeros((T, len(b.dofs))) if clip is None else clip.bones[b.name]
            local = C @ _fixed_axes(to_rad(vals), "".join(d[1] for d in b.dofs)) @ C.T
        else:
            local = np.broadcast_to(np.eye(3), (T, 3, 3))
        R[:, k] = Rp @ local
        start[:, k] = base
        end[:, k] = base + R[:, k] @ b.vector
    leaves = [k for k in range(nb) if k not in skel.parents]
    names = ["root"] + [b.name for b in skel.bones] + [skel.bones[k].name + "_end" for k in leaves]
    parents = [-1] + [p + 1 for p in skel.parents] + [k + 1 for k in leaves]
    pos = np.concatenate([t[:, None], start, end[:, leaves]], axis=1)
    G = np.concatenate([R_root[:, None], R, R[:, leaves]], axis=1)
    return names, parents, pos, G


def _bvh_name(name: str) -> str:
    if name.endswith("_end"):
        return CMU_BVH_NAMES.get(name[:-4], name[:-4]) + "_End"
    return CMU_BVH_NAMES.get(name, name)


def asf_amc_to_human(skel: AsfSkeleton, clip: AmcClip, fps: float = DEFAULT_AMC_FPS, skeleton: str = "auto",
                     height: float | None = None, units="auto", target_fps: float | None = None,
                     rest: str = "builtin") -> HumanMotion:
    """Map an ASF/AMC pair onto SMPL's joints (see the module docstring).

    ``fps``: the AMC's frame rate (AMC files do not store one; CMU's are 120). ``units``: "auto"
    takes the ASF's ``:units length`` (1 unit = 0.0254 / length m), else as ``bvh_to_human``.
    ``target_fps`` resamples; ``skeleton``, ``height`` and ``rest`` are ``bvh_to_human``'s.
    """

    where = clip.source or skel.source or "<amc>"
    if not (np.isfinite(fps) and fps > 0):
        raise AsfAmcError(f"{where}: fps must be positive, got {fps!r}")
    names, _, pos, G = asf_fk(skel, clip)
    _, _, rest_pos, _ = asf_fk(skel, None)
    bvh_names = [_bvh_name(n) for n in names]
    unit = skel.unit_m if units == "auto" else units
    try:
        m = skeleton_motion_to_human(bvh_names, rest_pos[0], pos, G, fps, where, skeleton=skeleton,
                                     height=height, units=unit, fps=target_fps, rest=rest, fmt="asf/amc")
    except BvhError as e:
        raise AsfAmcError(f"{e} (ASF bones map onto SMPL through CMU's VICON names: lfemur = LeftUpLeg, "
                          "thorax = Spine1, ...; see pmx.data.asf_amc.CMU_BVH_NAMES)") from e
    md = dict(m.metadata)
    md.update(asf=skel.source, amc=clip.source, amc_fps=float(fps), amc_fps_note=(
        "AMC files store no frame rate; this is the fps argument (default 120, the CMU database's rate)"),
        asf_length_unit=skel.length_unit, asf_angle_unit=skel.angle_unit, amc_angle_unit=clip.angle_unit,
        amc_fully_specified=clip.fully_specified, amc_held_lines=clip.held_lines,
        amc_first_frame=int(clip.frame_numbers[0]))
    if units == "auto":
        md["units"] = f"asf (1/{skel.length_unit:g} inch)"
    return m.replace(metadata=md)


def load_asf_amc(amc_path, asf_path=None, fps: float = DEFAULT_AMC_FPS, **kwargs) -> HumanMotion:
    """Read ``amc_path`` with its skeleton (``asf_path``, or ``find_asf``) into a HumanMotion."""
    skel = read_asf(asf_path if asf_path is not None else find_asf(amc_path))
    return asf_amc_to_human(skel, read_amc(amc_path, skel), fps=fps, **kwargs)
