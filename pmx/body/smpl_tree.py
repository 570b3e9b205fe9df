"""SMPL's 24-joint kinematic tree: names, parents and the joint subsets the paper uses.

Names and order are SMPL's (the order of ``body_pose``'s 23 joints after the pelvis). The canonical
frame of SMPL's rest pose is y up, x to the body's left, z forward; ``SMPL_TO_ZUP`` maps it to pmx's
world convention (x forward, y left, z up, as in MuJoCo and the G1 scene).
"""

from __future__ import annotations

import numpy as np

JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck",
    "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hand", "right_hand",
)
NUM_JOINTS = len(JOINT_NAMES)  # 24
NUM_BODY_JOINTS = NUM_JOINTS - 1  # 23 in ``body_pose``

PARENTS: tuple[int, ...] = (
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21,
)

JOINT_INDEX = {n: i for i, n in enumerate(JOINT_NAMES)}

# The joints whose contact the paper labels (hips, knees, ankles, feet, wrists; REFERENCE.md 1).
CONTACT_JOINTS: tuple[int, ...] = (1, 2, 4, 5, 7, 8, 10, 11, 20, 21)
# Per-foot joints (ankle, foot/toe base) used for foot contact and the pressure split.
LEFT_FOOT_JOINTS: tuple[int, ...] = (7, 10)
RIGHT_FOOT_JOINTS: tuple[int, ...] = (8, 11)
# Lower body for the paper's LPM ablation metric (pelvis, hips, knees, ankles, feet).
LOWER_BODY_JOINTS: tuple[int, ...] = (0, 1, 2, 4, 5, 7, 8, 10, 11)
# FRAPPE's root-relative 3D joint loss uses the first 22 joints (no hand joints).
BODY22: tuple[int, ...] = tuple(range(22))

# Left/right mirror permutation of the joints (for augmentation and symmetry tests).
MIRROR: tuple[int, ...] = tuple(
    JOINT_INDEX[n.replace("left_", "@").replace("right_", "left_").replace("@", "right_")]
    for n in JOINT_NAMES
)

# world = SMPL_TO_ZUP @ smpl  (smpl z forward -> world x, smpl x left -> world y, smpl y up -> world z)
SMPL_TO_ZUP = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def children(j: int) -> tuple[int, ...]:
    return tuple(i for i, p in enumerate(PARENTS) if p == j)
