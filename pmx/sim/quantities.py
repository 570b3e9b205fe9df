"""Quantities shared by rewards, observations and terminations, computed once per control step.

``robot_view`` reads the simulator state through ids resolved by name once (``SceneIndex``). The
state is a ``SimState``: the few arrays of an ``mjx.Data`` (unbatched; the training env) or of a
``mujoco.MjData`` (the CPU evaluation) that the task reads, so both simulators give the robot the
same view by the same function (numpy in, numpy out; jax in, jax out). Every array is a public field
that MJX's JAX and Warp implementations and C MuJoCo all fill: contact forces come from the scene's
sensors (the feet's ``touch`` sensors, one ``contact`` sensor per undesired-contact geom) in
``sensordata``, never from an implementation's private contact or constraint arrays. ``relative_reference``
re-anchors the reference bodies to the robot anchor's xy and yaw (keeping the reference height), as
BeyondMimic's body-relative terms do.
"""

from __future__ import annotations

import dataclasses

import jax
import mujoco
import numpy as np
from flax import struct

from pmx import rotations as R
from pmx.pressure import pressure_offset
from pmx.g1 import constants as g1
from pmx.sim.commands import Frame
from pmx.xp import xp_of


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
    undesired_adr: np.ndarray        # sensordata address of the normal force of each contact slot of
                                     # the undesired-contact sensors (empty: scene without them)
    floor_geom: int

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> "SceneIndex":
        """Ids of ``model`` (the same for MJX's JAX and Warp implementations and C MuJoCo)."""
        bodies = [model.body(i).name for i in range(1, model.nbody)]
        if tuple(bodies) != g1.BODY_NAMES:
            raise ValueError(f"scene bodies {bodies} differ from pmx.g1.constants.BODY_NAMES")
        b = {n: i for i, n in enumerate(bodies)}
        joints = [model.joint(model.actuator_trnid[i, 0]).name for i in range(model.nu)]
        if tuple(joints) != g1.JOINT_NAMES:
            raise ValueError(f"actuated joints {joints} differ from pmx.g1.constants.JOINT_NAMES")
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
            undesired_adr=undesired_force_addresses(model),
            floor_geom=model.geom("floor").id,
        )


