"""A holosoma-layout ONNX file (``python -m pmx.rl.onnx_export RUN --format holosoma``) driven by
holosoma-inference's own robot-side client, ``WholeBodyTrackingPolicy`` (holosoma-inference 0.1.3,
``policies/wbt.py``), against the G1 in CPU MuJoCo: ``python -m pmx.eval onnx --client holosoma``.

Needs the optional extra (``pip install -e '.[holosoma]'``: holosoma-inference without the Unitree
SDK). Everything between the robot's state and its motor commands is holosoma's: its config preset
``g1-29dof-wbt`` (joint order, default pose, the stiff-hold pose), its metadata loader (``kp`` /
``kd``, ``action_scale``, ``robot_urdf`` for Pinocchio kinematics of the anchor), its observation
(terms sorted by name, yaw offsets at the start removed, the reference of its previous run), its
clip clock (``time_step`` + 1 per control step), its action clipping and scaling. pmx supplies:

- ``MujocoRobot``: the SDK interface (holosoma's ``BaseInterface``, what ``UnitreeInterface`` is on
  the robot) over a ``mujoco.MjData``: ``get_low_state`` reads what the G1's low-level state holds
  (the pelvis IMU's orientation and gyro, the joint encoders in holosoma's joint order; zero base
  position and linear velocity, as ``UnitreeInterface`` reports them) and ``send_low_command``
  writes the joint targets and the PD gains (``kp`` / ``kd`` times ``kp_level`` / ``kd_level``) into
  the scene's position actuators, the motors' PD loop;
- ``Operator``: the input provider (holosoma's ``injected`` source) through which the evaluator
  presses START and START_MOTION_CLIP, as the keyboard or joystick would;
- ``HolosomaClient``: ``WholeBodyTrackingPolicy`` with its SDK factory replaced by that interface (its
  one override) and ``cycle``, one pass of ``BasePolicy.run``'s loop without the rate limiter.

``HolosomaEvaluator`` runs ``pmx.eval onnx``'s trials through it (``OnnxEvaluator``: the same
seeded starts, pushes, falls, metrics, the clip from the file's outputs, the controller alignment
for judging), with the observation noise of ``pmx.eval policy`` (the same draws) added to the
``obs`` holosoma feeds its ONNX session.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import zmq
from holosoma_inference.config.config_values.inference import g1_29dof_wbt
from holosoma_inference.inputs.api.commands import StateCommand
from holosoma_inference.policies.wbt import WholeBodyTrackingPolicy
from holosoma_inference.sdk.base.base_interface import BaseInterface
from loguru import logger

from pmx.eval.onnx_rollout import Alignment, OnnxEvaluator, set_position_gains
from pmx.eval.rollout import EvalSettings
from pmx.g1 import constants as g1
from pmx.sim.quantities import SceneIndex

PRESET = "g1-29dof-wbt"   # holosoma's inference preset for the G1's whole-body tracking
REFERENCE_LAG = 1         # holosoma feeds the reference of its previous run: frame k - 1 at step k


class MujocoRobot(BaseInterface):
    """holosoma's SDK interface over a MuJoCo G1 (see the module doc). Joints are matched by name
    (holosoma's ``robot_config.dof_names`` against the model's actuated joints)."""

    kp_level = 1.0   # the gain scales holosoma's KP_UP / KP_DOWN commands set (BaseInterface's properties)
    kd_level = 1.0

    def __init__(self, robot_config, model: mujoco.MjModel, data: mujoco.MjData):
        super().__init__(robot_config, use_joystick=False)
        self.model, self.data = model, data
        names = list(robot_config.dof_names)
        act = {model.joint(int(model.actuator_trnid[a, 0])).name: a for a in range(model.nu)}
        missing = [n for n in names if n not in act]
        if missing or len(names) != model.nu:
            raise ValueError(f"holosoma's {robot_config.robot_type} joints {missing or names} are not the model's "
                             f"{model.nu} actuated joints")
        self.actuators = np.array([act[n] for n in names])
        joints = [int(model.actuator_trnid[a, 0]) for a in self.actuators]
        self.qpos_adr = np.array([int(model.jnt_qposadr[j]) for j in joints])
        self.dof_adr = np.array([int(model.jnt_dofadr[j]) for j in joints])
        self.imu_site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, g1.IMU_SITE)
        self.gyro_adr = SceneIndex.from_model(model).gyro_adr
        self.commands = 0

    def get_low_state(self) -> np.ndarray:
        """(1, 3 + 4 + N + 3 + 3 + N): base position (0), IMU orientation (w x y z), joint positions,
        base linear velocity (0), IMU gyro, joint velocities (holosoma's joint order)."""
        d = self.data
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, d.site_xmat[self.imu_site])
        gyro = d.sensordata[self.gyro_adr:self.gyro_adr + 3]
        return np.concatenate([np.zeros(3), quat, d.qpos[self.qpos_adr], np.zeros(3), gyro,
                               d.qvel[self.dof_adr]]).reshape(1, -1)

    def send_low_command(self, cmd_q, cmd_dq, cmd_tau, dof_pos_latest=None, kp_override=None, kd_override=None):
        """Joint targets and PD gains into the position actuators (``tau = kp (q* - q) - kd dq``)."""
        if np.any(np.asarray(cmd_dq) != 0) or np.any(np.asarray(cmd_tau) != 0):
            raise NotImplementedError("MujocoRobot: velocity targets and feed-forward torques are not modelled "
                                      "(the position actuators' PD has q* only)")
        kp = np.asarray(self.robot_config.motor_kp if kp_override is None else kp_override, np.float64)
        kd = np.asarray(self.robot_config.motor_kd if kd_override is None else kd_override, np.float64)
        kp_full, kd_full = np.zeros(self.model.nu), np.zeros(self.model.nu)
        kp_full[self.actuators], kd_full[self.actuators] = kp * self.kp_level, kd * self.kd_level
        set_position_gains(self.model, kp_full, kd_full)
        self.data.ctrl[self.actuators] = cmd_q
        self.commands += 1

    def get_joystick_msg(self):
        return None

    def get_joystick_key(self, wc_msg=None):
        return None


