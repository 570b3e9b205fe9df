"""pmx's own G1 scenes, written from the upstream MJCF with MjSpec.

Two variants of one scene, identical in physics:
  * ``train``  - no meshes at all (small, travels to the GPU machine); what MJX trains on and what
                 the CPU evaluation simulates.
  * ``render`` - the same bodies plus the upstream visual meshes (no collision), for videos.

What the builder changes relative to the upstream file (all values from ``pmx.g1.constants``):
  * actuators: MuJoCo position actuators (implicit PD) with BeyondMimic's Kp, Kd, effort limits and
    joint armature; no joint friction loss (as mjlab);
  * collision: every geom's automatic collision is off; contacts come only from explicit pairs:
    4 sole spheres per foot against the floor, plus the geoms whose floor contact the
    undesired-contact penalty reads (pelvis, shins, torso);
  * sensing: a sole-sized box site and a ``touch`` sensor on each foot (the robot's pressure),
    gyro / velocimeter / frame orientation on the pelvis IMU, and a ``contact`` sensor (normal force
    of each floor contact) per undesired-contact geom;
  * a floor, a light, solver options for MJX (Newton, 3/5 iterations, semi-implicit Euler, 5 ms) and the
    knees-bent keyframe ``default``.
The result is written to ``assets/g1/generated/`` (ignored by git) with the builder's fingerprint,
and rebuilt when the builder settings change.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path

import mujoco
import numpy as np

from pmx.g1 import description as g1_assets
from pmx.g1 import constants as g1

REPO_ROOT = Path(__file__).resolve().parents[2]
GENERATED_DIR = REPO_ROOT / "assets" / "g1" / "generated"
BUILDER_VERSION = 1
# MuJoCo's contact-sensor parameters (sensor_intprm: data bits, reduction, slots): data "force" is bit 1,
# a 3-vector per slot in the contact frame (normal first); reduce "mindist" is 1
CONTACT_DATA_FORCE = 1 << 1
CONTACT_REDUCE_MINDIST = 1


@dataclasses.dataclass(frozen=True)
class SceneConfig:
    timestep: float = 0.005
    iterations: int = 3      # 2/4 chatters at floor friction < 0.8 in MJX (float32); 3/5 is stable
    ls_iterations: int = 5
    floor_friction: float = 1.0
    undesired_contacts: bool = True     # pairs for the undesired-contact penalty
    sole_site_margin: float = 0.01      # touch site extends this far beyond the sole spheres


def _delete_all(spec: mujoco.MjSpec, items) -> None:
    for item in list(items):
        spec.delete(item)


def build_spec(variant: str = "train", cfg: SceneConfig = SceneConfig()) -> mujoco.MjSpec:
    if variant not in ("train", "render"):
        raise ValueError(f"unknown scene variant {variant!r} (train | render)")
    src = g1_assets.upstream_mjcf()
    spec = mujoco.MjSpec.from_file(str(src))
    spec.modelname = f"pmx_g1_29dof_{variant}"
    spec.meshdir = str(src.parent / "meshes")

    # Upstream extras pmx replaces or does not use.
    _delete_all(spec, spec.pairs)
    _delete_all(spec, spec.sensors)
    _delete_all(spec, spec.actuators)
    for name in ("left_foot_contact_point", "right_foot_contact_point"):
        body = spec.body(name)
        if body is not None:
            spec.delete(body)

    # Visual geoms: meshes (and their decorative cylinders) only in the render variant.
    for geom in list(spec.geoms):
        is_visual = geom.contype == 0 and geom.conaffinity == 0 and geom.group != 3
        if is_visual and variant == "train":
            spec.delete(geom)
    if variant == "train":
        _delete_all(spec, spec.meshes)

    # Collision: explicit pairs only. Upstream foot capsules become 4 sole spheres per foot.
    for geom in list(spec.geoms):
        if geom.name.startswith(("left_foot", "right_foot")) and geom.name.endswith("_collision"):
            spec.delete(geom)
            continue
        geom.contype = 0
        geom.conaffinity = 0

    world = spec.worldbody
    world.add_light(name="sun", pos=[0, 0, 4], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    floor = world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                           contype=0, conaffinity=0, friction=[cfg.floor_friction, 0.005, 0.0001],
                           rgba=[0.35, 0.4, 0.45, 1.0])
    if variant == "render":
        tex = spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                               builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=512, height=512,
                               rgb1=[0.2, 0.3, 0.4], rgb2=[0.1, 0.2, 0.3])
        mat = spec.add_material(name="grid")
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
        mat.texrepeat = [1, 1]
        mat.texuniform = True
        del tex
        floor.material = "grid"

    sole_names = {}
    for side, foot in zip(("left", "right"), g1.FEET):
        body = spec.body(foot)
        names = []
        for ix, x in enumerate(g1.SOLE_X):
            for iy, y in enumerate(g1.SOLE_Y):
                name = f"{side}_sole_{'heel' if ix == 0 else 'toe'}_{'r' if iy == 0 else 'l'}"
                body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[g1.SOLE_RADIUS, 0, 0],
                              pos=[x, y, g1.SOLE_Z], contype=0, conaffinity=0, group=3,
                              rgba=[0.8, 0.2, 0.2, 0.5])
                names.append(name)
        sole_names[side] = names
        m = cfg.sole_site_margin
        half = [(g1.SOLE_X[1] - g1.SOLE_X[0]) / 2 + g1.SOLE_RADIUS + m,
                (g1.SOLE_Y[1] - g1.SOLE_Y[0]) / 2 + g1.SOLE_RADIUS + m,
                g1.SOLE_RADIUS + m]
        body.add_site(name=f"{side}_sole", type=mujoco.mjtGeom.mjGEOM_BOX, size=half,
                      pos=[(g1.SOLE_X[0] + g1.SOLE_X[1]) / 2, 0.0, g1.SOLE_Z - g1.SOLE_RADIUS],
                      group=4, rgba=[1, 0.5, 0, 0.3])

    for side in ("left", "right"):
        for name in sole_names[side]:
            spec.add_pair(name=f"{name}_floor", geomname1=name, geomname2="floor", condim=3,
                          friction=[cfg.floor_friction, cfg.floor_friction, 0.005, 0.0001, 0.0001])
    if cfg.undesired_contacts:
        for name in g1.UNDESIRED_CONTACT_GEOMS:
            spec.add_pair(name=f"{name}_floor", geomname1=name, geomname2="floor", condim=3,
                          friction=[cfg.floor_friction, cfg.floor_friction, 0.005, 0.0001, 0.0001])

    # Actuation: implicit PD position actuators, BeyondMimic gains.
    for joint_name in g1.JOINT_NAMES:
        joint = spec.joint(joint_name)
        joint.armature = g1.armature(joint_name)
        joint.frictionloss = 0.0
        effort = g1.effort_limit(joint_name)
        joint.actfrcrange = [-effort, effort]
        act = spec.add_actuator(name=joint_name, target=joint_name,
                                trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=g1.kp(joint_name), kv=g1.kd(joint_name))
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-effort, effort]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE

    # Sensors.
    for side, sensor in zip(("left", "right"), g1.TOUCH_SENSORS):
        spec.add_sensor(name=sensor, type=mujoco.mjtSensor.mjSENS_TOUCH,
                        objtype=mujoco.mjtObj.mjOBJ_SITE, objname=f"{side}_sole")
    spec.add_sensor(name="imu_gyro", type=mujoco.mjtSensor.mjSENS_GYRO,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname=g1.IMU_SITE)
    spec.add_sensor(name="imu_linvel", type=mujoco.mjtSensor.mjSENS_VELOCIMETER,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname=g1.IMU_SITE)
    spec.add_sensor(name="imu_quat", type=mujoco.mjtSensor.mjSENS_FRAMEQUAT,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname=g1.IMU_SITE)
    if cfg.undesired_contacts:
        # normal force of each floor contact of an undesired geom, public under MJX-JAX, MJX-Warp and
        # C MuJoCo (after the IMU, so the earlier sensors keep their sensordata addresses)
        for geom, sensor in zip(g1.UNDESIRED_CONTACT_GEOMS, g1.UNDESIRED_CONTACT_SENSORS):
            spec.add_sensor(name=sensor, type=mujoco.mjtSensor.mjSENS_CONTACT,
                            objtype=mujoco.mjtObj.mjOBJ_GEOM, objname="floor",
                            reftype=mujoco.mjtObj.mjOBJ_GEOM, refname=geom,
                            intprm=[CONTACT_DATA_FORCE, CONTACT_REDUCE_MINDIST, g1.UNDESIRED_CONTACT_SLOTS])

    # Solver options for MJX.
    opt = spec.option
    opt.timestep = cfg.timestep
    opt.iterations = cfg.iterations
    opt.ls_iterations = cfg.ls_iterations
    # Semi-implicit Euler, not implicitfast: with these position actuators (Kd dt / armature = 1.26)
    # and force limits, implicitfast at 5 ms made standing feet chatter below friction ~0.7 and a
    # falling robot reach |qvel| ~ 1e8; with Euler, CPU MuJoCo stands still at friction 0.3-1.6 even
    # with 1 iteration (MJX's float32 solver needs 3/5 iterations and friction >= ~0.5: config.py).
    opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
    opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    opt.jacobian = mujoco.mjtJacobian.mjJAC_DENSE
    spec.compiler.degree = False

    if variant == "render":
        world.add_camera(name="track", mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM,
                         pos=[0.0, -3.2, 1.2], xyaxes=[1, 0, 0, 0, 0.35, 1])
        spec.visual.global_.offwidth = 1280
        spec.visual.global_.offheight = 720

    # Keyframe: knees bent, feet on the floor (height from forward kinematics below).
    model = spec.compile()
    qpos = default_qpos(model)
    spec.add_key(name="default", qpos=qpos.tolist(),
                 ctrl=[g1.DEFAULT_JOINT_POS[j] for j in g1.JOINT_NAMES])
    return spec


def default_qpos(model: mujoco.MjModel) -> np.ndarray:
    """Knees-bent pose with the root lifted so the lowest sole sphere just touches the floor."""
    data = mujoco.MjData(model)
    qpos = np.zeros(model.nq)
    qpos[2] = g1.DEFAULT_ROOT_HEIGHT
    qpos[3] = 1.0
    for name, value in g1.DEFAULT_JOINT_POS.items():
        qpos[model.jnt_qposadr[model.joint(name).id]] = value
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    lowest = min(data.geom_xpos[model.geom(f"{s}_sole_{p}_{q}").id][2]
                 for s in ("left", "right") for p in ("heel", "toe") for q in ("l", "r"))
    qpos[2] += g1.SOLE_RADIUS - lowest
    return qpos


# the builder's source as this process imported it: read once, so that a process that loaded an older
# builder never stamps its scene with the fingerprint of a newer one edited on disk meanwhile
_BUILDER_SOURCE = Path(g1.__file__).read_bytes() + Path(__file__).read_bytes()


def _fingerprint(variant: str, cfg: SceneConfig) -> str:
    payload = json.dumps({"builder": BUILDER_VERSION, "variant": variant, "cfg": dataclasses.asdict(cfg),
                          "upstream": g1_assets.SHA256, "mujoco": mujoco.__version__,
                          "source": os.environ.get("PMX_G1_DIR", "")}, sort_keys=True)
    return hashlib.sha256(payload.encode() + _BUILDER_SOURCE).hexdigest()[:16]


def scene_path(variant: str = "train", cfg: SceneConfig = SceneConfig(),
               out_dir: Path | None = None) -> Path:
    """Path of the generated scene XML, building it first when missing or stale.

    The fingerprint covers the builder code, its settings, the pinned upstream hash and the mujoco
    version, so a generated physics-only scene can be used (e.g. carried to a GPU machine) where the
    upstream description itself is absent."""
    out_dir = Path(out_dir) if out_dir is not None else GENERATED_DIR
    suffix = "" if cfg == SceneConfig() else "_" + _fingerprint(variant, cfg)[:8]
    path = out_dir / f"g1_{variant}{suffix}.xml"
    stamp = path.with_suffix(".fingerprint")
    fp = _fingerprint(variant, cfg)
    if path.is_file() and stamp.is_file() and stamp.read_text().strip() == fp:
        return path
    spec = build_spec(variant, cfg)
    xml = spec.to_xml()
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".xml.tmp")
    tmp.write_text(xml)
    tmp.replace(path)
    stamp.write_text(fp + "\n")
    return path


def load_model(variant: str = "train", cfg: SceneConfig = SceneConfig()) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(scene_path(variant, cfg)))
