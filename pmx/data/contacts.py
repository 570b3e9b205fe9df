"""Per-joint contact labels: the paper's mat rule, and a geometric rule for sources without a mat.

Mat rule (MotionPRO / PressMimic): joint j in ``CONTACT_JOINTS`` (hips, knees, ankles, feet, wrists)
is in contact at frame t when its height is at most ``tau2`` (0.15 m) AND the normalised pressure
summed over a ``window`` x ``window`` (6 x 6) block of cells centred on its vertical projection is
at least ``tau1`` (0.1): ``P_j >= tau1 and D_j <= tau2``, the paper's equation (section "Dataset").
REFERENCE.md's note of the release code reads ``> tau1``; the paper wins, and ``strict=True`` gives
the release's strict comparison (the two differ only for a window sum of exactly tau1). The block is rows ``r - window//2 .. r - window//2 + window - 1`` (the
same for columns) around the joint's cell (r, c), clipped to the mat; a joint projecting off the mat
sees no pressure. Other joints are never in contact.

Geometric rule (no mat): ankles and feet use their sole points (``pmx.body.feet``: heel, inner and
outer for the ankle; ball and toe for the toe-base joint): in contact when the lowest of them is at
most ``margin`` above the ground and its horizontal speed is at most ``speed`` (by default the
thresholds the robot's motion files use too, ``pmx.contact_rule``: 0.03 m, 0.35 m/s). Knees, hips and
wrists use the joint centre: at most ``margin`` above the height that joint has when that body part
rests on the floor (``REST_ON_FLOOR``, fractions of body height), and slower than ``speed``. The
ground is z = 0, or with ``ground="clip"`` (default) the 5th percentile over frames of the lowest
sole point (like ``pmx.motion.contacts`` does for the robot with the minimum; the percentile keeps a
few frames of toes dipping through the floor from setting it), robust to clips a few cm off the floor.
"""

from __future__ import annotations

import numpy as np

from pmx import contact_rule
from pmx.body import feet, mass, skeleton
from pmx.finite_diff import velocity
from pmx.body.smpl_tree import CONTACT_JOINTS, JOINT_INDEX, LEFT_FOOT_JOINTS, NUM_JOINTS, RIGHT_FOOT_JOINTS
from pmx.data.human import MatGeometry
from pmx.data.mat import cell_index, check_pressure

TAU2_M = 0.15
TAU1 = 0.1
WINDOW = 6
GEOMETRY_MARGIN_M = contact_rule.HEIGHT_THRESHOLD_M     # the rule the robot's motion files use too
GEOMETRY_SPEED_MPS = contact_rule.SPEED_THRESHOLD_MPS
# Height of the joint centre (fraction of body height) when that body part lies on the floor.
REST_ON_FLOOR = {"knee": 0.030, "hip": 0.055, "wrist": 0.020}


def _check_joints(joints, where):
    J = np.asarray(joints, dtype=np.float64)
    if J.ndim != 3 or J.shape[1:] != (NUM_JOINTS, 3):
        raise ValueError(f"{where or '<joints>'}: joints have shape {J.shape}, expected (T, 24, 3)")
    if not np.all(np.isfinite(J)):
        raise ValueError(f"{where or '<joints>'}: joints contain NaN or inf")
    return J


