"""The robot's contact forces come from public sensors that MJX's JAX and Warp implementations and
C MuJoCo all fill (docs/environment.md, "Contact forces"): the feet's ``touch`` sensors (o_R) and one
``contact`` sensor per undesired-contact geom. On hand-made states (standing on the left foot, on the
right foot, on both, lying on the floor) they give the values that pmx used to read from MJX-JAX's
private ``data._impl.efc_force`` / ``data._impl.contact``, and those of C MuJoCo; under MJX-Warp too
where Warp is installed (the project's environment does not install it: that test skips there)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from pmx import rotations as R
from pmx.g1 import constants as g1
from pmx.g1 import scene as g1_scene
from pmx.sim.config import EnvConfig
from pmx.sim.quantities import SceneIndex, robot_pressure, robot_view, sim_state_from_mujoco

UNDESIRED_THRESHOLD = EnvConfig().rewards.undesired_contact_force
PRESSURE = EnvConfig().pressure
PENETRATION = 0.002   # m: the lowest touching geom of a hand-made state is this far into the floor
KNEEL_PITCH = 0.085   # rad: the knees reach the floor level with the toes (ankle pitch at its upper limit)


@pytest.fixture(scope="module")
def model():
    return g1_scene.load_model("train")


@pytest.fixture(scope="module")
def idx(model):
    return SceneIndex.from_model(model)


def _floor_distance(model, data, geoms) -> float:
    floor = model.geom("floor").id
    fromto = np.zeros(6)
    return min(mujoco.mj_geomDistance(model, data, model.geom(g).id, floor, 2.0, fromto) for g in geoms)


def _lowered(model, qpos, geoms) -> np.ndarray:
    """``qpos`` with the root moved down (or up) so the lowest of ``geoms`` is PENETRATION into the floor."""
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    out = qpos.copy()
    out[2] -= _floor_distance(model, data, geoms) + PENETRATION
    return out


def _set_joints(model, qpos, angles: dict[str, float], add: bool = False) -> np.ndarray:
    q = qpos.copy()
    for joint, value in angles.items():
        a = model.jnt_qposadr[model.joint(joint).id]
        q[a] = q[a] + value if add else value
    return q


def _sole_geoms(side: str) -> list[str]:
    return [f"{side}_sole_{p}_{q}" for p in ("heel", "toe") for q in ("l", "r")]


def hand_made_states(model) -> dict[str, np.ndarray]:
    """qpos of hand-made states, each pressed PENETRATION into the floor at its lowest named geoms:
      both    the default keyframe (knees bent, both feet flat);
      left    standing on the left foot, the right hip and knee flexed (that foot 12 cm up); right: mirrored;
      kneel   knees at 90 degrees, leaning forward by KNEEL_PITCH: the knee end of each shin and the
              toes touch;
      lying   face down, straight: the pelvis and the torso (two contacts) touch."""
    key = model.key_qpos[model.key("default").id].copy()
    states = {"both": _lowered(model, key, _sole_geoms("left") + _sole_geoms("right"))}
    for stance, swing in (("left", "right"), ("right", "left")):
        q = _set_joints(model, key, {f"{swing}_hip_pitch_joint": -0.6, f"{swing}_knee_joint": 0.9}, add=True)
        states[stance] = _lowered(model, q, _sole_geoms(stance))
    q = model.qpos0.copy()
    q = _set_joints(model, q, {f"{s}_{j}_joint": v for s in ("left", "right")
                               for j, v in (("knee", np.pi / 2), ("ankle_pitch", 0.52))})
    q[3:7] = np.asarray(R.axis_angle_to_quat(np.array([0.0, KNEEL_PITCH, 0.0])))
    states["kneel"] = _lowered(model, q, ["left_shin", "right_shin"] + _sole_geoms("left") + _sole_geoms("right"))
    q = _set_joints(model, model.qpos0.copy(), {f"{s}_hip_pitch_joint": 0.1 for s in ("left", "right")})
    q[3:7] = np.asarray(R.axis_angle_to_quat(np.array([0.0, np.pi / 2, 0.0])))
    states["lying"] = _lowered(model, q, ["torso_collision3"])
    return states


# ------------------------------------------------------------------------------ the old way
def impl_contact_normal_forces(data) -> tuple[np.ndarray, np.ndarray]:
    """What pmx read before the sensors (MJX-JAX only): the normal force of every contact slot as the
    sum of its pyramid's 4 edge forces in ``data._impl.efc_force``, and ``data._impl.contact.geom``."""
    adr = np.asarray(data._impl.contact.efc_address)
    rows = adr[:, None] + np.arange(4)[None, :]
    force = np.asarray(data._impl.efc_force)[rows].sum(axis=-1)
    return force, np.asarray(data._impl.contact.geom)


