"""The geometric foot-contact rule shared by the human and the robot side (the only definition).

A foot point is *planted* at frame t when its height above the ground is at most
``HEIGHT_THRESHOLD_M`` (0.03 m) AND its horizontal speed is at most ``SPEED_THRESHOLD_MPS``
(0.35 m/s). The robot's motion files (``pmx.motion.contacts``: the lowest sole sphere) and the human
data without a mat (``pmx.data.contacts.geometric_contacts``: the lowest sole point of the ankle /
toe group, or a joint centre resting on the floor) both apply it, each with its own ground height.

Loads from contacts: single support puts the whole body weight on the contact foot, flight none, and
double support splits it by the whole-body centre of mass projected, in the ground plane, onto the
segment from the left to the right sole centre (``right_share_from_com``: the right foot's share
``s``, clipped; the left carries ``1 - s``). ``pmx.pressure.pressure_offset`` of these loads is the
offset of a motion without measured pressure. Pure numpy; imports no pmx stage.
"""

from __future__ import annotations

import numpy as np

HEIGHT_THRESHOLD_M = 0.03    # at most this far above the ground
SPEED_THRESHOLD_MPS = 0.35   # and moving at most this fast horizontally
SHARE_CLIP = (0.01, 0.99)    # the right foot's share in double support


def planted(height_above_ground, horizontal_speed, height_threshold: float = HEIGHT_THRESHOLD_M,
            speed_threshold: float = SPEED_THRESHOLD_MPS) -> np.ndarray:
    """Bool array: low enough (``<= height_threshold`` m) and slow enough (``<= speed_threshold`` m/s)."""
    return ((np.asarray(height_above_ground) <= height_threshold)
            & (np.asarray(horizontal_speed) <= speed_threshold))


def right_share_from_com(com_w, sole_pos_w, clip=SHARE_CLIP) -> np.ndarray:
    """(T,) right foot's share of the load: CoM (T, >=2) projected onto the left -> right sole
    centres, the mean over the sole points of ``sole_pos_w`` (T, 2, P, >=2), in the ground plane."""
    com = np.asarray(com_w, dtype=np.float64)[..., :2]
    centre = np.asarray(sole_pos_w, dtype=np.float64)[..., :2].mean(axis=-2)  # (T, 2, 2)
    left, right = centre[..., 0, :], centre[..., 1, :]
    seg = right - left
    s = np.sum((com - left) * seg, axis=-1) / np.maximum(np.sum(seg * seg, axis=-1), 1e-12)
    return np.clip(s, clip[0], clip[1])


def loads_from_contacts(foot_contact, right_share):
    """Per-foot loads (phi_left, phi_right) in body weights from contacts (T, 2) [left, right] and
    the double-support split ``right_share`` (T,)."""
    c = np.asarray(foot_contact, dtype=bool)
    s = np.asarray(right_share, dtype=np.float64)
    both = c[..., 0] & c[..., 1]
    phi_l = np.where(both, 1.0 - s, c[..., 0].astype(float))
    phi_r = np.where(both, s, c[..., 1].astype(float))
    return phi_l, phi_r