class Operator:
    """holosoma's input provider (velocity and state commands, the ``injected`` source): the
    commands pressed since the last poll; no velocity commands (whole-body tracking takes none)."""

    def __init__(self):
        self.pressed: list[StateCommand] = []

    def start(self) -> None:
        pass

    def poll_velocity(self):
        return None

    def zero(self) -> None:
        pass

    def poll_commands(self) -> list[StateCommand]:
        out, self.pressed = self.pressed, []
        return out


def client_config(onnx_path):
    """holosoma's ``g1-29dof-wbt`` preset with the file as its model, the injected inputs and no
    stiff-hold prompt (nothing else changed; no secondary policy)."""
    task = dataclasses.replace(g1_29dof_wbt.task, model_path=str(onnx_path), velocity_input="injected",
                               state_input="injected", skip_stiff_prompt=True)
    return dataclasses.replace(g1_29dof_wbt, task=task, secondary=None)


class HolosomaClient(WholeBodyTrackingPolicy):
    """holosoma's ``WholeBodyTrackingPolicy`` on ``robot`` (a ``MujocoRobot``) instead of the SDK's
    interface, commanded by an ``Operator``."""

    def __init__(self, config, robot: MujocoRobot, verbose: bool = False):
        self._robot = robot
        self.operator = Operator()
        self._injected_velocity_input = self._injected_command_provider = self.operator
        self.verbose = verbose   # False: holosoma's log lines of each cycle (a debug line per step) dropped
        super().__init__(config)
        # holosoma's sim-time clock, a ZeroMQ subscriber to a simulator's clock, is read only with use_sim_time
        # (off: the clip advances one frame per control step). Closed here: garbage-collected with its socket
        # open, its context would block for ever in zmq_ctx_term. Its reset() sees no socket and does nothing.
        if config.task.use_sim_time:
            raise ValueError("HolosomaClient steps the clip by control steps: task.use_sim_time must be off")
        clock = self.timestep_util._clock._clock_sub
        clock.socket.setsockopt(zmq.LINGER, 0)
        clock.close()
        clock.socket = clock.context = None

    def _init_communication_components(self):
        self.interface = self._robot   # holosoma: create_interface(robot_config, ...) from its SDK registry

    def cycle(self) -> None:
        """One pass of ``BasePolicy.run``'s loop: the pressed commands dispatched, then ``policy_action``
        (read the state, run the policy, send the command)."""
        if not self.verbose:
            logger.disable("holosoma_inference")
        try:
            for cmd in self._command_provider.poll_commands():
                self._dispatch_command(cmd)
            self.policy_action()
        finally:
            logger.enable("holosoma_inference")

    def restart(self) -> None:
        """As a freshly started client (its policy re-activated: last action 0, the clip at
        ``motion_start_timestep``, stiff hold), then START and START_MOTION_CLIP pressed: they take
        effect at the next ``cycle`` (the robot's yaw at that moment is holosoma's yaw offset)."""
        self._activate_policy(0, announce=False)
        self.operator.pressed += [StateCommand.START, StateCommand.START_MOTION_CLIP]

    def action(self) -> np.ndarray:
        """The last action (holosoma's order; the ``actions`` output, clipped to +-100 as holosoma does)."""
        return np.asarray(self.last_policy_action, np.float32).reshape(-1)