def mujoco_contact_normal_forces(model, data) -> tuple[np.ndarray, np.ndarray]:
    """The same from C MuJoCo's public contact list (mj_contactForce's normal component)."""
    f6 = np.zeros(6)
    force = np.zeros(data.ncon)
    for i in range(data.ncon):
        mujoco.mj_contactForce(model, data, i, f6)
        force[i] = f6[0]
    return force, np.asarray(data.contact.geom[:data.ncon]).reshape(-1, 2)


def old_readings(model, force, geom, threshold) -> dict[str, np.ndarray]:
    """Per-foot force (the sole spheres' contacts) and the undesired-contact force and count."""
    def on(names):
        ids = np.array([model.geom(n).id for n in names])
        return np.any(geom[:, :, None] == ids[None, None, :], axis=(1, 2))
    undesired = on(g1.UNDESIRED_CONTACT_GEOMS)
    return {"foot_force": np.array([force[on(_sole_geoms(s))].sum() for s in ("left", "right")]),
            "undesired_force": np.float64(force[undesired].sum()),
            "undesired_count": np.float64((undesired & (force > threshold)).sum())}


def view_readings(view) -> dict[str, np.ndarray]:
    return {k: np.asarray(getattr(view, k), np.float64) for k in ("foot_force", "undesired_force", "undesired_count")}


# ------------------------------------------------------------------------------ simulators
def mjx_forward(model, states: dict[str, np.ndarray], impl: str) -> dict[str, object]:
    """Unbatched ``mjx.Data`` after ``mjx.forward`` at each state (one jit for all)."""
    mx = mjx.put_model(model, impl=impl)
    template = mjx.make_data(model, impl=impl) if impl == "warp" else mjx.make_data(mx)
    forward = jax.jit(mjx.forward)
    return {name: forward(mx, template.replace(qpos=jnp.asarray(q, jnp.float32))) for name, q in states.items()}


def mujoco_forward(model, states) -> dict[str, mujoco.MjData]:
    out = {}
    for name, q in states.items():
        d = mujoco.MjData(model)
        d.qpos[:] = q
        mujoco.mj_forward(model, d)
        out[name] = d
    return out


@pytest.fixture(scope="module")
def states(model):
    return hand_made_states(model)


@pytest.fixture(scope="module")
def jax_data(model, states):
    return mjx_forward(model, states, "jax")


@pytest.fixture(scope="module")
def cpu_data(model, states):
    return mujoco_forward(model, states)


# ------------------------------------------------------------------------------ tests
EXPECTED_UNDESIRED = {"both": 0, "left": 0, "right": 0, "kneel": 2, "lying": 3}


def test_the_hand_made_states_touch_where_named(model, cpu_data):
    for name, d in cpu_data.items():
        touching = {model.geom(int(g)).name for g in d.contact.geom[:d.ncon].reshape(-1)} - {"floor"}
        left = any(n.startswith("left_sole") for n in touching)
        right = any(n.startswith("right_sole") for n in touching)
        assert (left, right) == {"both": (True, True), "left": (True, False), "right": (False, True)}.get(
            name, (left, right)), (name, touching)
        expected = {"kneel": {"left_shin", "right_shin"}, "lying": {"pelvis_collision", "torso_collision3"}}
        assert touching & set(g1.UNDESIRED_CONTACT_GEOMS) == expected.get(name, set()), (name, touching)


