"""Unitree G1 29-DoF constants: names, actuation (BeyondMimic / mjlab) and default pose.

No logic lives here beyond arithmetic on the tables. Integer ids are resolved by name at env init.
"""

from __future__ import annotations

import math

# Joint order of the Unitree SDK (mode 15) and of MuJoCo's depth-first traversal of the model.
JOINT_NAMES: tuple[str, ...] = (
    "left_hip_pitch_joint", "left_hip_roll_joint", "left_hip_yaw_joint",
    "left_knee_joint", "left_ankle_pitch_joint", "left_ankle_roll_joint",
    "right_hip_pitch_joint", "right_hip_roll_joint", "right_hip_yaw_joint",
    "right_knee_joint", "right_ankle_pitch_joint", "right_ankle_roll_joint",
    "waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint",
    "left_shoulder_pitch_joint", "left_shoulder_roll_joint", "left_shoulder_yaw_joint",
    "left_elbow_joint", "left_wrist_roll_joint", "left_wrist_pitch_joint", "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint", "right_shoulder_roll_joint", "right_shoulder_yaw_joint",
    "right_elbow_joint", "right_wrist_roll_joint", "right_wrist_pitch_joint", "right_wrist_yaw_joint",
)
NUM_JOINTS = len(JOINT_NAMES)  # 29

# Bodies of the pmx scene in MuJoCo order (world excluded): the 30 links of the upstream G1.
BODY_NAMES: tuple[str, ...] = (
    "pelvis",
    "left_hip_pitch_link", "left_hip_roll_link", "left_hip_yaw_link", "left_knee_link",
    "left_ankle_pitch_link", "left_ankle_roll_link",
    "right_hip_pitch_link", "right_hip_roll_link", "right_hip_yaw_link", "right_knee_link",
    "right_ankle_pitch_link", "right_ankle_roll_link",
    "waist_yaw_link", "waist_roll_link", "torso_link",
    "left_shoulder_pitch_link", "left_shoulder_roll_link", "left_shoulder_yaw_link",
    "left_elbow_link", "left_wrist_roll_link", "left_wrist_pitch_link", "left_wrist_yaw_link",
    "right_shoulder_pitch_link", "right_shoulder_roll_link", "right_shoulder_yaw_link",
    "right_elbow_link", "right_wrist_roll_link", "right_wrist_pitch_link", "right_wrist_yaw_link",
)

ROOT_BODY = "pelvis"
ANCHOR_BODY = "torso_link"
# BeyondMimic's 14 tracked bodies.
TRACKED_BODIES: tuple[str, ...] = (
    "pelvis", "left_hip_roll_link", "left_knee_link", "left_ankle_roll_link",
    "right_hip_roll_link", "right_knee_link", "right_ankle_roll_link", "torso_link",
    "left_shoulder_roll_link", "left_elbow_link", "left_wrist_yaw_link",
    "right_shoulder_roll_link", "right_elbow_link", "right_wrist_yaw_link",
)
END_EFFECTORS: tuple[str, ...] = (
    "left_ankle_roll_link", "right_ankle_roll_link", "left_wrist_yaw_link", "right_wrist_yaw_link",
)
FEET: tuple[str, str] = ("left_ankle_roll_link", "right_ankle_roll_link")  # [left, right]
SOLE_SITES: tuple[str, str] = ("left_sole", "right_sole")
TOUCH_SENSORS: tuple[str, str] = ("left_foot_touch", "right_foot_touch")
IMU_SITE = "imu_in_pelvis"

# ---------------------------------------------------------------------------------------------
# Actuation (BeyondMimic / mjlab): Kp = armature w^2, Kd = 2 zeta armature w, w = 2 pi 10 Hz.
# ---------------------------------------------------------------------------------------------
NATURAL_FREQ = 2.0 * math.pi * 10.0
DAMPING_RATIO = 2.0
ACTION_SCALE_FACTOR = 0.25  # scale = 0.25 * effort / Kp

# motor: (armature kg m^2, effort limit N m, velocity limit rad/s)
MOTORS: dict[str, tuple[float, float, float]] = {
    "5020": (0.003609725, 25.0, 37.0),
    "7520_14": (0.010177520, 88.0, 32.0),
    "7520_22": (0.025101925, 139.0, 20.0),
    "4010": (0.00425, 5.0, 22.0),
    "5020x2": (2 * 0.003609725, 50.0, 37.0),  # ankles, waist roll/pitch: two 5020 in parallel
}