def make_client(onnx_path, model: mujoco.MjModel, data: mujoco.MjData, add_noise=None) -> HolosomaClient:
    """A ``HolosomaClient`` of the file on the model's state. ``add_noise``: a function of the ``obs``
    holosoma built, returning what its ONNX session is fed (the evaluator's observation noise)."""
    config = client_config(onnx_path)
    client = HolosomaClient(config, MujocoRobot(config.robot, model, data))
    if add_noise is not None:
        run = client.policy

        def noisy(feed):
            return run(dict(feed, obs=add_noise(feed["obs"])))
        client.policy = noisy
        for state in client._policy_states:   # what _activate_policy restores
            state["policy_callable"] = noisy
    return client


class HolosomaEvaluator(OnnxEvaluator):
    """``pmx.eval onnx``'s trials with holosoma's client in the loop: each control step is one
    ``HolosomaClient.cycle`` on the evaluator's MuJoCo state (the observation, the action and the
    motor command are holosoma's; the evaluator only adds its noise row to the ``obs`` fed to the
    file). Each trial restarts the client at the trial's first state. Judged as ``OnnxEvaluator``
    judges (``align``: the controller alignment by default)."""

    def __init__(self, onnx_path, motion=None, settings: EvalSettings = EvalSettings(), align="controller",
                 cfg=None, bundle=None):
        super().__init__(onnx_path, motion, settings, align=align, base_velocity="imu", reset_action="zero",
                         cfg=cfg, bundle=bundle)
        if self.policy.meta.get("pmx_format") != "holosoma":
            raise ValueError(f"{onnx_path}: not a holosoma-layout file (python -m pmx.rl.onnx_export RUN --format "
                             f"holosoma); its pmx_format is {self.policy.meta.get('pmx_format')!r}")
        self._noise_row = np.zeros(self.obs_dim, np.float32)
        self.client = make_client(onnx_path, self.model, self.data, add_noise=lambda obs: obs + self._noise_row)
        default = np.asarray(self.client.default_dof_angles, np.float64)
        if not np.allclose(self.joints.to_robot(np.asarray(self.policy.meta["default_joint_pos"])),
                           self.joints.to_robot(default), atol=1e-6):
            raise ValueError(f"{onnx_path}: default_joint_pos differs from holosoma's {PRESET} default_dof_angles, "
                             f"which its client uses")
        if self.policy.joint_names != list(self.client.dof_names):
            raise ValueError(f"{onnx_path}: joint_names are not holosoma's {PRESET} dof_names, the order its client "
                             f"feeds and commands")

    def _control(self, view, t, last, noise):
        """Step ``t`` through holosoma's client (``view`` and ``last`` are the bundle path's: unused)."""
        if t == 0:
            self.client.restart()
            ref, d = self.policy.run(np.zeros(self.obs_dim, np.float32), 0.0), self.data
            a, ra = self.obs_builder.robot_anchor, self.obs_builder.ref_anchor
            self.alignment = (Alignment.of(d.xpos[a], d.xquat[a], ref["body_pos_w"][ra], ref["body_quat_w"][ra])
                              if self.align_mode == "controller" else Alignment.identity())
        self._noise_row = np.asarray(noise, np.float32)[self.obs_builder.file_index]
        self.client.cycle()
        return self.joints.to_robot(self.client.action())

    def evaluate(self, progress: bool = True, keep_trial: int | None = None, ground_truth=None) -> dict:
        out = super().evaluate(progress, keep_trial, ground_truth)
        out["summary"].update(client=f"holosoma-inference {PRESET} WholeBodyTrackingPolicy", reference_lag=REFERENCE_LAG,
                              base_velocity="imu", reset_action="zero")
        return out


def agreement_actor(onnx_path, ev):
    """For ``pmx.eval.onnx_rollout.action_agreement``: ``(t, last) -> action`` (robot order) of holosoma's
    client on the evaluator's current state, its last action set to ``last`` (the bundle's) first."""
    client = make_client(onnx_path, ev.model, ev.data)
    to_robot = client.interface.actuators   # holosoma's joint i drives actuator actuators[i]
    order = np.argsort(to_robot)

    def act(t, last):
        if t == 0:
            client.restart()
        client.last_policy_action = np.asarray(last, np.float64)[to_robot].reshape(1, -1)
        client.cycle()
        return client.action()[order]
    return act