def window_sums(pressure, cells, inside, window: int = WINDOW) -> np.ndarray:
    """Pressure summed over ``window`` x ``window`` blocks at ``cells`` (T, J, 2), via an integral image."""
    p = np.asarray(pressure, dtype=np.float64)
    T, rows, cols = p.shape
    S = np.zeros((T, rows + 1, cols + 1))
    S[:, 1:, 1:] = p.cumsum(1).cumsum(2)
    r0 = np.clip(cells[..., 0] - window // 2, 0, rows)
    c0 = np.clip(cells[..., 1] - window // 2, 0, cols)
    r1 = np.clip(cells[..., 0] - window // 2 + window, 0, rows)
    c1 = np.clip(cells[..., 1] - window // 2 + window, 0, cols)
    t = np.arange(T)[:, None]
    s = S[t, r1, c1] - S[t, r0, c1] - S[t, r1, c0] + S[t, r0, c0]
    return np.where(inside, s, 0.0)


def contact_labels(joints, pressure, mat: MatGeometry = MatGeometry(), tau2: float = TAU2_M,
                   tau1: float = TAU1, window: int = WINDOW, where: str = "", strict: bool = False) -> np.ndarray:
    """(T, 24) bool contacts by the paper's rule: height <= ``tau2`` (m) and window sum >= ``tau1``
    (normalised pressure, counts / 255; ``strict``: > ``tau1``). ``pressure`` None: the height test alone."""
    J = _check_joints(joints, where)
    if window < 1:
        raise ValueError(f"{where or '<joints>'}: contact window must be at least 1 cell, got {window}")
    idx = np.asarray(CONTACT_JOINTS)
    ok = J[:, idx, 2] <= tau2
    if pressure is not None:
        p = check_pressure(pressure, mat, J.shape[0], where)
        cells, inside = cell_index(J[:, idx, :2], mat)
        s = window_sums(p, cells, inside, window)
        ok &= inside & ((s > tau1) if strict else (s >= tau1))   # off the mat: no pressure, no contact
    out = np.zeros(J.shape[:2], dtype=bool)
    out[:, idx] = ok
    return out


GROUND_PERCENTILE = 5.0


def ground_height(joints, joint_rot, height: float = skeleton.DEFAULT_HEIGHT_M,
                  percentile: float = GROUND_PERCENTILE) -> float:
    """Ground height of a clip (m): the ``percentile``-th percentile over frames of the lowest sole
    point (robust to a few frames of a toe dipping through the floor; 0 gives the plain minimum)."""
    sp = feet.sole_points(np.asarray(joints, float), np.asarray(joint_rot, float), height)
    return float(np.percentile(sp[..., 2].reshape(sp.shape[0], -1).min(-1), percentile))


def geometric_contacts(joints, joint_rot, fps: float, height: float = skeleton.DEFAULT_HEIGHT_M,
                       ground="clip", margin: float = GEOMETRY_MARGIN_M, speed: float = GEOMETRY_SPEED_MPS,
                       where: str = "") -> np.ndarray:
    """(T, 24) bool contacts from geometry and speed alone (see the module docstring)."""
    J = _check_joints(joints, where)
    R = np.asarray(joint_rot, dtype=np.float64)
    g = ground_height(J, R, height) if ground == "clip" else float(ground)
    sp = feet.sole_points(J, R, height)                                    # (T, 2, P, 3)
    vel = velocity(sp[..., :2], fps)                                # (T, 2, P, 2)
    names = feet.SOLE_POINT_NAMES
    groups = {"ankle": [names.index(n) for n in ("heel", "inner", "outer")],
              "foot": [names.index(n) for n in ("ball", "toe")]}
    out = np.zeros(J.shape[:2], dtype=bool)
    for k, side in enumerate(feet.FEET):
        for part, pts in groups.items():
            z = sp[:, k, pts, 2]
            low = np.argmin(z, axis=-1)
            v = np.linalg.norm(np.take_along_axis(vel[:, k, pts], low[:, None, None], axis=1)[:, 0], axis=-1)
            out[:, JOINT_INDEX[f"{side}_{part}"]] = contact_rule.planted(z.min(-1) - g, v, margin, speed)
        for part, frac in REST_ON_FLOOR.items():
            j = JOINT_INDEX[f"{side}_{part}"]
            v = np.linalg.norm(velocity(J[:, j, :2], fps), axis=-1)
            out[:, j] = contact_rule.planted(J[:, j, 2] - g - frac * height, v, margin, speed)
    return out


def foot_contact_from_joints(contact) -> np.ndarray:
    """(T, 2) [left, right]: a foot touches when its ankle or toe-base joint does."""
    c = np.asarray(contact, dtype=bool)
    return np.stack([c[:, list(LEFT_FOOT_JOINTS)].any(1), c[:, list(RIGHT_FOOT_JOINTS)].any(1)], -1)


def geometric_foot_loads(joints, joint_rot, contact, height: float = skeleton.DEFAULT_HEIGHT_M) -> np.ndarray:
    """(T, 2) per-foot loads in body weights from contacts: single support 1, flight 0, double
    support split by the whole-body CoM (``pmx.body.mass``) projected on the left -> right sole
    centres (the robot's rule too, ``pmx.contact_rule``)."""
    J = np.asarray(joints, dtype=np.float64)
    sp = feet.sole_points(J, np.asarray(joint_rot, dtype=np.float64), height)
    share = contact_rule.right_share_from_com(mass.center_of_mass(J), sp)
    phi_l, phi_r = contact_rule.loads_from_contacts(foot_contact_from_joints(contact), share)
    return np.stack([phi_l, phi_r], -1)
