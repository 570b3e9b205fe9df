"""Sim-to-sim check of a BeyondMimic-layout ONNX policy: the G1 in CPU MuJoCo driven by the ONNX
file alone, in onnxruntime, the way ``motion_tracking_controller`` drives the robot.

What comes from the file, as on the robot: the policy (``actions``), the reference of every step
(``joint_pos``, ``joint_vel``, ``body_pos_w``, ``body_quat_w`` of ``body_names``, read by name), and
the metadata (``joint_names``, ``default_joint_pos``, ``action_scale``, ``joint_stiffness`` /
``joint_damping`` -- written into the scene's position actuators --, ``observation_names``,
``anchor_body_name``). The loop follows ``MotionOnnxPolicy``: on reset the file runs once on a zero
observation at ``time_step`` 0 (its reference outputs are frame 0) and the clip is aligned to the
robot by the anchor body's position and yaw (``worldToInit``); each control step builds the
observation from the MuJoCo state and the stored reference (``OnnxObservation``, BeyondMimic's
conventions, computed by the training env's term functions), runs the file at the next ``time_step``
and keeps its reference outputs for the next step.

Everything else is ``pmx.eval policy``'s (``CpuEvaluator``, which this class extends through its two
policy seams, the observation function and ``bundle.act``): the scene, the reference-state start of
each seeded trial, the observation noise draws (the same keys and widths, so seeded trials see the
same noise), optional pushes, the falls, the metrics (``pmx.eval.metrics``). The environment settings
are pmx's defaults (``pmx.sim.config.default()``: an ONNX file records no ``EnvConfig``; scene, noise,
pushes as a default run's), not a bundle's. With ``align="controller"``
(default) falls and metrics are judged against the aligned clip (the robot's record is mapped into
the clip's frame by the inverse alignment); ``align="none"`` keeps the clip in its own world frame,
as training and ``pmx.eval policy`` do.

The clip the metrics compare with is rebuilt from the file's own outputs (pelvis pose and joint
angles of every step through the model's kinematics, ``pmx.motion.build``), or is a motion file the
caller gives, which must agree with the file's reference.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from flax import struct

from pmx import rotations as R
from pmx.control_rate import CONTROL_FPS
from pmx.eval.rollout import CpuEvaluator, EvalSettings
from pmx.g1 import constants as g1
from pmx.motion.build import motion_from_trajectory
from pmx.rl.onnx_export import (BEYONDMIMIC_INPUTS, BEYONDMIMIC_OUTPUTS, PMX_TERM_NAMES,
    beyondmimic_to_pmx_index, sixd_permutation)
from pmx.sim import config as env_config, observations
from pmx.sim.quantities import RobotView

LIST_KEYS = ("joint_names", "joint_stiffness", "joint_damping", "default_joint_pos", "command_names",
             "observation_names", "action_scale", "body_names")
NUMERIC_KEYS = ("joint_stiffness", "joint_damping", "default_joint_pos", "action_scale")
REQUIRED_KEYS = LIST_KEYS + ("anchor_body_name",)
ALIGN_MODES = ("controller", "none")


def read_metadata(path) -> dict:
    """The metadata of a BeyondMimic-layout ONNX file, parsed: the comma-joined lists as lists (of
    floats for the numeric keys), other keys as strings. Missing keys are an error naming the file."""
    import onnx
    model = onnx.load(str(path), load_external_data=False)
    raw = {p.key: p.value for p in model.metadata_props}
    missing = [k for k in REQUIRED_KEYS if k not in raw]
    if missing:
        raise ValueError(f"{path}: not a BeyondMimic-layout policy: metadata lacks {missing}")
    out: dict = dict(raw)
    for k in LIST_KEYS:
        items = raw[k].split(",") if raw[k] else []
        if k in NUMERIC_KEYS:
            try:
                items = [float(x) for x in items]
            except ValueError:
                raise ValueError(f"{path}: metadata {k} is not a list of numbers: {raw[k][:80]!r}") from None
        out[k] = items
    return out


def _num_frames(path, model_meta: dict) -> int:
    if "pmx_num_frames" in model_meta:
        return int(model_meta["pmx_num_frames"])
    # a file from another exporter: the length of the table that feeds the joint_pos output
    import onnx
    g = onnx.load(str(path)).graph
    inits = {i.name: i for i in g.initializer}
    for node in g.node:
        if "joint_pos" in node.output and node.op_type == "Gather" and node.input[0] in inits:
            return int(inits[node.input[0]].dims[0])
    raise ValueError(f"{path}: cannot tell the clip length (no pmx_num_frames, no joint_pos table)")


class OnnxMotionPolicy:
    """The ONNX file as ``MotionOnnxPolicy`` uses it: a ``time_step`` counter from ``start_step``,
    one run per control step, the reference outputs of the last run kept by name."""

    def __init__(self, path):
        import onnxruntime as ort
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"{self.path}: no such ONNX file")
        self.meta = read_metadata(self.path)
        self.session = ort.InferenceSession(str(self.path), providers=["CPUExecutionProvider"])
        inputs = [i.name for i in self.session.get_inputs()]
        outputs = [o.name for o in self.session.get_outputs()]
        if sorted(inputs) != sorted(BEYONDMIMIC_INPUTS) or not set(BEYONDMIMIC_OUTPUTS[:5]) <= set(outputs):
            raise ValueError(f"{self.path}: inputs {inputs} / outputs {outputs} are not BeyondMimic's "
                             f"({list(BEYONDMIMIC_INPUTS)} -> {list(BEYONDMIMIC_OUTPUTS)})")
        self.output_names = outputs
        self.obs_dim = int(self.session.get_inputs()[inputs.index("obs")].shape[1])
        self.num_frames = _num_frames(self.path, self.meta)
        self.fps = float(self.meta.get("pmx_fps", CONTROL_FPS))
        self.body_names = list(self.meta["body_names"])
        self.anchor_body = self.meta["anchor_body_name"]
        if self.anchor_body not in self.body_names:
            raise ValueError(f"{self.path}: anchor_body_name {self.anchor_body!r} is not among body_names")
        self.time_step = 0
        self.start_step = 0
        self.ref: dict[str, np.ndarray] = {}

    def run(self, obs: np.ndarray, time_step: float) -> dict[str, np.ndarray]:
        """One run of the graph: every output by name, batch row 0."""
        feeds = {"obs": np.asarray(obs, np.float32).reshape(1, self.obs_dim),
                 "time_step": np.array([[time_step]], np.float32)}
        return {n: v[0] for n, v in zip(self.output_names, self.session.run(self.output_names, feeds))}

    def forward(self, obs: np.ndarray) -> np.ndarray:
        out = self.run(obs, float(self.time_step))
        self.time_step += 1
        self.ref = {k: v for k, v in out.items() if k != "actions"}
        return out["actions"]

    def reset(self, start_step: int = 0) -> None:
        self.start_step = self.time_step = int(start_step)
        self.forward(np.zeros(self.obs_dim, np.float32))

    def reference_table(self) -> dict[str, np.ndarray]:
        """The file's reference outputs at every time step 0 .. T-1, stacked: (T, ...) per output."""
        rows = [self.run(np.zeros(self.obs_dim, np.float32), float(t)) for t in range(self.num_frames)]
        return {k: np.stack([r[k] for r in rows]) for k in rows[0] if k != "actions"}

    def reference_motion(self):
        """The clip as a ``pmx.motion.Motion``: the pelvis pose and joint angles of every step
        through the model's forward kinematics (velocities and foot contacts derived as for a
        Unitree CSV)."""
        if g1.ROOT_BODY not in self.body_names:
            raise ValueError(f"{self.path}: body_names lack {g1.ROOT_BODY!r}: pass the motion file to compare with")
        table = self.reference_table()
        b = self.body_names.index(g1.ROOT_BODY)
        return motion_from_trajectory(table["body_pos_w"][:, b], table["body_quat_w"][:, b], table["joint_pos"],
                                      fps=self.fps, target_fps=None,
                                      metadata={"source_file": str(self.path), "source_format": "beyondmimic_onnx"})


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


