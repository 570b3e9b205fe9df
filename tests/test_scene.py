"""The built G1 scene against pmx.g1.constants and REFERENCE.md section 4, and standing in MuJoCo and MJX.

Standing. With BeyondMimic's gains a pure PD at the default pose is not statically stable: each
ankle pitch has Kp = 28.5 N m/rad, so the two feet resist tipping with 2 Kp ~ 57 N m/rad while
gravity pushes with m g h ~ 33.3 kg * 9.81 * 0.63 m ~ 207 N m/rad (an inverted pendulum); the robot
tips forward after about a second without a policy. The standing tests therefore add a minimal
balance feedback on top of the PD default pose, applied every control step (50 Hz, 4 substeps of
5 ms): both ankle-pitch targets are

    default + BALANCE_GAIN * (x_com - x_midfeet - BALANCE_OFFSET)

with x_com the x of the pelvis subtree's centre of mass (``subtree_com[pelvis]``) and x_midfeet the
mean x of the two ankle_roll bodies. The pure-PD behaviour is documented by its own test.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from pmx.g1 import constants as g1
from pmx.g1 import scene as g1_scene

GRAVITY = 9.81
CONTROL_DT = 0.02
SUBSTEPS = 4
BALANCE_GAIN = 10.0      # rad of ankle pitch per metre of CoM lead
BALANCE_OFFSET = 0.03    # m: the CoM is held this far ahead of the mid-foot point
ANKLE_PITCH = ("left_ankle_pitch_joint", "right_ankle_pitch_joint")
SOLE_GEOMS = {side: [f"{side}_sole_{p}_{s}" for p in ("heel", "toe") for s in ("r", "l")]
              for side in ("left", "right")}


def _load(variant):
    return g1_scene.load_model(variant)   # `make setup` fetches the description: missing is a failure


@pytest.fixture(scope="module")
def model():
    return _load("train")


def _keyframe_data(model):
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("default").id)
    mujoco.mj_forward(model, data)
    return data


# The scene reaches MuJoCo through MjSpec.to_xml, which writes numbers with 6 significant digits, so
# values read back from the compiled model carry a relative rounding error of up to 5e-6
# (e.g. Kp 40.179238 is stored as 40.1792, the keyframe root height 0.7569984 as 0.756998).
XML_RTOL = 1e-5


def _total_mass(model):
    return float(model.body_subtreemass[0])


# ------------------------------------------------------------------------------------------------
# Constants vs the compiled model
# ------------------------------------------------------------------------------------------------

def test_joint_and_actuator_order(model):
    assert g1.NUM_JOINTS == 29
    assert model.nu == 29
    assert [model.actuator(i).name for i in range(model.nu)] == list(g1.JOINT_NAMES)
    # Joint 0 is the floating base; the hinges follow in the SDK order.
    assert model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert [model.joint(i).name for i in range(1, model.njnt)] == list(g1.JOINT_NAMES)
    for i, name in enumerate(g1.JOINT_NAMES):
        assert model.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_JOINT
        assert model.actuator_trnid[i, 0] == model.joint(name).id


def test_actuators_are_bm_position_servos(model):
    for i, name in enumerate(g1.JOINT_NAMES):
        kp, kd, effort = g1.kp(name), g1.kd(name), g1.effort_limit(name)
        assert model.actuator_dyntype[i] == mujoco.mjtDyn.mjDYN_NONE, name
        assert model.actuator_gaintype[i] == mujoco.mjtGain.mjGAIN_FIXED, name
        assert model.actuator_biastype[i] == mujoco.mjtBias.mjBIAS_AFFINE, name
        # force = kp * ctrl - kp * q - kd * qdot
        np.testing.assert_allclose(model.actuator_gainprm[i, :3], [kp, 0, 0], rtol=XML_RTOL, err_msg=name)
        np.testing.assert_allclose(model.actuator_biasprm[i, :3], [0, -kp, -kd], rtol=XML_RTOL, err_msg=name)
        assert model.actuator_forcelimited[i], name
        np.testing.assert_allclose(model.actuator_forcerange[i], [-effort, effort], err_msg=name)
        assert not model.actuator_ctrllimited[i], name
        jid = model.joint(name).id
        dof = model.jnt_dofadr[jid]
        assert model.dof_armature[dof] == pytest.approx(g1.armature(name), rel=XML_RTOL), name
        assert model.dof_frictionloss[dof] == 0.0, name


# Hand-computed from REFERENCE.md section 4: w = 2 pi 10 = 62.831853 rad/s, w^2 = 3947.8418,
# Kp = armature w^2, Kd = 2 * 2 * armature * w, scale = 0.25 * effort / Kp.
HAND = {
    # joint                      motor      armature     effort  Kp        Kd       scale
    "left_hip_pitch_joint":     ("7520_14", 0.01017752, 88.0, 40.1792, 2.55789, 0.54755),
    "right_knee_joint":         ("7520_22", 0.025101925, 139.0, 99.0984, 6.30880, 0.35066),
    "left_shoulder_pitch_joint": ("5020", 0.003609725, 25.0, 14.2506, 0.90722, 0.43858),
    "right_wrist_pitch_joint":  ("4010", 0.00425, 5.0, 16.7783, 1.06814, 0.07450),
    "left_ankle_pitch_joint":   ("5020x2", 0.00721945, 50.0, 28.5012, 1.81445, 0.43858),
}


@pytest.mark.parametrize("joint", list(HAND))
def test_gains_match_reference_closed_forms(model, joint):
    motor, arm, effort, kp, kd, scale = HAND[joint]
    assert g1.JOINT_MOTOR[joint] == motor
    w = 2.0 * math.pi * 10.0
    assert g1.armature(joint) == pytest.approx(arm, rel=1e-12)
    assert g1.effort_limit(joint) == effort
    assert g1.kp(joint) == pytest.approx(arm * w * w, rel=1e-12)
    assert g1.kd(joint) == pytest.approx(2.0 * 2.0 * arm * w, rel=1e-12)
    assert g1.action_scale(joint) == pytest.approx(0.25 * effort / (arm * w * w), rel=1e-12)
    # The rounded hand values.
    assert g1.kp(joint) == pytest.approx(kp, abs=1e-4)
    assert g1.kd(joint) == pytest.approx(kd, abs=1e-5)
    assert g1.action_scale(joint) == pytest.approx(scale, abs=1e-5)
    i = model.actuator(joint).id
    assert model.actuator_gainprm[i, 0] == pytest.approx(kp, rel=XML_RTOL)
    assert model.actuator_biasprm[i, 2] == pytest.approx(-kd, rel=XML_RTOL)
    assert model.dof_armature[model.jnt_dofadr[model.joint(joint).id]] == pytest.approx(arm, rel=XML_RTOL)


def test_body_names(model):
    assert model.nbody == len(g1.BODY_NAMES) + 1
    assert model.body(0).name == "world"
    assert [model.body(i).name for i in range(1, model.nbody)] == list(g1.BODY_NAMES)
    for name in (g1.ROOT_BODY, g1.ANCHOR_BODY, *g1.TRACKED_BODIES, *g1.END_EFFECTORS, *g1.FEET):
        assert name in g1.BODY_NAMES
    assert model.site(g1.IMU_SITE).bodyid == model.body("pelvis").id
    for geom in g1.UNDESIRED_CONTACT_GEOMS:
        model.geom(geom)  # raises KeyError if absent


def test_touch_sensors_and_sole_sites_on_feet(model):
    for side, foot, site_name, sensor_name in zip(("left", "right"), g1.FEET, g1.SOLE_SITES, g1.TOUCH_SENSORS):
        sensor = model.sensor(sensor_name)
        assert sensor.type == mujoco.mjtSensor.mjSENS_TOUCH
        assert sensor.objtype == mujoco.mjtObj.mjOBJ_SITE
        site = model.site(site_name)
        assert sensor.objid == site.id
        assert site.bodyid == model.body(foot).id
        assert model.site_type[site.id] == mujoco.mjtGeom.mjGEOM_BOX
        half = model.site_size[site.id]
        # Each of the 4 sole spheres sits on the foot, fully inside the touch site's box.
        spheres = SOLE_GEOMS[side]
        for g in spheres:
            gid = model.geom(g).id
            assert model.geom_bodyid[gid] == model.body(foot).id
            assert model.geom_type[gid] == mujoco.mjtGeom.mjGEOM_SPHERE
            assert model.geom_size[gid, 0] == pytest.approx(g1.SOLE_RADIUS)
            assert np.all(np.abs(model.geom_pos[gid] - model.site_pos[site.id]) + g1.SOLE_RADIUS <= half + 1e-12)
        # Each sphere has a contact pair with the floor.
        floor = model.geom("floor").id
        paired = {frozenset((model.pair_geom1[p], model.pair_geom2[p])) for p in range(model.npair)}
        for g in spheres:
            assert frozenset((model.geom(g).id, floor)) in paired


def test_train_has_no_meshes_render_has(model):
    assert model.nmesh == 0
    assert not np.any(model.geom_type == mujoco.mjtGeom.mjGEOM_MESH)
    render = _load("render")
    assert render.nmesh > 0
    assert np.any(render.geom_type == mujoco.mjtGeom.mjGEOM_MESH)
    # Same physics: bodies, masses, joints, actuators, contact pairs.
    assert [render.body(i).name for i in range(render.nbody)] == [model.body(i).name for i in range(model.nbody)]
    np.testing.assert_allclose(render.body_mass, model.body_mass)
    assert (render.njnt, render.nu, render.npair) == (model.njnt, model.nu, model.npair)
    np.testing.assert_allclose(render.actuator_gainprm, model.actuator_gainprm)
    # Meshes are visual only: no mesh geom collides.
    mesh = render.geom_type == mujoco.mjtGeom.mjGEOM_MESH
    assert np.all(render.geom_contype[mesh] == 0) and np.all(render.geom_conaffinity[mesh] == 0)
    rd = mujoco.MjData(render)
    mujoco.mj_resetDataKeyframe(render, rd, render.key("default").id)
    mujoco.mj_step(render, rd)
    assert np.all(np.isfinite(rd.qpos))


def test_default_keyframe(model):
    key = model.key("default")
    default = np.array([g1.DEFAULT_JOINT_POS[j] for j in g1.JOINT_NAMES])
    np.testing.assert_allclose(key.ctrl, default, atol=0)
    qadr = [model.jnt_qposadr[model.joint(j).id] for j in g1.JOINT_NAMES]
    np.testing.assert_allclose(key.qpos[qadr], default, atol=0)
    np.testing.assert_allclose(key.qpos[3:7], [1, 0, 0, 0], atol=0)
    data = _keyframe_data(model)
    gaps = {g: data.geom_xpos[model.geom(g).id][2] - g1.SOLE_RADIUS
            for side in SOLE_GEOMS for g in SOLE_GEOMS[side]}
    # Exactly on the floor up to the XML rounding of the root height (6 digits: < 1e-6 m).
    assert min(gaps.values()) == pytest.approx(0.0, abs=1e-6)
    # Feet are level at the default pose: every sole sphere within 5 mm of the floor.
    assert max(gaps.values()) < 5e-3
    assert 0.70 < key.qpos[2] < 0.80


def test_options(model):
    assert model.opt.timestep == pytest.approx(0.005)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert model.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON
    assert CONTROL_DT == pytest.approx(SUBSTEPS * model.opt.timestep)


# ------------------------------------------------------------------------------------------------
# Standing
# ------------------------------------------------------------------------------------------------

class _Ids:
    def __init__(self, model):
        self.ankle = np.array([model.actuator(n).id for n in ANKLE_PITCH])
        self.feet = np.array([model.body(n).id for n in g1.FEET])
        self.pelvis = model.body(g1.ROOT_BODY).id
        self.touch = np.array([model.sensor_adr[model.sensor(n).id] for n in g1.TOUCH_SENSORS])


def stand_cpu(model, steps, balance=True):
    """Run ``steps`` control steps from the keyframe; returns pelvis heights (steps,) and the two
    touch readings (steps, 2) after each control step."""
    ids = _Ids(model)
    data = _keyframe_data(model)
    ctrl0 = model.key("default").ctrl.copy()
    heights, touch = [], []
    for _ in range(steps):
        ctrl = ctrl0.copy()
        if balance:
            lead = data.subtree_com[ids.pelvis][0] - data.xpos[ids.feet, 0].mean() - BALANCE_OFFSET
            ctrl[ids.ankle] += BALANCE_GAIN * lead
        data.ctrl[:] = ctrl
        for _ in range(SUBSTEPS):
            mujoco.mj_step(model, data)
        heights.append(data.qpos[2])
        touch.append(data.sensordata[ids.touch].copy())
    return np.array(heights), np.array(touch)


def _check_standing(model, heights, touch, settle_steps, label):
    z0 = model.key("default").qpos[2]
    mg = _total_mass(model) * GRAVITY
    drift = np.max(np.abs(heights - z0))
    late = touch[settle_steps:]
    total = late.sum(axis=1).mean()
    share = late.mean(axis=0) / total
    print(f"\n{label}: max |pelvis z - z0| = {drift * 100:.2f} cm, final {(heights[-1] - z0) * 100:+.2f} cm; "
          f"touch sum / m g = {total / mg:.4f} (m g = {mg:.1f} N); left/right share {share[0]:.3f}/{share[1]:.3f}")
    assert np.all(np.isfinite(heights)) and np.all(np.isfinite(touch))
    assert drift < 0.03
    assert total == pytest.approx(mg, rel=0.03)
    assert np.all((share > 0.35) & (share < 0.65))


def test_pure_pd_is_an_inverted_pendulum(model):
    data = _keyframe_data(model)
    ids = _Ids(model)
    h = data.subtree_com[ids.pelvis][2] - data.xpos[ids.feet, 2].mean()
    stiffness = sum(g1.kp(j) for j in ANKLE_PITCH)
    print(f"\nankle stiffness 2 Kp = {stiffness:.1f} N m/rad < m g h = {_total_mass(model) * GRAVITY * h:.1f} N m/rad")
    assert stiffness < _total_mass(model) * GRAVITY * h


def test_pure_pd_holds_briefly_then_falls(model):
    heights, _ = stand_cpu(model, steps=100, balance=False)   # 2 s
    z0 = model.key("default").qpos[2]
    print(f"\npure PD: max |dz| over 0.4 s = {np.max(np.abs(heights[:20] - z0)) * 100:.2f} cm; "
          f"dz at 1 s = {(heights[49] - z0) * 100:+.1f} cm, at 2 s = {(heights[-1] - z0) * 100:+.1f} cm")
    assert np.all(np.abs(heights[:20] - z0) < 0.03)           # holds for 0.4 s
    assert heights[-1] < z0 - 0.2                              # then tips over: pelvis far lower at 2 s


def test_standing_cpu_with_balance_feedback(model):
    heights, touch = stand_cpu(model, steps=150)               # 3 s
    _check_standing(model, heights, touch, settle_steps=50, label="CPU MuJoCo 3 s")


@pytest.mark.slow
def test_standing_mjx_matches_cpu(model):
    """MJX standing over 2 s (100 control steps) under one jitted scan; compared with CPU MuJoCo."""
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    steps = 100
    ids = _Ids(model)
    data = _keyframe_data(model)
    mx = mjx.put_model(model)
    dx = mjx.put_data(model, data)
    ctrl0 = jnp.asarray(model.key("default").ctrl)
    ankle, feet, touch_adr = jnp.asarray(ids.ankle), jnp.asarray(ids.feet), jnp.asarray(ids.touch)

    def control_step(dx, _):
        # subtree_com and xpos are those of mjx.step's forward pass, as in CPU mj_step.
        lead = dx.subtree_com[ids.pelvis, 0] - dx.xpos[feet, 0].mean() - BALANCE_OFFSET
        dx = dx.replace(ctrl=ctrl0.at[ankle].add(BALANCE_GAIN * lead))
        dx, _ = jax.lax.scan(lambda d, _: (mjx.step(mx, d), None), dx, None, length=SUBSTEPS)
        return dx, (dx.qpos[2], dx.sensordata[touch_adr])

    rollout = jax.jit(lambda dx: jax.lax.scan(control_step, dx, None, length=steps)[1])
    heights, touch = jax.device_get(rollout(dx))
    heights, touch = np.asarray(heights, np.float64), np.asarray(touch, np.float64)
    _check_standing(model, heights, touch, settle_steps=50, label="MJX 2 s")

    cpu_heights, cpu_touch = stand_cpu(model, steps=steps)
    diff = np.abs(heights - cpu_heights)
    print(f"MJX vs CPU pelvis height: max diff {diff[:25].max() * 1000:.4f} mm over 0.5 s, "
          f"{diff.max() * 1000:.4f} mm over 2 s; touch sum MJX/CPU over last 1 s = "
          f"{touch[50:].sum(1).mean() / cpu_touch[50:].sum(1).mean():.4f}")
    assert np.all(diff[:25] < 0.01)
