"""Sim-to-sim check of a BeyondMimic-layout ONNX policy: the G1 in CPU MuJoCo driven by the ONNX
file alone, in onnxruntime, the way ``motion_tracking_controller`` drives the robot.

The file may come from pmx (``python -m pmx.rl.onnx_export RUN --format beyondmimic``), from
BeyondMimic's ``whole_body_tracking`` or from mjlab: everything the loop needs is read from the file.
Its metadata: ``joint_names`` (any order; mapped to the MuJoCo model's joints by name),
``default_joint_pos``, ``action_scale``, ``joint_stiffness`` / ``joint_damping`` (written into the
scene's position actuators), ``observation_names`` (and ``observation_history_lengths`` when
present), ``anchor_body_name``, ``body_names``. Its outputs: ``actions`` and the reference of every
step (``joint_pos``, ``joint_vel``, ``body_pos_w``, ``body_quat_w`` of ``body_names``, read by name).
pmx's holosoma-layout file (``--format holosoma``: JSON metadata, ``kp`` / ``kd``, holosoma's term
names and order) is read too; ``pmx.eval.holosoma_client`` runs it through holosoma's own client.

The observation is built here, term by term in ``observation_names`` order, by this module's own
implementation of BeyondMimic's policy terms (``BeyondMimicObservation``) from the MuJoCo state
(joint addresses, bodies and sites looked up by name): not by training's
``pmx.sim.observations``, so a file whose observation layout differs from what its metadata
claims fails here (``tests/test_onnx_rollout.py``). The base velocity is read where the
controller reads it (``base_velocity="pelvis"``, default): ``legged_control2``'s
``BaseLinVelObservationTerm`` / ``BaseAngVelObservationTerm`` return the first six entries of the
state estimator's generalized velocity, i.e. the pelvis frame origin's linear and angular velocity
in the pelvis frame (the estimator's base is ``pelvis``), as Isaac Lab's ``root_lin_vel_b`` that
BeyondMimic trains on. ``base_velocity="imu"`` reads them at the pelvis IMU site instead (what pmx
trains on, ``imu_in_pelvis``, 0.096 m from the pelvis origin); both from the current state
(``mj_objectVelocity``), without noise: an ideal estimator and IMU.

The loop follows ``MotionOnnxPolicy``: on reset the file runs once on a zero observation at
``time_step`` 0 (its reference outputs are frame 0, its ``actions`` output is the first step's last
action, ``getLastAction``) and the clip is aligned to the robot by the anchor body's position and
yaw (``worldToInit``); each control step builds the observation from the MuJoCo state and the stored
reference, runs the file at the next ``time_step`` and keeps its outputs for the next step.
``reset_action="zero"`` feeds 0 as the first step's last action instead, as training does (the
network's output on a zero observation is far from 0: rms 1.6 on the committed B_HandsUp policies).

Everything else is ``pmx.eval policy``'s (``CpuEvaluator``, which this class extends through its
policy seams: the observation, its noise table and ``bundle.act``): the scene, the reference-state
start of each seeded trial, optional pushes, the falls, the metrics (``pmx.eval.metrics``). The
environment settings (scene, noise widths, reset noise, pushes, terminations) are the run's: those
the file records (``pmx_env_config``, read by ``pmx.rl.onnx_metadata.env_config_of``; pmx's
exporter writes them from the bundle's ``env_config``) or those the caller passes (``cfg``: another
exporter's file records none, nor does the export of a bundle written before bundles recorded
them); a file without them and no ``cfg`` is refused (``file_env_config``). The observation noise
is uniform with the widths of those settings' ``NoiseConfig``, read by term name
(``noise_widths``: BeyondMimic's ``joint_pos`` is pmx's ``joint_pos_rel``; a term without a field,
``command`` and ``actions``, has none), added to each term in the robot's joint order and pmx's
term order before the file's orders are applied, and drawn with the trial's key the way
``pmx.eval policy`` draws its own (one key per step, one per term), so a file in any joint or term
order sees the same noise, and a term of the same width gets the same numbers as ``pmx.eval
policy``'s trial of the same seed (the six of ``motion_anchor_ori_b`` land in BeyondMimic's element
order).
With ``align="controller"`` (default) falls and metrics are judged against the aligned clip (the
robot's record is mapped into the clip's frame by the inverse alignment); ``align="none"`` keeps
the clip in its own world frame, as training and ``pmx.eval policy`` do.

The clip the metrics compare with is rebuilt from the file's own outputs (pelvis pose and joint
angles of every step through the model's kinematics, ``pmx.motion.build``), or is a motion file the
caller gives, which must agree with the file's reference.

``action_agreement`` is the second check, for a file with its policy bundle at hand: the file's
actions against the bundle's on the states of a noiseless bundle rollout.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path
from typing import Literal, get_args

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from pmx import rotations as R
from pmx.control_rate import CONTROL_FPS, CTRL_DT
from pmx.eval.rollout import CpuEvaluator, EvalSettings, bundle_env_config, bundle_source
from pmx.g1 import constants as g1
from pmx.g1 import scene as g1_scene
from pmx.motion.build import motion_from_trajectory
from pmx.rl.onnx_metadata import ENV_CONFIG_KEY, env_config_of, pmx_term_name
from pmx.sim import config as env_config

INPUTS = ("obs", "time_step")
# the outputs the controller reads (BeyondMimic's exporter also writes body_lin_vel_w, body_ang_vel_w)
READ_OUTPUTS = ("actions", "joint_pos", "joint_vel", "body_pos_w", "body_quat_w")
LIST_KEYS = ("joint_names", "joint_stiffness", "joint_damping", "default_joint_pos", "observation_names",
             "action_scale", "body_names")
PER_JOINT_KEYS = ("joint_stiffness", "joint_damping", "default_joint_pos", "action_scale")
REQUIRED_KEYS = LIST_KEYS + ("anchor_body_name",)
AlignMode = Literal["controller", "none"]
BaseVelocityPoint = Literal["pelvis", "imu"]
ResetAction = Literal["controller", "zero"]
Client = Literal["pmx", "holosoma"]   # who feeds the file: this module's controller loop, holosoma-inference's client
ALIGN_MODES = get_args(AlignMode)
BASE_VELOCITY_POINTS = get_args(BaseVelocityPoint)
RESET_ACTIONS = get_args(ResetAction)
CLIENTS = get_args(Client)
# action_agreement of a right file: float32 arithmetic (measured 3.3e-6 to 3.8e-6 on the committed
# B_HandsUp policies); a layout error gives 0.2 and more
AGREEMENT_TOL = 1e-3

# BeyondMimic's policy terms (whole_body_tracking ObservationsCfg.PolicyCfg; mjlab's tracking task):
# name -> (entries per joint, fixed entries); their noise widths are the run's NoiseConfig's (noise_widths)
TERMS = {
    "command": (2, 0),               # reference joint positions, then joint velocities
    "motion_anchor_pos_b": (0, 3),
    "motion_anchor_ori_b": (0, 6),   # first two columns of the rotation, row by row
    "base_lin_vel": (0, 3),
    "base_ang_vel": (0, 3),
    "joint_pos": (1, 0),             # relative to default_joint_pos
    "joint_vel": (1, 0),
    "actions": (1, 0),               # the last actions output
}
# other names motion_tracking_controller's observation parser accepts for the same terms, and
# holosoma-inference's names of them (pmx.rl.onnx_export.HOLOSOMA_TERM_NAMES)
TERM_ALIASES = {"motion_ref_pos_b": "motion_anchor_pos_b", "motion_ref_ori_b": "motion_anchor_ori_b",
                "motion_command": "command", "dof_pos": "joint_pos", "dof_vel": "joint_vel"}
# a holosoma-layout file (pmx.rl.onnx_export --format holosoma): every metadata value JSON, the robot's
# URDF under robot_urdf (what holosoma's loader requires), its names of the gains
HOLOSOMA_MARK = "robot_urdf"
HOLOSOMA_KEYS = {"kp": "joint_stiffness", "kd": "joint_damping"}


def _load_model(path, **kw):
    """``onnx.load`` of ``path``; a file that is no ONNX model (cut short, another format) is a
    ``ValueError`` naming it."""
    import onnx
    try:
        return onnx.load(str(path), **kw)
    except Exception as e:   # protobuf's DecodeError, onnx's own errors
        raise ValueError(f"{path}: not a readable ONNX model ({type(e).__name__}: {e})") from None


def read_metadata(path) -> dict:
    """The metadata of a BeyondMimic-layout ONNX file, parsed: the comma-joined lists as lists (of
    floats for the per-joint numbers and ``observation_history_lengths``), other keys as strings.
    A holosoma-layout file (JSON values, ``robot_urdf`` present) is decoded and its ``kp`` / ``kd``
    read as ``joint_stiffness`` / ``joint_damping``. Missing keys are an error naming the file."""
    import json

    model = _load_model(path, load_external_data=False)
    raw = {p.key: p.value for p in model.metadata_props}
    if HOLOSOMA_MARK in raw:
        try:
            raw = {HOLOSOMA_KEYS.get(k, k): json.loads(v) for k, v in raw.items()}
        except json.JSONDecodeError as e:
            raise ValueError(f"{path}: a holosoma-layout file (robot_urdf) whose metadata is not all JSON: {e}") from None
    missing = [k for k in REQUIRED_KEYS if k not in raw]
    if missing:
        raise ValueError(f"{path}: not a BeyondMimic-layout policy: metadata lacks {missing}")
    out: dict = dict(raw)
    numeric = PER_JOINT_KEYS + ("observation_history_lengths",)
    for k in LIST_KEYS + ("observation_history_lengths",):
        if k not in raw:
            continue
        items = list(raw[k]) if isinstance(raw[k], list) else [x.strip() for x in raw[k].split(",")] if raw[k] else []
        if k in numeric:
            try:
                items = [float(x) for x in items]
            except ValueError:
                raise ValueError(f"{path}: metadata {k} is not a list of numbers: {raw[k][:80]!r}") from None
        out[k] = items
    n = len(out["joint_names"])
    wrong = {k: len(out[k]) for k in PER_JOINT_KEYS if len(out[k]) != n}
    if wrong:
        raise ValueError(f"{path}: metadata has {n} joint_names but {wrong} entries")
    return out


def _num_frames(path, model_meta: dict) -> int:
    if "pmx_num_frames" in model_meta:
        return int(model_meta["pmx_num_frames"])
    # a file from another exporter: the length of the table that feeds the joint_pos output
    g = _load_model(path).graph
    inits = {i.name: i for i in g.initializer}
    for node in g.node:
        if "joint_pos" in node.output and node.op_type == "Gather" and node.input[0] in inits:
            return int(inits[node.input[0]].dims[0])
    raise ValueError(f"{path}: cannot tell the clip length (no pmx_num_frames, no joint_pos table)")


class OnnxMotionPolicy:
    """The ONNX file as ``MotionOnnxPolicy`` uses it: a ``time_step`` counter from ``start_step``,
    one run per control step, the outputs of the last run kept by name (``ref``: the reference;
    ``last_action``: the ``actions`` output, the controller's ``getLastAction``), all in the file's
    joint order."""

    def __init__(self, path):
        import onnxruntime as ort
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"{self.path}: no such ONNX file")
        self.meta = read_metadata(self.path)
        try:
            self.session = ort.InferenceSession(str(self.path), providers=["CPUExecutionProvider"])
        except Exception as e:   # onnxruntime's InvalidProtobuf, Fail, ...: a graph it cannot run
            raise ValueError(f"{self.path}: onnxruntime cannot load the model ({type(e).__name__}: {e})") from None
        inputs = [i.name for i in self.session.get_inputs()]
        outputs = [o.name for o in self.session.get_outputs()]
        if sorted(inputs) != sorted(INPUTS) or not set(READ_OUTPUTS) <= set(outputs):
            raise ValueError(f"{self.path}: inputs {inputs} / outputs {outputs} are not BeyondMimic's "
                             f"({list(INPUTS)} -> {list(READ_OUTPUTS)}, ...)")
        self.output_names = outputs
        self.obs_dim = int(self.session.get_inputs()[inputs.index("obs")].shape[1])
        self.num_frames = _num_frames(self.path, self.meta)
        self.fps = float(self.meta.get("pmx_fps", CONTROL_FPS))
        self.joint_names = list(self.meta["joint_names"])
        self.body_names = list(self.meta["body_names"])
        self.anchor_body = self.meta["anchor_body_name"]
        if self.anchor_body not in self.body_names:
            raise ValueError(f"{self.path}: anchor_body_name {self.anchor_body!r} is not among body_names")
        self.time_step = 0
        self.start_step = 0
        self.ref: dict[str, np.ndarray] = {}
        self.last_action = np.zeros(len(self.joint_names), np.float32)

    def run(self, obs: np.ndarray, time_step: float) -> dict[str, np.ndarray]:
        """One run of the graph: every output by name, batch row 0."""
        feeds = {"obs": np.asarray(obs, np.float32).reshape(1, self.obs_dim),
                 "time_step": np.array([[time_step]], np.float32)}
        return {n: v[0] for n, v in zip(self.output_names, self.session.run(self.output_names, feeds))}

    def forward(self, obs: np.ndarray) -> np.ndarray:
        out = self.run(obs, float(self.time_step))
        self.time_step += 1
        self.ref = {k: v for k, v in out.items() if k != "actions"}
        self.last_action = out["actions"]
        return out["actions"]

    def reset(self, start_step: int = 0) -> None:
        self.start_step = self.time_step = int(start_step)
        self.forward(np.zeros(self.obs_dim, np.float32))

    def reference_table(self) -> dict[str, np.ndarray]:
        """The file's reference outputs at every time step 0 .. T-1, stacked: (T, ...) per output."""
        rows = [self.run(np.zeros(self.obs_dim, np.float32), float(t)) for t in range(self.num_frames)]
        return {k: np.stack([r[k] for r in rows]) for k in rows[0] if k != "actions"}

    def reference_motion(self, joints: "JointMap"):
        """The clip as a ``pmx.motion.Motion``: the pelvis pose and joint angles (mapped to the model's
        joint order) of every step through the model's forward kinematics (velocities and foot
        contacts derived as for a Unitree CSV)."""
        if g1.ROOT_BODY not in self.body_names:
            raise ValueError(f"{self.path}: body_names lack {g1.ROOT_BODY!r}: pass the motion file to compare with")
        table = self.reference_table()
        b = self.body_names.index(g1.ROOT_BODY)
        return motion_from_trajectory(table["body_pos_w"][:, b], table["body_quat_w"][:, b],
                                      table["joint_pos"][:, joints.robot_to_file],
                                      fps=self.fps, target_fps=None,
                                      metadata={"source_file": str(self.path), "source_format": "beyondmimic_onnx"})


@dataclasses.dataclass(frozen=True, eq=False)
class JointMap:
    """The file's joints matched to the MuJoCo model's actuated joints by name.

    Robot order is the model's actuator order. ``robot_vec = file_vec[robot_to_file]`` and
    ``file_vec = robot_vec[file_to_robot]``; ``qpos_adr`` / ``dof_adr`` of each robot joint."""
    robot_names: tuple
    robot_to_file: np.ndarray
    file_to_robot: np.ndarray
    qpos_adr: np.ndarray
    dof_adr: np.ndarray

    @classmethod
    def of(cls, model: mujoco.MjModel, file_names, source="the ONNX file") -> "JointMap":
        file_names = list(file_names)
        robot_joints = [int(model.actuator_trnid[a, 0]) for a in range(model.nu)]
        robot_names = tuple(model.joint(j).name for j in robot_joints)
        unknown = [n for n in file_names if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) < 0]
        if unknown:
            raise ValueError(f"{source}: joint_names {unknown} are not joints of the G1 model "
                             f"(its {len(robot_names)} actuated joints: {', '.join(robot_names)})")
        twice = sorted({n for n in file_names if file_names.count(n) > 1})
        if twice:
            raise ValueError(f"{source}: joint_names name {twice} more than once")
        missing = [n for n in robot_names if n not in file_names]
        unactuated = [n for n in file_names if n not in robot_names]
        if missing or unactuated:
            raise ValueError(f"{source}: joint_names must be the G1's {len(robot_names)} actuated joints in any "
                             f"order: missing {missing}, not actuated {unactuated}")
        robot_to_file = np.array([file_names.index(n) for n in robot_names])
        return cls(robot_names=robot_names, robot_to_file=robot_to_file, file_to_robot=np.argsort(robot_to_file),
                   qpos_adr=np.array([int(model.jnt_qposadr[j]) for j in robot_joints]),
                   dof_adr=np.array([int(model.jnt_dofadr[j]) for j in robot_joints]))

    def same_as(self, other: "JointMap") -> bool:
        return self.robot_names == other.robot_names and all(
            np.array_equal(getattr(self, k), getattr(other, k))
            for k in ("robot_to_file", "file_to_robot", "qpos_adr", "dof_adr"))

    def to_robot(self, file_vec) -> np.ndarray:
        return np.asarray(file_vec)[..., self.robot_to_file]

    def to_file(self, robot_vec) -> np.ndarray:
        return np.asarray(robot_vec)[..., self.file_to_robot]


