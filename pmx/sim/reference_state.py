"""The start of an episode from the reference (reference-state initialisation), shared by the MJX
training env (``pmx.sim.tracking_env``) and the CPU evaluation (``pmx.eval.rollout``): which
motions can be tracked at a control rate, the soft joint range, and the noisy initial state at a
reference frame. Pure functions over jax arrays (``jit``-able), no simulator.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from pmx import rotations as R
from pmx.g1 import constants as g1
from pmx.motion.format import check_control_rate_motion
from pmx.sim.commands import Frame
from pmx.sim.config import ResetConfig


def check_motion(motion, ctrl_dt: float) -> None:
    """A ``MotionFileError`` (a ``ValueError``) naming the motion's file unless ``motion`` (a
    ``pmx.motion.Motion``) is a G1 motion at the control rate with at least two frames
    (``pmx.motion.format.check_control_rate_motion``, the one definition)."""
    check_control_rate_motion(motion, ctrl_dt)


def soft_joint_range(jnt_range: np.ndarray, factor: float) -> jax.Array:
    """(J, 2) joint ranges shrunk about their middle to ``factor`` of their width."""
    lo, hi = jnt_range[:, 0], jnt_range[:, 1]
    mid, half = (lo + hi) / 2, (hi - lo) / 2 * factor
    return jnp.asarray(np.stack([mid - half, mid + half], -1), jnp.float32)


def reset_keys(rng: jax.Array) -> jax.Array:
    """The five keys of a reset: start frame, root position, rotation, velocities, joints."""
    return jax.random.split(rng, 5)


def reference_state(frame: Frame, rng: jax.Array, cfg: ResetConfig, jnt_soft_range: jax.Array):
    """``(qpos, qvel)`` of the G1 at reference ``frame`` with BeyondMimic's uniform reset noise
    (root position, roll / pitch / yaw, root velocities, joint angles clipped to the soft range).
    ``rng`` is split in five; the first key is left to the start frame's draw (``reset_keys``)."""
    _, k_pos, k_rot, k_vel, k_joint = reset_keys(rng)
    u = lambda k, half: jax.random.uniform(k, (len(half),), minval=-jnp.asarray(half), maxval=jnp.asarray(half))  # noqa: E731
    c = cfg
    pos = frame.root_pos_w + u(k_pos, [c.pos_xy, c.pos_xy, c.pos_z])
    rpy = u(k_rot, [c.roll_pitch, c.roll_pitch, c.yaw])
    ex = jnp.eye(3)
    dq = R.quat_mul(R.axis_angle_to_quat(ex[2] * rpy[2]),
                    R.quat_mul(R.axis_angle_to_quat(ex[1] * rpy[1]), R.axis_angle_to_quat(ex[0] * rpy[0])))
    quat = R.quat_normalize(R.quat_mul(dq, frame.root_quat_w))
    kv1, kv2 = jax.random.split(k_vel)
    lin = frame.root_lin_vel_w + u(kv1, [c.lin_vel_xy, c.lin_vel_xy, c.lin_vel_z])
    ang_w = frame.root_ang_vel_w + u(kv2, [c.ang_vel_roll_pitch, c.ang_vel_roll_pitch, c.ang_vel_yaw])
    joint = frame.joint_pos + u(k_joint, [c.joint_pos] * g1.NUM_JOINTS)
    joint = jnp.clip(joint, jnt_soft_range[:, 0], jnt_soft_range[:, 1])
    qpos = jnp.concatenate([pos, quat, joint])
    qvel = jnp.concatenate([lin, R.quat_rotate_inv(quat, ang_w), frame.joint_vel])
    return qpos, qvel
