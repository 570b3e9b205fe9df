"""Whole-body centre of mass from SMPL joints, with Winter's segment parameters.

Segment masses (fractions of body mass) and CoM locations (fraction of the way from the proximal to
the distal joint) are those of Winter, *Biomechanics and Motor Control of Human Movement* (4th ed.,
table 4.1, after Dempster): head+neck 0.081 (CoM at the head joint), trunk 0.497 (midway pelvis to
hip centres to midway shoulders, Winter's greater trochanter to glenohumeral joint), upper arm 0.028 (0.436), forearm 0.016 (0.430), hand 0.006 (0.506), thigh 0.100 (0.433),
shank 0.0465 (0.433), foot 0.0145 (midway ankle to toe base). The masses sum to 1.
"""

from __future__ import annotations

import numpy as np

from pmx.body.smpl_tree import JOINT_INDEX
from pmx.xp import xp_of

_SEGMENTS = [("neck", "head", 0.081, 1.0), (("left_hip", "right_hip"), ("left_shoulder", "right_shoulder"), 0.497, 0.5)]
for _s in ("left", "right"):
    _SEGMENTS += [
        (f"{_s}_shoulder", f"{_s}_elbow", 0.028, 0.436), (f"{_s}_elbow", f"{_s}_wrist", 0.016, 0.430),
        (f"{_s}_wrist", f"{_s}_hand", 0.006, 0.506), (f"{_s}_hip", f"{_s}_knee", 0.100, 0.433),
        (f"{_s}_knee", f"{_s}_ankle", 0.0465, 0.433), (f"{_s}_ankle", f"{_s}_foot", 0.0145, 0.5),
    ]



def _ends(names) -> np.ndarray:
    """(S, 2) joint pairs whose midpoint is each segment end (a single joint is paired with itself)."""
    out = []
    for n in names:
        pair = n if isinstance(n, tuple) else (n, n)
        out.append([JOINT_INDEX[pair[0]], JOINT_INDEX[pair[1]]])
    return np.asarray(out)


PROXIMAL = _ends([a for a, _, _, _ in _SEGMENTS])
DISTAL = _ends([b for _, b, _, _ in _SEGMENTS])
MASS_FRACTION = np.array([m for _, _, m, _ in _SEGMENTS])
COM_FRACTION = np.array([c for _, _, _, c in _SEGMENTS])


def center_of_mass(joints):
    """(..., 3) whole-body CoM (m, same frame as ``joints`` (..., 24, 3))."""
    xp = xp_of(joints)
    p = 0.5 * (joints[..., PROXIMAL[:, 0], :] + joints[..., PROXIMAL[:, 1], :])
    d = 0.5 * (joints[..., DISTAL[:, 0], :] + joints[..., DISTAL[:, 1], :])
    c = xp.asarray(COM_FRACTION, dtype=joints.dtype)[:, None]
    seg = p + c * (d - p)
    m = xp.asarray(MASS_FRACTION / MASS_FRACTION.sum(), dtype=joints.dtype)
    return xp.einsum("s,...sc->...c", m, seg)
