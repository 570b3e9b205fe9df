"""Sole points of each foot, rigidly attached to the ankle and foot (toe-base) joints.

Five points per foot, in ``SOLE_POINT_NAMES`` order: heel, ball, toe, inner, outer. Their offsets are
given in SMPL's canonical rest frame (x to the body's left, y up, z forward) from Winter's foot
proportions (``pmx.body.skeleton``), scaled by body height H: the sole lies ``ANKLE_H * H`` below the
ankle joint; the heel is 0.2 foot lengths behind the ankle; the ball (first/fifth metatarsal heads'
midpoint) sits under the toe-base joint and the toe tip 0.3 foot lengths ahead of it; inner and outer
are half a foot width to either side, 0.45 foot lengths ahead of the ankle. Heel, inner and outer
move with the ankle, ball and toe with the toe-base joint. In the upright rest pose of the built-in
skeleton all ten points lie on the floor (z = 0 after the rest pose is stood on it).

A posed point is ``J_parent + R_parent @ offset``, with ``R_parent`` the joint's world rotation from
forward kinematics (which includes ``global_orient``'s map from the canonical frame to the world).
"""

from __future__ import annotations

import numpy as np

from pmx.body import skeleton
from pmx.body.smpl_tree import JOINT_INDEX
from pmx.xp import xp_of

SOLE_POINT_NAMES: tuple[str, ...] = ("heel", "ball", "toe", "inner", "outer")
NUM_SOLE_POINTS = len(SOLE_POINT_NAMES)
FEET = ("left", "right")

HEEL_BEHIND_ANKLE = 0.20    # foot lengths
TOE_AHEAD_OF_BALL = 0.30    # foot lengths
SIDES_AHEAD_OF_ANKLE = 0.45  # foot lengths


def sole_parents() -> np.ndarray:
    """(2, P) joint index each sole point is attached to, [left, right]."""
    out = []
    for side in FEET:
        a, f = JOINT_INDEX[f"{side}_ankle"], JOINT_INDEX[f"{side}_foot"]
        out.append([a, f, f, a, a])
    return np.asarray(out, dtype=np.int64)


def sole_offsets(height: float = skeleton.DEFAULT_HEIGHT_M) -> np.ndarray:
    """(2, P, 3) offsets in the parent joint's canonical frame (m) for a body of ``height`` m."""
    H = float(height)
    L = skeleton.FOOT_LENGTH * H
    W = skeleton.FOOT_WIDTH * H
    down_ankle = -skeleton.ANKLE_H * H
    down_ball = -skeleton.TOE_BASE_H * H
    out = np.zeros((2, NUM_SOLE_POINTS, 3))
    for k, sgn in enumerate((1.0, -1.0)):          # left foot: +x is lateral (outer)
        out[k] = [
            (0.0, down_ankle, -HEEL_BEHIND_ANKLE * L),              # heel (ankle)
            (0.0, down_ball, 0.0),                                   # ball (toe base)
            (0.0, down_ball, TOE_AHEAD_OF_BALL * L),                 # toe tip (toe base)
            (-sgn * 0.5 * W, down_ankle, SIDES_AHEAD_OF_ANKLE * L),  # inner (ankle)
            (sgn * 0.5 * W, down_ankle, SIDES_AHEAD_OF_ANKLE * L),   # outer (ankle)
        ]
    return out


def sole_points(posed_joints, posed_rots, height: float = skeleton.DEFAULT_HEIGHT_M):
    """World sole points (..., 2, P, 3) [left, right] from posed joints (..., 24, 3) and rotations
    (..., 24, 3, 3) (``Posed.joints`` / ``Posed.rotations`` or ``HumanMotion.joints`` / ``joint_rot``)."""
    xp = xp_of(posed_joints, posed_rots)
    par = sole_parents()
    off = xp.asarray(sole_offsets(height), dtype=posed_joints.dtype)
    J = posed_joints[..., par, :]                 # (..., 2, P, 3)
    R = posed_rots[..., par, :, :]                # (..., 2, P, 3, 3)
    return J + (R @ off[..., None])[..., 0]


def sole_heights(posed_joints, posed_rots, height: float = skeleton.DEFAULT_HEIGHT_M):
    """(..., 2) height of each foot's lowest sole point above z = 0 (m)."""
    return sole_points(posed_joints, posed_rots, height)[..., 2].min(axis=-1)