JOINT_MOTOR: dict[str, str] = {}
for _side in ("left", "right"):
    JOINT_MOTOR.update({
        f"{_side}_hip_pitch_joint": "7520_14", f"{_side}_hip_roll_joint": "7520_22",
        f"{_side}_hip_yaw_joint": "7520_14", f"{_side}_knee_joint": "7520_22",
        f"{_side}_ankle_pitch_joint": "5020x2", f"{_side}_ankle_roll_joint": "5020x2",
        f"{_side}_shoulder_pitch_joint": "5020", f"{_side}_shoulder_roll_joint": "5020",
        f"{_side}_shoulder_yaw_joint": "5020", f"{_side}_elbow_joint": "5020",
        f"{_side}_wrist_roll_joint": "5020", f"{_side}_wrist_pitch_joint": "4010",
        f"{_side}_wrist_yaw_joint": "4010",
    })
JOINT_MOTOR.update({"waist_yaw_joint": "7520_14", "waist_roll_joint": "5020x2",
                    "waist_pitch_joint": "5020x2"})


def armature(joint: str) -> float:
    return MOTORS[JOINT_MOTOR[joint]][0]


def effort_limit(joint: str) -> float:
    return MOTORS[JOINT_MOTOR[joint]][1]


def kp(joint: str) -> float:
    return armature(joint) * NATURAL_FREQ**2


def kd(joint: str) -> float:
    return 2.0 * DAMPING_RATIO * armature(joint) * NATURAL_FREQ


def action_scale(joint: str) -> float:
    return ACTION_SCALE_FACTOR * effort_limit(joint) / kp(joint)


# BeyondMimic's knees-bent default pose (also the PD targets at zero action).
DEFAULT_ROOT_HEIGHT = 0.76
DEFAULT_JOINT_POS: dict[str, float] = {name: 0.0 for name in JOINT_NAMES}
for _side, _sign in (("left", 1.0), ("right", -1.0)):
    DEFAULT_JOINT_POS[f"{_side}_hip_pitch_joint"] = -0.312
    DEFAULT_JOINT_POS[f"{_side}_knee_joint"] = 0.669
    DEFAULT_JOINT_POS[f"{_side}_ankle_pitch_joint"] = -0.363
    DEFAULT_JOINT_POS[f"{_side}_elbow_joint"] = 0.6
    DEFAULT_JOINT_POS[f"{_side}_shoulder_pitch_joint"] = 0.2
    DEFAULT_JOINT_POS[f"{_side}_shoulder_roll_joint"] = 0.2 * _sign

# Foot sole: contact spheres on each ankle_roll link (x forward, y left, z up in the link frame).
SOLE_Z = -0.025          # centre height of the sole spheres in the ankle_roll frame
SOLE_RADIUS = 0.01       # so the sole touches the floor at z = -0.035 in the link frame
SOLE_X = (-0.05, 0.12)   # heel, toe
SOLE_Y = (-0.025, 0.025)
# Geoms whose floor contact the undesired-contact penalty counts (BeyondMimic counts all bodies but
# ankle_roll and wrist_yaw; pmx keeps the ones that touch the floor first when the robot goes down -
# pelvis, shins (knees), torso - since every pair costs contact slots in MJX's solver).
UNDESIRED_CONTACT_GEOMS: tuple[str, ...] = (
    "pelvis_collision", "left_shin", "right_shin", "torso_collision3",
)
# One MuJoCo `contact` sensor per undesired geom (floor, that geom; data "force", reduce "mindist"):
# the normal force of each of its floor contacts, read from sensordata the same way under MJX's JAX and
# Warp implementations and C MuJoCo. Slots per sensor: the most contacts a capsule or sphere makes with
# a plane (2); unused slots read 0.
UNDESIRED_CONTACT_SENSORS: tuple[str, ...] = tuple(f"{g}_floor_contact" for g in UNDESIRED_CONTACT_GEOMS)
UNDESIRED_CONTACT_SLOTS = 2