@struct.dataclass
class FileReference:
    """The reference of one step as the file outputs it (its ``body_names`` order), in the world."""
    joint_pos: np.ndarray
    joint_vel: np.ndarray
    body_pos_w: np.ndarray
    body_quat_w: np.ndarray


class OnnxObservation:
    """The policy observation a controller builds, term by term in ``observation_names`` order
    (BeyondMimic's names and conventions), from the robot state and the file's reference outputs,
    by the training env's term functions (``pmx.sim.observations``); only the anchor orientation's
    6D is laid out BeyondMimic's way (the first two columns of the rotation matrix, row by row)."""

    SIZES = {"command": 2 * g1.NUM_JOINTS, "motion_anchor_pos_b": 3, "motion_anchor_ori_b": 6,
             "base_lin_vel": 3, "base_ang_vel": 3, "joint_pos": g1.NUM_JOINTS, "joint_vel": g1.NUM_JOINTS,
             "actions": g1.NUM_JOINTS}

    def __init__(self, names, body_names, anchor_body, default_joint_pos, source="the ONNX file"):
        unknown = [n for n in names if n not in self.SIZES]
        if unknown:
            raise ValueError(f"{source}: observation terms {unknown} are not BeyondMimic's policy terms "
                             f"({list(self.SIZES)})")
        self.names = list(names)
        self.ref_anchor = list(body_names).index(anchor_body)
        self.robot_anchor = g1.BODY_NAMES.index(anchor_body)
        self.default = np.asarray(default_joint_pos, np.float64)
        self._bm_6d = np.argsort(sixd_permutation())   # beyondmimic_6d = pmx_6d[_bm_6d]

    def terms(self, view: RobotView, ref: dict, align: Alignment, last_action) -> dict[str, np.ndarray]:
        f64 = lambda k: np.asarray(ref[k], np.float64)  # noqa: E731
        world = FileReference(joint_pos=f64("joint_pos"), joint_vel=f64("joint_vel"),
                              body_pos_w=align.pos_to_world(f64("body_pos_w")),
                              body_quat_w=align.quat_to_world(f64("body_quat_w")))
        ctx = observations.ObsContext(robot=view, ref=world, anchor=self.robot_anchor, tracked=(),
                                      default_joint_pos=self.default, last_action=np.asarray(last_action),
                                      ref_anchor=self.ref_anchor)
        out = {n: np.asarray(observations.OBS_FNS[PMX_TERM_NAMES.get(n, n)](ctx)) for n in self.names}
        if "motion_anchor_ori_b" in out:
            out["motion_anchor_ori_b"] = out["motion_anchor_ori_b"][self._bm_6d]
        return out

    def __call__(self, view, ref, align, last_action) -> np.ndarray:
        t = self.terms(view, ref, align, last_action)
        return np.concatenate([np.asarray(t[n], np.float32).reshape(-1) for n in self.names]).astype(np.float32)


