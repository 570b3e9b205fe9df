"""Quantities shared by rewards, observations and terminations, computed once per control step.

``RobotView`` reads an ``mjx.Data`` (unbatched) through ids resolved by name at env init (see
``SceneIndex``); ``relative_reference`` re-anchors the reference bodies to the robot anchor's xy and
yaw (keeping the reference height), as BeyondMimic's body-relative terms do.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from pmx import rotations as R
from pmx.pressure import pressure_offset
from pmx.sim import g1_constants as g1
from pmx.sim.commands import Frame


@dataclasses.dataclass(frozen=True)
class SceneIndex:
    """Integer ids of the G1 scene, resolved by name once (static numpy arrays)."""
    anchor: int                      # body index into BODY_NAMES order (0-based, world excluded)
    tracked: np.ndarray              # (14,) tracked body indices
    end_effectors: np.ndarray        # (4,)
    feet: np.ndarray                 # (2,)
    touch_adr: np.ndarray            # (2,) sensordata addresses [left, right]
    gyro_adr: int
    linvel_adr: int
    jnt_range: np.ndarray            # (29, 2)
    undesired_geoms: np.ndarray      # geom ids whose floor contact is penalised
    floor_geom: int
    contact_efc_adr: np.ndarray      # (ncon,) first efc row of each contact slot
    contact_efc_dim: int             # rows per contact (pyramidal, condim 3: 4)

    @classmethod
    def from_model(cls, model: mujoco.MjModel, efc_address: np.ndarray) -> "SceneIndex":
        bodies = [model.body(i).name for i in range(1, model.nbody)]
        if tuple(bodies) != g1.BODY_NAMES:
            raise ValueError(f"scene bodies {bodies} differ from g1_constants.BODY_NAMES")
        b = {n: i for i, n in enumerate(bodies)}
        joints = [model.joint(model.actuator_trnid[i, 0]).name for i in range(model.nu)]
        if tuple(joints) != g1.JOINT_NAMES:
            raise ValueError(f"actuated joints {joints} differ from g1_constants.JOINT_NAMES")
        jnt_ids = [model.joint(n).id for n in g1.JOINT_NAMES]
        return cls(
            anchor=b[g1.ANCHOR_BODY],
            tracked=np.array([b[n] for n in g1.TRACKED_BODIES]),
            end_effectors=np.array([b[n] for n in g1.END_EFFECTORS]),
            feet=np.array([b[n] for n in g1.FEET]),
            touch_adr=np.array([model.sensor(n).adr[0] for n in g1.TOUCH_SENSORS]),
            gyro_adr=int(model.sensor("imu_gyro").adr[0]),
            linvel_adr=int(model.sensor("imu_linvel").adr[0]),
            jnt_range=np.array([model.jnt_range[j] for j in jnt_ids]),
            undesired_geoms=np.array([model.geom(n).id for n in g1.UNDESIRED_CONTACT_GEOMS
                                      if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) >= 0]),
            floor_geom=model.geom("floor").id,
            contact_efc_adr=np.asarray(efc_address, np.int32),
            contact_efc_dim=4,
        )


@struct.dataclass
class RobotView:
    """The robot's state in the quantities the task uses (world frame unless named ``_b``)."""
    body_pos_w: jax.Array       # (B, 3)
    body_quat_w: jax.Array      # (B, 4)
    body_lin_vel_w: jax.Array   # (B, 3)
    body_ang_vel_w: jax.Array   # (B, 3)
    joint_pos: jax.Array        # (29,)
    joint_vel: jax.Array        # (29,)
    base_lin_vel_b: jax.Array   # (3,) IMU velocimeter
    base_ang_vel_b: jax.Array   # (3,) IMU gyro
    foot_force: jax.Array       # (2,) touch sensors [left, right], N
    undesired_force: jax.Array  # () total normal force of undesired floor contacts, N
    undesired_count: jax.Array  # () number of undesired contacts above the force threshold


def contact_normal_forces(data, idx: SceneIndex) -> tuple[jax.Array, jax.Array]:
    """Normal force of every contact slot (pyramidal cone: sum of its edge forces) and the slot's
    geom pair. Slots that are not touching carry zero force."""
    efc_force = data._impl.efc_force
    rows = idx.contact_efc_adr[:, None] + np.arange(idx.contact_efc_dim)[None, :]
    force = jnp.sum(efc_force[rows], axis=-1)
    return force, data._impl.contact.geom


def robot_view(data, idx: SceneIndex, undesired_threshold: float) -> RobotView:
    xpos = data.xpos[1:]
    xquat = data.xquat[1:]
    cvel = data.cvel[1:]
    ang = cvel[:, :3]
    # cvel is the spatial velocity about the root subtree's centre of mass, world orientation.
    lin = cvel[:, 3:] + jnp.cross(ang, xpos - data.subtree_com[1][None, :])
    force, geoms = contact_normal_forces(data, idx)
    if idx.undesired_geoms.size:
        undesired = jnp.any(geoms[:, :, None] == jnp.asarray(idx.undesired_geoms)[None, None, :], axis=(1, 2))
        undesired_force = jnp.sum(jnp.where(undesired, force, 0.0))
        undesired_count = jnp.sum(undesired & (force > undesired_threshold))
    else:
        undesired_force = jnp.zeros(())
        undesired_count = jnp.zeros((), jnp.int32)
    s = data.sensordata
    return RobotView(
        body_pos_w=xpos, body_quat_w=xquat, body_lin_vel_w=lin, body_ang_vel_w=ang,
        joint_pos=data.qpos[7:], joint_vel=data.qvel[6:],
        base_lin_vel_b=s[idx.linvel_adr:idx.linvel_adr + 3],
        base_ang_vel_b=s[idx.gyro_adr:idx.gyro_adr + 3],
        foot_force=s[idx.touch_adr],
        undesired_force=undesired_force, undesired_count=undesired_count.astype(jnp.float32),
    )


@struct.dataclass
class Relative:
    """Reference bodies re-anchored to the robot anchor (xy and yaw of the robot, z of the reference)."""
    body_pos_w: jax.Array
    body_quat_w: jax.Array


def relative_reference(robot: RobotView, ref: Frame, anchor: int) -> Relative:
    ref_anchor_pos = ref.body_pos_w[anchor]
    ref_anchor_quat = ref.body_quat_w[anchor]
    delta_pos = robot.body_pos_w[anchor].at[2].set(ref_anchor_pos[2])
    delta_quat = R.yaw_quat(R.quat_mul(robot.body_quat_w[anchor], R.quat_conj(ref_anchor_quat)))
    quat = R.quat_mul(jnp.broadcast_to(delta_quat, ref.body_quat_w.shape), ref.body_quat_w)
    pos = delta_pos + R.quat_rotate(jnp.broadcast_to(delta_quat, ref.body_pos_w.shape[:-1] + (4,)),
                                    ref.body_pos_w - ref_anchor_pos)
    return Relative(body_pos_w=pos, body_quat_w=quat)


def robot_pressure(foot_force: jax.Array, contact_force: float, k: float) -> tuple[jax.Array, jax.Array]:
    """The robot's pressure offset o_R and contact states [left, right] from the feet's touch forces.
    Loads at or below the contact threshold count as zero (the same deadband as the contact states)."""
    contact = foot_force > contact_force
    phi = jnp.where(contact, foot_force, 0.0)
    return pressure_offset(phi[0], phi[1], k=k), contact