def base_velocity(model: mujoco.MjModel, data: mujoco.MjData, objtype, objid: int) -> tuple[np.ndarray, np.ndarray]:
    """(linear, angular) velocity of a body's frame origin (``mjOBJ_XBODY``) or a site, in its own
    frame, from the current state (``mj_objectVelocity``; needs ``mj_comVel`` done)."""
    res = np.zeros(6)
    mujoco.mj_objectVelocity(model, data, objtype, objid, res, 1)
    return res[3:], res[:3]


def _mat(q) -> np.ndarray:
    """The rotation matrix of a w x y z quaternion."""
    m = np.zeros(9)
    q = np.asarray(q, np.float64)
    mujoco.mju_quat2Mat(m, q / np.linalg.norm(q))
    return m.reshape(3, 3)


class BeyondMimicObservation:
    """BeyondMimic's policy observation, as motion_tracking_controller builds it, from a MuJoCo state
    and the file's reference outputs: the terms of ``observation_names`` in that order, each built
    here (``TERMS``):

    - ``command``: the reference's joint positions, then its joint velocities (the file's outputs);
    - ``motion_anchor_pos_b``: the reference anchor's position (the clip aligned to the robot) minus
      the robot anchor's, in the robot anchor's frame;
    - ``motion_anchor_ori_b``: the rotation from the robot anchor to the aligned reference anchor,
      its matrix's first two columns row by row, ``[r00, r01, r10, r11, r20, r21]``;
    - ``base_lin_vel`` / ``base_ang_vel``: the base's linear / angular velocity in its own frame at
      ``base_velocity`` ("pelvis": the free body's frame origin, the controller's; "imu": the IMU site);
    - ``joint_pos``: joint positions minus ``default_joint_pos``; ``joint_vel``: joint velocities;
    - ``actions``: the last ``actions`` output of the file.

    Per-joint terms are in the file's ``joint_names`` order. ``canonical`` gives the same numbers in
    the robot's joint order and the terms in ``TERMS`` order (BeyondMimic's and pmx's), where the
    noise is drawn and added (``sizes``, ``widths``: that layout's); ``__call__`` applies the file's
    joint and term order (``layout``: the file's)."""

    def __init__(self, model: mujoco.MjModel, meta: dict, joints: JointMap, obs_dim: int | None = None,
                 base_velocity: str = "pelvis", source: str = "the ONNX file"):
        if base_velocity not in BASE_VELOCITY_POINTS:
            raise ValueError(f"base_velocity must be one of {BASE_VELOCITY_POINTS}, got {base_velocity!r}")
        names = list(meta["observation_names"])
        unknown = [n for n in names if TERM_ALIASES.get(n, n) not in TERMS]
        if unknown:
            raise ValueError(f"{source}: observation terms {unknown} are not BeyondMimic's policy terms "
                             f"({list(TERMS)}; aliases {TERM_ALIASES})")
        self.names = [TERM_ALIASES.get(n, n) for n in names]
        if len(set(self.names)) != len(self.names):
            raise ValueError(f"{source}: observation_names {names} name a term twice")
        hist = meta.get("observation_history_lengths")
        if hist is not None and (len(hist) != len(names) or any(h != 1.0 for h in hist)):
            raise ValueError(f"{source}: observation_history_lengths {hist}: this evaluator builds one step of "
                             f"each of the {len(names)} terms (BeyondMimic's policies use no history)")
        n_joints = len(joints.robot_names)
        self.canonical_names = [n for n in TERMS if n in self.names]
        size = {n: TERMS[n][0] * n_joints + TERMS[n][1] for n in self.names}
        self.sizes = [size[n] for n in self.canonical_names]
        self.file_sizes = [size[n] for n in self.names]
        self.dim = int(sum(self.sizes))
        if obs_dim is not None and obs_dim != self.dim:
            raise ValueError(f"{source}: the obs input has {obs_dim} entries, the observation_names "
                             f"{names} with {n_joints} joints add up to {self.dim}")
        self.joints = joints
        self.default = joints.to_robot(np.asarray(meta["default_joint_pos"], np.float64))
        ref_bodies = list(meta["body_names"])
        anchor = meta["anchor_body_name"]
        self.ref_anchor = ref_bodies.index(anchor)
        self.robot_anchor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, anchor)
        if self.robot_anchor < 0:
            raise ValueError(f"{source}: anchor_body_name {anchor!r} is not a body of the G1 model")
        free = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
        if len(free) != 1:
            raise ValueError(f"the model has {len(free)} free joints; the base velocity needs one floating base")
        self.base_body = int(model.jnt_bodyid[free[0]])
        self.imu_site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, g1.IMU_SITE)
        self.base_velocity_point = base_velocity
        # file layout from the canonical one: the file's term order, per-joint blocks reordered to its joints
        start = dict(zip(self.canonical_names, np.cumsum([0] + self.sizes[:-1]).tolist()))
        index = []
        for name in self.names:
            per_joint = TERMS[name][0]
            if per_joint:
                for b in range(per_joint):
                    index.append(start[name] + b * n_joints + joints.file_to_robot)
            else:
                index.append(start[name] + np.arange(size[name]))
        self.file_index = np.concatenate(index)

    def layout(self) -> list[tuple[str, int, int]]:
        """(name, start, stop) of each term in the observation the file is fed."""
        ends = np.cumsum(self.file_sizes)
        return [(n, int(e - s), int(e)) for n, s, e in zip(self.names, self.file_sizes, ends)]

    def base_velocities(self, model, data, point: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(linear, angular) base velocity in the base frame at ``point`` (default: this observation's)."""
        point = point or self.base_velocity_point
        if point == "pelvis":
            return base_velocity(model, data, mujoco.mjtObj.mjOBJ_XBODY, self.base_body)
        return base_velocity(model, data, mujoco.mjtObj.mjOBJ_SITE, self.imu_site)

    def terms(self, model, data, ref: dict, align: "Alignment", last_action) -> dict[str, np.ndarray]:
        """Every term, per-joint ones in the robot's joint order (float64)."""
        j = self.joints
        a = self.robot_anchor
        rot_a = np.asarray(data.xmat[a], np.float64).reshape(3, 3)
        rot_init = _mat(align.quat)
        out = {}
        for name in self.names:
            if name == "command":
                v = np.concatenate([j.to_robot(ref["joint_pos"]), j.to_robot(ref["joint_vel"])])
            elif name == "motion_anchor_pos_b":
                p_ref = rot_init @ np.asarray(ref["body_pos_w"][self.ref_anchor], np.float64) + align.pos
                v = rot_a.T @ (p_ref - data.xpos[a])
            elif name == "motion_anchor_ori_b":
                rel = rot_a.T @ rot_init @ _mat(ref["body_quat_w"][self.ref_anchor])
                v = rel[:, :2].reshape(-1)
            elif name == "base_lin_vel":
                v = self.base_velocities(model, data)[0]
            elif name == "base_ang_vel":
                v = self.base_velocities(model, data)[1]
            elif name == "joint_pos":
                v = data.qpos[j.qpos_adr] - self.default
            elif name == "joint_vel":
                v = data.qvel[j.dof_adr].copy()
            else:   # actions
                v = j.to_robot(np.asarray(last_action, np.float64))
            out[name] = np.asarray(v, np.float64)
        return out

    def canonical(self, model, data, ref, align, last_action) -> np.ndarray:
        t = self.terms(model, data, ref, align, last_action)
        return np.concatenate([t[n] for n in self.canonical_names])

    def __call__(self, model, data, ref, align, last_action, noise=None) -> np.ndarray:
        """The observation the file is fed (float32): ``canonical`` plus ``noise`` (the canonical
        layout), in the file's joint order."""
        obs = self.canonical(model, data, ref, align, last_action)
        if noise is not None:
            obs = obs + np.asarray(noise, np.float64)
        return obs[self.file_index].astype(np.float32)


def noise_widths(noise: env_config.NoiseConfig, names) -> list[float]:
    """The uniform half-width of each of the terms ``names`` (BeyondMimic's): the ``NoiseConfig``
    field of the term's pmx name (``pmx.rl.onnx_metadata.pmx_term_name``), 0 for a term without one."""
    return [float(getattr(noise, pmx_term_name(n), 0.0)) for n in names]


def file_env_config(policy: OnnxMotionPolicy, cfg: env_config.EnvConfig | None = None, bundle=None
                    ) -> tuple[env_config.EnvConfig, str]:
    """The environment settings to evaluate ``policy``'s file under, and where they came from:
    ``cfg`` when given, else the ones the file records (``pmx_env_config``), else those of
    ``bundle``, the run the file was exported from (``bundle_env_config``); none of them is a
    ValueError naming the file and what to pass."""
    if cfg is not None:
        return cfg, "given"
    recorded = env_config_of(policy.meta, policy.path)
    if recorded is None and bundle is not None:
        cfg, how = bundle_env_config(bundle)
        return cfg, f"{how} ({bundle_source(bundle)}; the file records none)"
    if recorded is None:
        raise ValueError(f"{policy.path}: the file records no environment settings (no {ENV_CONFIG_KEY} in its "
                         f"metadata: another exporter's file, or the export of a bundle older than its env_config); "
                         f"pass the run's: --bundle RUN or --env-config FILE|default")
    return recorded, f"the file's {ENV_CONFIG_KEY}"


def env_config_arg(spec: str) -> env_config.EnvConfig:
    """``--env-config``: ``"default"`` (pmx's defaults, ``pmx.sim.config.default()``) or a JSON file
    holding an ``EnvConfig`` record (``pmx.sim.config.to_record``) as a whole or under ``env_config``
    (a ``policy.json``, a ``pmx.eval`` result); anything else is a ValueError naming the file."""
    if spec == "default":
        return env_config.default()
    path = Path(spec)
    try:
        data = json.loads(path.read_text())
        return env_config.from_record(data["env_config"] if isinstance(data, dict) and "env_config" in data else data)
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file (--env-config takes a JSON file or 'default')") from None
    except (ValueError, TypeError) as e:
        raise ValueError(f"{path}: not an EnvConfig record (--env-config): {e}") from None


def noise_table(key: jax.Array, sizes, widths, n: int) -> jax.Array:
    """(n, dim) the observation noise of a trial's n steps: step t's from the t-th key of
    ``key, k = jax.random.split(key)``, split into one key per term, each term uniform in
    [-width, width] (zeros for a term without noise)."""
    def row(k):
        keys = jax.random.split(k, len(sizes))
        return jnp.concatenate([jax.random.uniform(kk, (s,), minval=-w, maxval=w) if w else jnp.zeros(s, jnp.float32)
                                for kk, s, w in zip(keys, sizes, widths)])

    def step(k, _):
        k, sub = jax.random.split(k)
        return k, row(sub)
    return jax.lax.scan(step, key, None, length=n)[1]


@dataclasses.dataclass
class Alignment:
    """``worldToInit`` of motion_tracking_controller: the rigid map (yaw rotation ``quat``, then
    ``pos``) from the clip's frame to the world that puts the clip's anchor at frame 0 onto the
    robot's anchor in position and yaw."""
    pos: np.ndarray
    quat: np.ndarray

    @classmethod
    def identity(cls) -> "Alignment":
        return cls(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))

    @classmethod
    def of(cls, robot_pos, robot_quat, ref_pos, ref_quat) -> "Alignment":
        q = R.quat_mul(R.yaw_quat(np.asarray(robot_quat, np.float64)),
                       R.quat_conj(R.yaw_quat(np.asarray(ref_quat, np.float64))))
        return cls(np.asarray(robot_pos, np.float64) - R.quat_rotate(q, np.asarray(ref_pos, np.float64)), q)

    def pos_to_world(self, p):
        return self.pos + R.quat_rotate(np.broadcast_to(self.quat, np.shape(p)[:-1] + (4,)), p)

    def quat_to_world(self, q):
        return R.quat_mul(np.broadcast_to(self.quat, np.shape(q)), q)

    def pos_to_clip(self, p):
        return R.quat_rotate_inv(np.broadcast_to(self.quat, np.shape(p)[:-1] + (4,)), np.asarray(p) - self.pos)

    def quat_to_clip(self, q):
        return R.quat_mul(np.broadcast_to(R.quat_conj(self.quat), np.shape(q)), q)

    def vec_to_clip(self, v):
        return R.quat_rotate_inv(np.broadcast_to(self.quat, np.shape(v)[:-1] + (4,)), v)


class _OnnxDriver:
    """What ``CpuEvaluator`` reads of a bundle (``meta``, ``act``), served by the ONNX file, in the
    robot's joint (actuator) order."""

    def __init__(self, policy: OnnxMotionPolicy, joints: JointMap, state_estimation: bool):
        m = policy.meta
        self.policy = policy
        self.source = Path(policy.path)
        self.joints = joints
        self.meta = {"joint_names": list(joints.robot_names),
                     "default_joint_pos": joints.to_robot(m["default_joint_pos"]).tolist(),
                     "action_scale": joints.to_robot(m["action_scale"]).tolist(),
                     "ctrl_dt": float(m.get("pmx_ctrl_dt", CTRL_DT)), "state_estimation": state_estimation,
                     "policy": m.get("pmx_policy", "onnx"), "motion": str(policy.path)}

    def act(self, obs):
        return self.joints.to_robot(self.policy.forward(obs))


def set_position_gains(model: mujoco.MjModel, kp, kd) -> None:
    """Stiffness and damping (actuator order) into the position actuators: ``tau = kp (ctrl - q) - kd dq``."""
    for i in range(model.nu):
        model.actuator_gainprm[i, 0] = kp[i]
        model.actuator_biasprm[i, 1] = -kp[i]
        model.actuator_biasprm[i, 2] = -kd[i]


def _file_parts(policy: OnnxMotionPolicy, model: mujoco.MjModel, base_velocity: str):
    joints = JointMap.of(model, policy.joint_names, str(policy.path))
    obs = BeyondMimicObservation(model, policy.meta, joints, policy.obs_dim, base_velocity, str(policy.path))
    return joints, obs


class OnnxEvaluator(CpuEvaluator):
    """Trials of a BeyondMimic-layout ONNX file on its clip, in CPU MuJoCo (see the module doc).

    ``base_velocity``: where ``base_lin_vel`` / ``base_ang_vel`` are read, "pelvis" (the controller's
    estimate, default) or "imu" (the pelvis IMU site, pmx's training). ``reset_action``: the first
    step's last action, "controller" (the reset run's ``actions`` output, default) or "zero"
    (training's). Each trial also records the gap between the two linear velocities along its
    states (``base_lin_vel_gap_max`` / ``_rms``, m/s). ``cfg``, ``bundle``: the environment settings,
    or the run the file was exported from, for a file that records none (``file_env_config``;
    ``self.cfg_source`` says where they came from)."""

    def __init__(self, onnx_path, motion=None, settings: EvalSettings = EvalSettings(), align: AlignMode = "controller",
                 base_velocity: BaseVelocityPoint = "pelvis", reset_action: ResetAction = "controller",
                 cfg: env_config.EnvConfig | None = None, bundle=None):
        if align not in ALIGN_MODES:
            raise ValueError(f"align must be one of {ALIGN_MODES}, got {align!r}")
        if reset_action not in RESET_ACTIONS:
            raise ValueError(f"reset_action must be one of {RESET_ACTIONS}, got {reset_action!r}")
        if settings.reference_lag:
            raise ValueError(f"--reference-lag {settings.reference_lag}: the lag is pmx.eval policy's (the bundle "
                             f"path); a client feeds the reference its own way")
        self.reset_action = reset_action
        policy = OnnxMotionPolicy(onnx_path)
        cfg, cfg_source = file_env_config(policy, cfg, bundle)
        joints, obs_builder = _file_parts(policy, g1_scene.load_model("train", cfg.scene), base_velocity)
        if motion is None:
            motion = policy.reference_motion(joints)
        else:
            self._check_motion(policy, joints, motion, onnx_path)
        self.policy = policy
        self.motion = motion
        self.joints = joints
        self.obs_builder = obs_builder
        self.align_mode = align
        self.alignment = Alignment.identity()
        state_estimation = "base_lin_vel" in obs_builder.names and "motion_anchor_pos_b" in obs_builder.names
        super().__init__(_OnnxDriver(policy, joints, state_estimation), motion, settings, cfg)
        self.cfg_source = cfg_source
        if not joints.same_as(JointMap.of(self.model, policy.joint_names, str(onnx_path))):
            raise RuntimeError("the evaluator's scene differs from the one the file's joints were mapped on")
        self.obs_dim = obs_builder.dim
        self._noise_table = jax.jit(functools.partial(noise_table, sizes=tuple(obs_builder.sizes),
                                                      widths=tuple(noise_widths(self.cfg.noise,
                                                                                obs_builder.canonical_names)),
                                                      n=self.num_frames - 1))
        # the controller writes the file's stiffness and damping into the motors' PD loops
        set_position_gains(self.model, joints.to_robot(policy.meta["joint_stiffness"]),
                           joints.to_robot(policy.meta["joint_damping"]))
        self._gaps: list[float] = []
        self._trial_gaps: list[dict] = []

    @staticmethod
    def _check_motion(policy: OnnxMotionPolicy, joints: JointMap, motion, onnx_path) -> None:
        table = policy.reference_table()
        if motion.num_frames != policy.num_frames:
            raise ValueError(f"{onnx_path}: the file's clip has {policy.num_frames} frames, the motion "
                             f"{motion.num_frames}: not the clip it was exported with")
        err = float(np.max(np.abs(np.asarray(motion.joint_pos) - joints.to_robot(table["joint_pos"]))))
        if err > 1e-4:
            raise ValueError(f"{onnx_path}: the motion's joint angles differ from the file's reference by up to "
                             f"{err:.3g} rad: not the clip it was exported with")

    def _falls(self, view, t, pbhc: bool = False):
        """The falls judged in the clip's frame (the reference is the clip's); ``pbhc`` as the bundle
        evaluator's (PBHC's terminations, for CR)."""
        a = self.alignment
        view = view.replace(body_pos_w=a.pos_to_clip(view.body_pos_w), body_quat_w=a.quat_to_clip(view.body_quat_w),
                            body_lin_vel_w=a.vec_to_clip(view.body_lin_vel_w),
                            body_ang_vel_w=a.vec_to_clip(view.body_ang_vel_w))
        return super()._falls(view, t, pbhc)

    def _obs(self, view, t, last, noise):
        """The controller's observation of the current MuJoCo state plus this evaluator's noise row
        (``view`` and ``last`` are the bundle path's and not used: the last action is the file's)."""
        m, d = self.model, self.data
        if t == 0:   # the controller's reset: a run at time_step 0, then the alignment
            self.policy.reset(0)
            if self.reset_action == "zero":
                self.policy.last_action = np.zeros_like(self.policy.last_action)
            ref = self.policy.ref
            a, ra = self.obs_builder.robot_anchor, self.obs_builder.ref_anchor
            self.alignment = (Alignment.of(d.xpos[a], d.xquat[a], ref["body_pos_w"][ra], ref["body_quat_w"][ra])
                              if self.align_mode == "controller" else Alignment.identity())
        if "base_lin_vel" in self.obs_builder.names:   # (a file without the term reads no base velocity)
            pelvis = self.obs_builder.base_velocities(m, d, "pelvis")[0]
            imu = self.obs_builder.base_velocities(m, d, "imu")[0]
            self._gaps.append(float(np.linalg.norm(pelvis - imu)))
        return self.obs_builder(m, d, self.policy.ref, self.alignment, self.policy.last_action, noise)

    def run_trial(self, trial: int):
        """``CpuEvaluator.run_trial`` with the robot's record in the clip's frame (inverse alignment)."""
        self.alignment = Alignment.identity()
        self._gaps = []
        robot, fell = super().run_trial(trial)
        if self._gaps:
            g = np.asarray(self._gaps)
            self._trial_gaps.append({"base_lin_vel_gap_max": float(g.max()),
                                     "base_lin_vel_gap_rms": float(np.sqrt(np.mean(g ** 2)))})
        a = self.alignment
        robot = dict(robot, body_pos_w=a.pos_to_clip(robot["body_pos_w"]),
                     body_quat_w=a.quat_to_clip(robot["body_quat_w"]),
                     root_lin_vel=a.vec_to_clip(robot["root_lin_vel"]))
        qpos = robot["qpos"].copy()
        qpos[:, :3], qpos[:, 3:7] = a.pos_to_clip(qpos[:, :3]), a.quat_to_clip(qpos[:, 3:7])
        robot["qpos"] = qpos
        return robot, fell

    def evaluate(self, progress: bool = True, keep_trial: int | None = None, ground_truth=None) -> dict:
        """``CpuEvaluator.evaluate`` plus the base velocity point and each trial's IMU-vs-pelvis gap."""
        self._trial_gaps = []
        out = super().evaluate(progress, keep_trial, ground_truth)
        for tm, gap in zip(out["trials"], self._trial_gaps):
            tm.update(gap)
        s = out["summary"]
        s["base_velocity"] = self.obs_builder.base_velocity_point
        s["reset_action"] = self.reset_action
        for k in ("base_lin_vel_gap_max", "base_lin_vel_gap_rms") if self._trial_gaps else ():
            s[k] = float(np.mean([g[k] for g in self._trial_gaps]))
        return out




def _pmx_actor(onnx_path, ev: CpuEvaluator, base_velocity: str):
    """``(t, last) -> action`` (robot order) of the file fed this module's observation of the
    evaluator's current state, the reference of step t and ``last`` as the last action."""
    policy = OnnxMotionPolicy(onnx_path)
    joints, obs_builder = _file_parts(policy, ev.model, base_velocity)

    def act(t, last):
        ref = policy.run(np.zeros(policy.obs_dim, np.float32), float(t))
        obs = obs_builder(ev.model, ev.data, ref, Alignment.identity(), joints.to_file(last))
        return joints.to_robot(policy.run(obs, float(t))["actions"])
    return act


def action_agreement(onnx_path, bundle, motion, steps: int | None = None, base_velocity: str = "imu",
                     client: str = "pmx") -> dict:
    """The file's actions against its policy bundle's on the same states: one noiseless rollout of the
    bundle (``pmx.eval policy``'s path, training's observation) on ``motion`` from its frame 0, the
    clip in its own frame; at every step the file is fed this module's observation of the same
    MuJoCo state (the reference of that step, the bundle's last action) and its action compared with
    the bundle's. The sensors are brought to the current state each step (``mj_forward``), so with
    ``base_velocity="imu"`` (what pmx trains on) a right file agrees to float precision.
    ``client="holosoma"``: the file is fed by holosoma-inference's client instead
    (``pmx.eval.holosoma_client``: its observation, the reference of its previous run), against the
    bundle fed the reference one step late (``reference_lag`` 1) as holosoma feeds it.

    Returns ``max_abs`` and ``rms`` over all steps and actions, ``per_step`` (max |difference| of each
    step) and ``steps``."""
    if client not in CLIENTS:
        raise ValueError(f"client must be one of {CLIENTS}, got {client!r}")
    lag = 1 if client == "holosoma" else 0
    ev = CpuEvaluator(bundle, motion, EvalSettings(trials=1, init_noise=False, obs_noise=False, fca_labels="any",
                                                   reference_lag=lag))
    if client == "holosoma":
        from pmx.eval.holosoma_client import agreement_actor
        act = agreement_actor(onnx_path, ev)
    else:
        act = _pmx_actor(onnx_path, ev, base_velocity)
    m, d = ev.model, ev.data
    qpos, qvel = ev._init(jax.random.PRNGKey(0))
    mujoco.mj_resetData(m, d)
    d.qpos[:], d.qvel[:] = np.asarray(qpos), np.asarray(qvel)
    n = ev.num_frames - 1 if steps is None else min(int(steps), ev.num_frames - 1)
    last = np.zeros(ev.model.nu, np.float32)
    zeros = np.zeros(ev.obs_dim, np.float32)
    diffs = []
    for t in range(n):
        mujoco.mj_forward(m, d)
        a_bundle = np.asarray(ev.bundle.act(ev._obs(ev._view(), t, last, zeros)))
        a_file = act(t, last)
        diffs.append(np.abs(a_file - a_bundle))
        d.ctrl[:] = ev.default + ev.scale * a_bundle
        for _ in range(ev.n_substeps):
            mujoco.mj_step(m, d)
        last = a_bundle.astype(np.float32)
        if not np.isfinite(d.qpos).all():
            break
    diffs = np.asarray(diffs)
    return {"steps": int(diffs.shape[0]), "max_abs": float(diffs.max()), "rms": float(np.sqrt(np.mean(diffs ** 2))),
            "per_step": diffs.max(axis=1), "base_velocity": base_velocity, "client": client}
