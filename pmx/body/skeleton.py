"""A built-in skeleton with SMPL's topology, for users without a (licence-bound) SMPL model file.

Joint centres of the rest pose (SMPL's T-pose, canonical frame: y up, x left, z forward) are placed
from the segment-length proportions of body height H tabulated by Winter, *Biomechanics and Motor
Control of Human Movement* (4th ed., 2009, fig. 4.1, after Drillis & Contini 1966): ankle height
0.039 H, knee 0.285 H, hip 0.530 H, shoulder 0.818 H, chin 0.870 H, upper arm 0.186 H, forearm
0.146 H, hand 0.108 H, foot length 0.152 H, hip width 0.191 H, shoulder width 0.259 H. Where the
table has no entry (spine joints, collars, the SMPL pelvis joint above the hip centres) the placement
follows SMPL's joint conventions, as fractions of H. Everything scales linearly with height, so
shape enters only through H (betas are ignored without a model file).

The rest pose is placed like SMPL's template: the pelvis joint at ``(0, -0.131 H, 0.017 H)``, so that
``pelvis_world = rest[0] + transl`` holds for both this skeleton and the official model.
"""

from __future__ import annotations

import numpy as np

from pmx.body.smpl_tree import JOINT_INDEX, NUM_JOINTS

DEFAULT_HEIGHT_M = 1.70

# Winter's proportions (fractions of height), heights above the floor unless said otherwise.
ANKLE_H = 0.039
KNEE_H = 0.285
HIP_H = 0.530
SHOULDER_H = 0.818
CHIN_H = 0.870
UPPER_ARM = 0.186
FOREARM = 0.146
HAND = 0.108
FOOT_LENGTH = 0.152
FOOT_WIDTH = 0.055
HIP_WIDTH = 0.191
SHOULDER_WIDTH = 0.259

# Where SMPL's joints sit relative to those landmarks (fractions of height).
PELVIS_ABOVE_HIPS = 0.053      # SMPL's pelvis joint lies above the hip-joint centres
SPINE1_ABOVE_PELVIS = 0.067
SPINE2_ABOVE_SPINE1 = 0.078
SPINE3_ABOVE_SPINE2 = 0.029
NECK_BELOW_CHIN = 0.030
HEAD_ABOVE_NECK = 0.058
COLLAR_BELOW_SHOULDER = 0.020
COLLAR_HALF_SPACING = 0.045
SHOULDER_JOINT_INSET = 0.015   # joint centre inside the acromion (half of the shoulder width)
HIP_CENTRE_FRACTION = 0.25     # hip-joint centres at +-a quarter of the hip width
KNEE_HALF_SPACING = 0.055
ANKLE_HALF_SPACING = 0.050
TOE_BASE_FORWARD = 0.5 * FOOT_LENGTH  # SMPL's "foot" joint: ball of the foot, half a foot ahead
TOE_BASE_H = 0.015
SPINE_FORWARD = 0.012          # spine joints slightly forward of the pelvis (lordosis)
PELVIS_REST_Y = -0.131         # SMPL template placement of the pelvis joint
PELVIS_REST_Z = 0.017


def rest_joints(height: float = DEFAULT_HEIGHT_M) -> np.ndarray:
    """Rest-pose (T-pose) joint centres (24, 3) in SMPL's canonical frame for a body of ``height`` m."""
    if not np.isfinite(height) or not 0.5 <= float(height) <= 2.6:
        raise ValueError(f"body height {height!r} m is outside 0.5-2.6 m")
    H = float(height)
    floor = PELVIS_REST_Y * H - (HIP_H + PELVIS_ABOVE_HIPS) * H  # y of the soles in the rest pose

    def up(frac_above_floor):
        return floor + frac_above_floor * H

    j = np.zeros((NUM_JOINTS, 3))
    pelvis_h = HIP_H + PELVIS_ABOVE_HIPS
    hip_x = HIP_CENTRE_FRACTION * HIP_WIDTH * H
    sh_x = (0.5 * SHOULDER_WIDTH - SHOULDER_JOINT_INSET) * H
    spine_z = PELVIS_REST_Z * H + SPINE_FORWARD * H
    put = {
        "pelvis": (0.0, up(pelvis_h), PELVIS_REST_Z * H),
        "left_hip": (hip_x, up(HIP_H), PELVIS_REST_Z * H),
        "left_knee": (KNEE_HALF_SPACING * H, up(KNEE_H), PELVIS_REST_Z * H),
        "left_ankle": (ANKLE_HALF_SPACING * H, up(ANKLE_H), PELVIS_REST_Z * H - 0.01 * H),
        "left_foot": (ANKLE_HALF_SPACING * H + 0.01 * H, up(TOE_BASE_H),
                      PELVIS_REST_Z * H - 0.01 * H + TOE_BASE_FORWARD * H),
        "spine1": (0.0, up(pelvis_h + SPINE1_ABOVE_PELVIS), spine_z - 0.012 * H),
        "spine2": (0.0, up(pelvis_h + SPINE1_ABOVE_PELVIS + SPINE2_ABOVE_SPINE1), spine_z),
        "spine3": (0.0, up(pelvis_h + SPINE1_ABOVE_PELVIS + SPINE2_ABOVE_SPINE1 + SPINE3_ABOVE_SPINE2), spine_z),
        "neck": (0.0, up(CHIN_H - NECK_BELOW_CHIN), spine_z - 0.02 * H),
        "head": (0.0, up(CHIN_H - NECK_BELOW_CHIN + HEAD_ABOVE_NECK), spine_z),
        "left_collar": (COLLAR_HALF_SPACING * H, up(SHOULDER_H - COLLAR_BELOW_SHOULDER), spine_z - 0.01 * H),
        "left_shoulder": (sh_x, up(SHOULDER_H), spine_z - 0.02 * H),
        "left_elbow": (sh_x + UPPER_ARM * H, up(SHOULDER_H), spine_z - 0.03 * H),
        "left_wrist": (sh_x + (UPPER_ARM + FOREARM) * H, up(SHOULDER_H), spine_z - 0.03 * H),
        "left_hand": (sh_x + (UPPER_ARM + FOREARM + 0.5 * HAND) * H, up(SHOULDER_H), spine_z - 0.03 * H),
    }
    for name, p in put.items():
        j[JOINT_INDEX[name]] = p
        if name.startswith("left_"):
            j[JOINT_INDEX["right_" + name[5:]]] = (-p[0], p[1], p[2])
    return j


def sole_height_rest(height: float = DEFAULT_HEIGHT_M) -> float:
    """y of the floor under the rest pose (soles), canonical frame."""
    H = float(height)
    return PELVIS_REST_Y * H - (HIP_H + PELVIS_ABOVE_HIPS) * H