class _OnnxDriver:
    """What ``CpuEvaluator`` reads of a bundle (``meta``, ``act``), served by the ONNX file."""

    def __init__(self, policy: OnnxMotionPolicy, pmx_terms):
        m = policy.meta
        self.policy = policy
        self.source = Path(policy.path)
        self.meta = {"joint_names": list(m["joint_names"]), "default_joint_pos": list(m["default_joint_pos"]),
                     "action_scale": list(m["action_scale"]), "ctrl_dt": float(m.get("pmx_ctrl_dt", env_config.EnvConfig.ctrl_dt)),
                     "observation_terms": list(pmx_terms), "state_estimation": "motion_anchor_pos_b" in pmx_terms,
                     "policy": m.get("pmx_policy", "onnx"), "motion": str(policy.path)}

    def act(self, obs):
        return self.policy.forward(obs)


class OnnxEvaluator(CpuEvaluator):
    """Trials of a BeyondMimic-layout ONNX file on its clip, in CPU MuJoCo (see the module doc)."""

    def __init__(self, onnx_path, motion=None, settings: EvalSettings = EvalSettings(), align: str = "controller"):
        if align not in ALIGN_MODES:
            raise ValueError(f"align must be one of {ALIGN_MODES}, got {align!r}")
        policy = OnnxMotionPolicy(onnx_path)
        m = policy.meta
        if list(m["joint_names"]) != list(g1.JOINT_NAMES):
            raise ValueError(f"{onnx_path}: joint_names are not the G1 29-DoF joints in pmx (MuJoCo) order")
        pmx_terms = [PMX_TERM_NAMES.get(n, n) for n in m["observation_names"]]
        self.obs_builder = OnnxObservation(m["observation_names"], policy.body_names, policy.anchor_body,
                                           m["default_joint_pos"], str(onnx_path))
        if motion is None:
            motion = policy.reference_motion()
        else:
            self._check_motion(policy, motion, onnx_path)
        self.policy = policy
        self.align_mode = align
        self.alignment = Alignment.identity()
        super().__init__(_OnnxDriver(policy, pmx_terms), motion, settings, env_config.default())
        # obs_pmx = obs_bm[index]: the noise pmx draws in its layout, put where BeyondMimic's layout has it
        self._noise_index = beyondmimic_to_pmx_index(self.policy_terms)
        if self._noise_index.shape[0] != policy.obs_dim:
            raise ValueError(f"{onnx_path}: obs has {policy.obs_dim} inputs, the terms {m['observation_names']} "
                             f"{self._noise_index.shape[0]}")
        self._set_gains(m["joint_stiffness"], m["joint_damping"])

    @staticmethod
    def _check_motion(policy: OnnxMotionPolicy, motion, onnx_path) -> None:
        table = policy.reference_table()
        if motion.num_frames != policy.num_frames:
            raise ValueError(f"{onnx_path}: the file's clip has {policy.num_frames} frames, the motion "
                             f"{motion.num_frames}: not the clip it was exported with")
        err = float(np.max(np.abs(np.asarray(motion.joint_pos) - table["joint_pos"])))
        if err > 1e-4:
            raise ValueError(f"{onnx_path}: the motion's joint angles differ from the file's reference by up to "
                             f"{err:.3g} rad: not the clip it was exported with")

    def _set_gains(self, kp, kd) -> None:
        """The controller writes the file's stiffness and damping into the motors' PD loops."""
        m = self.model
        for i in range(m.nu):
            j = g1.JOINT_NAMES.index(m.joint(m.actuator_trnid[i, 0]).name)
            m.actuator_gainprm[i, 0] = kp[j]
            m.actuator_biasprm[i, 1] = -kp[j]
            m.actuator_biasprm[i, 2] = -kd[j]

    def _in_clip_frame(self, view: RobotView) -> RobotView:
        a = self.alignment
        return view.replace(body_pos_w=a.pos_to_clip(view.body_pos_w), body_quat_w=a.quat_to_clip(view.body_quat_w),
                            body_lin_vel_w=a.vec_to_clip(view.body_lin_vel_w),
                            body_ang_vel_w=a.vec_to_clip(view.body_ang_vel_w))

    def _falls(self, view, t):
        """The falls judged in the clip's frame (the reference is the clip's)."""
        return super()._falls(self._in_clip_frame(view), t)

    def _obs(self, view, t, last, noise):
        """The controller's observation; ``noise`` is pmx's noise row of the step (the same draws as
        ``pmx.eval policy``'s trial of the same seed)."""
        if t == 0:   # the controller's reset: a run at time_step 0, then the alignment
            self.policy.reset(0)
            ref = self.policy.ref
            a = self.obs_builder.ref_anchor
            self.alignment = (Alignment.of(view.body_pos_w[self.obs_builder.robot_anchor],
                                           view.body_quat_w[self.obs_builder.robot_anchor],
                                           ref["body_pos_w"][a], ref["body_quat_w"][a])
                              if self.align_mode == "controller" else Alignment.identity())
        obs = self.obs_builder(view, self.policy.ref, self.alignment, np.asarray(last))
        bm_noise = np.empty_like(obs)
        bm_noise[self._noise_index] = noise   # pmx's noise row, put where BeyondMimic's layout has each entry
        return obs + bm_noise

    def run_trial(self, trial: int):
        """``CpuEvaluator.run_trial`` with the robot's record in the clip's frame (inverse alignment)."""
        self.alignment = Alignment.identity()
        robot, fell = super().run_trial(trial)
        a = self.alignment
        robot = dict(robot, body_pos_w=a.pos_to_clip(robot["body_pos_w"]),
                     body_quat_w=a.quat_to_clip(robot["body_quat_w"]),
                     root_lin_vel=a.vec_to_clip(robot["root_lin_vel"]))
        qpos = robot["qpos"].copy()
        qpos[:, :3], qpos[:, 3:7] = a.pos_to_clip(qpos[:, :3]), a.quat_to_clip(qpos[:, 3:7])
        robot["qpos"] = qpos
        return robot, fell