def undesired_force_addresses(model: mujoco.MjModel) -> np.ndarray:
    """sensordata addresses of the normal force of every slot of the scene's undesired-contact
    sensors (``contact`` sensors with data "force": 3 values per slot in the contact frame, the
    normal first). Empty when the scene has none (``SceneConfig(undesired_contacts=False)``)."""
    adr = []
    for name in g1.UNDESIRED_CONTACT_SENSORS:
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name) < 0:
            continue
        sensor = model.sensor(name)
        if sensor.type[0] != mujoco.mjtSensor.mjSENS_CONTACT or model.sensor_intprm[sensor.id, 0] != 1 << 1:
            raise ValueError(f"sensor {name!r} is not a contact sensor of data 'force' alone")
        adr.extend(int(sensor.adr[0]) + 3 * k for k in range(int(sensor.dim[0]) // 3))
    return np.asarray(adr, np.int64)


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
    undesired_force: jax.Array  # () total normal force of undesired floor contacts (contact sensors), N
    undesired_count: jax.Array  # () number of undesired contacts above the force threshold


@struct.dataclass
class SimState:
    """The simulator arrays ``robot_view`` reads, from an ``mjx.Data`` or a ``mujoco.MjData``
    (MuJoCo's names and meanings; bodies include the world body 0)."""
    qpos: jax.Array            # (nq,)
    qvel: jax.Array            # (nv,)
    xpos: jax.Array            # (nbody, 3)
    xquat: jax.Array           # (nbody, 4)
    cvel: jax.Array            # (nbody, 6) [angular, linear] about the root subtree's CoM, world axes
    root_com: jax.Array        # (3,) subtree_com of body 1 (the root)
    sensordata: jax.Array      # (nsensordata,) incl. the touch and undesired-contact sensors


def sim_state_from_mjx(data, idx: SceneIndex) -> SimState:
    """The arrays of an unbatched ``mjx.Data`` of either implementation (jax arrays; no copies under
    jit). ``idx`` is unused (kept for the callers' signature)."""
    del idx
    return SimState(qpos=data.qpos, qvel=data.qvel, xpos=data.xpos, xquat=data.xquat, cvel=data.cvel,
                    root_com=data.subtree_com[1], sensordata=data.sensordata)


def sim_state_from_mujoco(model: mujoco.MjModel, data: mujoco.MjData) -> SimState:
    """The arrays of C MuJoCo data, copied (float64 numpy)."""
    del model
    return SimState(qpos=data.qpos.copy(), qvel=data.qvel.copy(), xpos=data.xpos.copy(),
                    xquat=data.xquat.copy(), cvel=data.cvel.copy(), root_com=data.subtree_com[1].copy(),
                    sensordata=data.sensordata.copy())


def robot_view(state, idx: SceneIndex, undesired_threshold: float) -> RobotView:
    """The robot's view of a ``SimState`` (or of an unbatched ``mjx.Data``, converted here). Base
    velocities are the pelvis IMU's gyro and velocimeter readings (site frame), as on the robot."""
    if not isinstance(state, SimState):
        state = sim_state_from_mjx(state, idx)
    xp = xp_of(state.qpos)
    xpos = state.xpos[1:]
    cvel = state.cvel[1:]
    ang = cvel[:, :3]
    # cvel is the spatial velocity about the root subtree's centre of mass, world orientation.
    lin = cvel[:, 3:] + xp.cross(ang, xpos - state.root_com[None, :])
    s = state.sensordata
    if idx.undesired_adr.size:
        # normal force of each undesired contact (0 in a slot without one); abs: the normal is >= 0,
        # its sign would only follow a sensor's geom order
        normal = xp.abs(s[idx.undesired_adr])
        undesired_force = xp.sum(normal)
        undesired_count = xp.sum(normal > undesired_threshold)
    else:
        undesired_force = xp.zeros(())
        undesired_count = xp.zeros((), xp.int32)
    return RobotView(
        body_pos_w=xpos, body_quat_w=state.xquat[1:], body_lin_vel_w=lin, body_ang_vel_w=ang,
        joint_pos=state.qpos[7:], joint_vel=state.qvel[6:],
        base_lin_vel_b=s[idx.linvel_adr:idx.linvel_adr + 3],
        base_ang_vel_b=s[idx.gyro_adr:idx.gyro_adr + 3],
        foot_force=s[idx.touch_adr],
        undesired_force=undesired_force, undesired_count=xp.asarray(undesired_count).astype(xp.float32),
    )


@struct.dataclass
class Relative:
    """Reference bodies re-anchored to the robot anchor (xy and yaw of the robot, z of the reference)."""
    body_pos_w: jax.Array
    body_quat_w: jax.Array


def relative_reference(robot: RobotView, ref: Frame, anchor: int) -> Relative:
    xp = xp_of(robot.body_pos_w, ref.body_pos_w)
    ref_anchor_pos = ref.body_pos_w[anchor]
    ref_anchor_quat = ref.body_quat_w[anchor]
    delta_pos = xp.concatenate([robot.body_pos_w[anchor, :2], ref_anchor_pos[2:]])
    delta_quat = R.yaw_quat(R.quat_mul(robot.body_quat_w[anchor], R.quat_conj(ref_anchor_quat)))
    quat = R.quat_mul(xp.broadcast_to(delta_quat, ref.body_quat_w.shape), ref.body_quat_w)
    pos = delta_pos + R.quat_rotate(xp.broadcast_to(delta_quat, ref.body_pos_w.shape[:-1] + (4,)),
                                    ref.body_pos_w - ref_anchor_pos)
    return Relative(body_pos_w=pos, body_quat_w=quat)


def robot_pressure(foot_force: jax.Array, contact_force: float, k: float) -> tuple[jax.Array, jax.Array]:
    """The robot's pressure offset o_R and contact states [left, right] from the feet's touch forces.
    Loads at or below the contact threshold count as zero (the same deadband as the contact states)."""
    xp = xp_of(foot_force)
    contact = foot_force > contact_force
    phi = xp.where(contact, foot_force, 0.0)
    return pressure_offset(phi[0], phi[1], k=k), contact