def test_scene_has_one_contact_sensor_per_undesired_geom(model, idx):
    floor = model.geom("floor").id
    for geom, name in zip(g1.UNDESIRED_CONTACT_GEOMS, g1.UNDESIRED_CONTACT_SENSORS):
        s = model.sensor(name)
        assert s.type[0] == mujoco.mjtSensor.mjSENS_CONTACT
        assert (s.objtype[0], s.objid[0]) == (mujoco.mjtObj.mjOBJ_GEOM, floor)
        assert (s.reftype[0], s.refid[0]) == (mujoco.mjtObj.mjOBJ_GEOM, model.geom(geom).id)
        assert s.dim[0] == 3 * g1.UNDESIRED_CONTACT_SLOTS
    assert idx.undesired_adr.shape == (len(g1.UNDESIRED_CONTACT_GEOMS) * g1.UNDESIRED_CONTACT_SLOTS,)
    # the sensors come after the touch and IMU sensors, whose addresses are unchanged
    assert list(idx.touch_adr) == [0, 1] and (idx.gyro_adr, idx.linvel_adr) == (2, 5)


def test_mjx_jax_sensors_equal_the_old_impl_reading(model, idx, jax_data):
    for name, d in jax_data.items():
        new = view_readings(robot_view(d, idx, UNDESIRED_THRESHOLD))
        old = old_readings(model, *impl_contact_normal_forces(d), UNDESIRED_THRESHOLD)
        np.testing.assert_allclose(new["undesired_force"], old["undesired_force"], rtol=1e-6, atol=1e-4,
                                   err_msg=name)
        assert new["undesired_count"] == old["undesired_count"] == EXPECTED_UNDESIRED[name], name
        # the touch sensors (the feet's loads: o_R) read the sole contacts' normal forces
        np.testing.assert_allclose(new["foot_force"], old["foot_force"], rtol=1e-5, atol=1e-3, err_msg=name)


def test_o_r_on_one_foot_and_on_both(idx, jax_data, cpu_data, model):
    for views in ({n: robot_view(d, idx, UNDESIRED_THRESHOLD) for n, d in jax_data.items()},
                  {n: robot_view(sim_state_from_mujoco(model, d), idx, UNDESIRED_THRESHOLD)
                   for n, d in cpu_data.items()}):
        o = {n: float(robot_pressure(views[n].foot_force, PRESSURE.contact_force, PRESSURE.k)[0])
             for n in ("left", "right", "both")}
        assert o["left"] == pytest.approx(0.0, abs=1e-6)
        assert o["right"] == pytest.approx(1.0, abs=1e-6)
        assert o["both"] == pytest.approx(0.5, abs=0.01)


def test_cpu_mujoco_sensors_equal_its_contact_list_and_mjx(model, idx, cpu_data, jax_data):
    for name, d in cpu_data.items():
        new = view_readings(robot_view(sim_state_from_mujoco(model, d), idx, UNDESIRED_THRESHOLD))
        old = old_readings(model, *mujoco_contact_normal_forces(model, d), UNDESIRED_THRESHOLD)
        for k in new:
            np.testing.assert_allclose(new[k], old[k], rtol=1e-9, atol=1e-9, err_msg=f"{name} {k}")
        mjx_new = view_readings(robot_view(jax_data[name], idx, UNDESIRED_THRESHOLD))
        for k in new:   # float32 MJX against float64 MuJoCo, the same solver settings
            np.testing.assert_allclose(mjx_new[k], new[k], rtol=CROSS_RTOL, atol=CROSS_ATOL, err_msg=f"{name} {k}")


CROSS_RTOL, CROSS_ATOL = 1e-3, 0.05   # N


@pytest.mark.slow
@pytest.mark.warp
def test_mjx_warp_reads_the_same_forces(model, idx, states, jax_data):
    pytest.importorskip("warp", reason="MJX-Warp needs warp-lang==1.18.0 (pmx's warp extra: make test-warp)")
    warp_data = mjx_forward(model, states, "warp")
    for name, d in warp_data.items():
        new = view_readings(robot_view(d, idx, UNDESIRED_THRESHOLD))
        ref = view_readings(robot_view(jax_data[name], idx, UNDESIRED_THRESHOLD))
        for k in new:
            np.testing.assert_allclose(new[k], ref[k], rtol=CROSS_RTOL, atol=CROSS_ATOL, err_msg=f"{name} {k}")
