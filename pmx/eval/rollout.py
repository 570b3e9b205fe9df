"""Sim-to-sim evaluation: a policy bundle driving the G1 in CPU MuJoCo (the C engine, not MJX).

Same scene (``g1_scene`` train variant), actuation (position actuators, the bundle's default pose
and action scale), control rate (4 substeps of 5 ms) and observation pipeline
(``pmx.sim.observations`` terms named in the bundle, built by the tracking env's own ``_obs``) as
training. Falls are ``pmx.sim.terminations.compute_falls`` (anchor height, anchor orientation, end
effector height) or a diverged physics state, exactly as the training terminations.

Trials differ by seed: reference-state initialisation noise (training's reset noise at the first
frame), observation noise (training's) and, optionally, pushes. The first frame of each trial is
the first frame of the motion.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from pmx import rotations as R
from pmx.eval import metrics as M
from pmx.rl.bundle import PolicyBundle
from pmx.sim import config as env_config
from pmx.sim import g1_constants as g1
from pmx.sim import terminations
from pmx.sim.commands import frame_at
from pmx.sim.quantities import RobotView, relative_reference, robot_pressure
from pmx.sim.tracking_env import TrackingEnv


@dataclasses.dataclass(frozen=True)
class EvalSettings:
    trials: int = 20
    seed: int = 0
    init_noise: bool = True
    obs_noise: bool = True
    pushes: bool = False
    push_interval_s: tuple = (1.0, 3.0)
    push_lin_vel: tuple = (0.5, 0.5, 0.2)
    stop_on_fall: bool = True   # False (benchmarks) runs every trial to the end of the motion
    # FCA compares the robot's foot contacts with the reference labels "derived from pressure
    # measurements recorded during human demonstration" (the paper). "human" computes it only for
    # motions whose labels came from the human side (metadata pressure_source "human ...", e.g. a
    # retargeted mat recording) and reports it unavailable otherwise; "any" also accepts labels that
    # pmx derived from the robot reference's foot geometry (the output names the label source).
    fca_labels: str = "human"


def contact_label_source(motion) -> tuple[str, bool]:
    """Where the motion's foot-contact labels come from, and whether they are the human's.

    The retargeter writes ``pressure_source`` "human (mat)" (labels from the human's pressure mat,
    the paper's case) or "human (geometry)" (from the human's own foot heights when no mat was
    recorded); pmx's motion library writes "geometry" when it derived labels from the robot
    reference's feet, which FCA must not be judged against by default."""
    src = str(motion.metadata.get("pressure_source", "unknown"))
    return src, src.startswith("human") or src in ("mat", "file")


def check_bundle(bundle: PolicyBundle, source: str) -> None:
    meta = bundle.meta
    if tuple(meta.get("joint_names", ())) != g1.JOINT_NAMES:
        raise ValueError(f"{source}: the bundle's joints are not the G1 29-DoF joints in pmx order "
                         f"(robot {meta.get('robot')!r}); it was trained for another robot")
    if abs(float(meta.get("ctrl_dt", 0.02)) - 0.02) > 1e-9:
        raise ValueError(f"{source}: control dt {meta.get('ctrl_dt')} differs from the scene's 0.02 s")


class CpuEvaluator:
    """Runs trials of one bundle on one motion (a ``pmx.motion.Motion`` at 50 fps)."""

    def __init__(self, bundle: PolicyBundle, motion, settings: EvalSettings = EvalSettings()):
        check_bundle(bundle, bundle.meta.get("motion", "bundle"))
        if settings.fca_labels not in ("human", "any"):
            raise ValueError(f"fca_labels must be 'human' or 'any', got {settings.fca_labels!r}")
        self.bundle = bundle
        self.settings = settings
        self.label_source, human = contact_label_source(motion)
        self.fca_available = human or settings.fca_labels == "any"
        cfg = env_config.default()
        if not settings.obs_noise:
            cfg = dataclasses.replace(cfg, noise=dataclasses.replace(cfg.noise, enabled=False))
        if not settings.init_noise:
            cfg = env_config.deterministic(cfg)
        cfg = dataclasses.replace(cfg, state_estimation=bool(bundle.meta.get("state_estimation", True)))
        self.env = TrackingEnv(motion, cfg)
        if list(self.env.policy_terms) != list(bundle.meta.get("observation_terms", self.env.policy_terms)):
            raise ValueError("bundle observation terms differ from the environment's")
        self.model = mujoco.MjModel.from_xml_path(str(__import__("pmx.sim.g1_scene", fromlist=["x"]).scene_path("train", cfg.scene)))
        self.data = mujoco.MjData(self.model)
        self.default = np.asarray(bundle.meta["default_joint_pos"], np.float32)
        self.scale = np.asarray(bundle.meta["action_scale"], np.float32)
        self.params = self.env.initial_params()
        self.params = self.params.replace(o_ref=jnp.asarray(bundle.o_ref if bundle.o_ref.shape[0] == self.env.num_frames
                                                             else self.params.o_ref))
        env = self.env
        self._obs = jax.jit(lambda view, f, last, o_ref, o_rob, k: env._obs(
            view, f, jnp.asarray(self.default), last, o_ref, o_rob, k)["state"])
        self._falls = jax.jit(lambda view, f: terminations.compute_falls(
            view, frame_at(env.ref, f), relative_reference(view, frame_at(env.ref, f), env.idx.anchor),
            env.idx.anchor, tuple(int(i) for i in env.idx.end_effectors), env.cfg.terminations)[0])
        self._init = jax.jit(lambda k: env._reference_state(env.mjx_model, k, self.params, frame=0))

    def _view(self) -> RobotView:
        d = self.data
        xpos, xquat = d.xpos[1:].copy(), d.xquat[1:].copy()
        ang = d.cvel[1:, :3]
        lin = d.cvel[1:, 3:] + np.cross(ang, xpos - d.subtree_com[1][None, :])
        q = d.qpos[3:7]
        return RobotView(
            body_pos_w=xpos, body_quat_w=xquat, body_lin_vel_w=lin, body_ang_vel_w=ang.copy(),
            joint_pos=d.qpos[7:].copy(), joint_vel=d.qvel[6:].copy(),
            base_lin_vel_b=R.quat_rotate_inv(q, d.qvel[:3]), base_ang_vel_b=d.qvel[3:6].copy(),
            foot_force=d.sensordata[self.env.idx.touch_adr].copy(),
            undesired_force=np.zeros(()), undesired_count=np.zeros(()))

    def run_trial(self, trial: int) -> dict:
        s, env, m, d = self.settings, self.env, self.model, self.data
        key = jax.random.fold_in(jax.random.PRNGKey(s.seed), trial)
        k_init, key = jax.random.split(key)
        _, qpos, qvel = self._init(k_init)
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:] = np.asarray(qpos), np.asarray(qvel)
        mujoco.mj_forward(m, d)
        rng = np.random.default_rng([s.seed, trial])
        next_push = rng.integers(int(s.push_interval_s[0] / 0.02), int(s.push_interval_s[1] / 0.02) + 1)
        T = env.num_frames
        last = np.zeros(g1.NUM_JOINTS, np.float32)
        pos, quat, jpos, rootv, contact, qpos_log = [], [], [], [], [], []
        o_prev = float(self.params.o_ref[0])
        fell = False
        view = self._view()
        for t in range(T):
            pos.append(view.body_pos_w)
            qpos_log.append(d.qpos.copy())
            quat.append(view.body_quat_w)
            jpos.append(view.joint_pos)
            rootv.append(d.qvel[:3].copy())
            o_rob, c = robot_pressure(view.foot_force, env.cfg.pressure.contact_force, env.cfg.pressure.k)
            contact.append(np.asarray(c))
            if t > 0 and not fell and bool(self._falls(view, t)):
                fell = True
                if s.stop_on_fall:
                    break
            if t == T - 1:
                break
            key, k_obs = jax.random.split(key)
            obs = np.asarray(self._obs(view, t, jnp.asarray(last), self.params.o_ref[t], o_prev if t == 0 else o_rob, k_obs))
            action = self.bundle.act(obs)
            d.ctrl[:] = self.default + self.scale * action
            if s.pushes and t >= next_push:
                d.qvel[:3] += rng.uniform(-np.asarray(s.push_lin_vel), np.asarray(s.push_lin_vel))
                next_push = t + rng.integers(int(s.push_interval_s[0] / 0.02), int(s.push_interval_s[1] / 0.02) + 1)
            for _ in range(env.n_substeps):
                mujoco.mj_step(m, d)
            last = action.astype(np.float32)
            mujoco.mj_kinematics(m, d)   # poses of the new state (mj_step leaves them one substep behind)
            mujoco.mj_comPos(m, d)
            mujoco.mj_comVel(m, d)
            if not (np.isfinite(d.qpos).all() and np.abs(d.qvel).max() < terminations.MAX_ABS_QVEL):
                fell = True
                break   # a diverged state cannot be continued
            view = self._view()
        robot = {"body_pos_w": np.stack(pos), "body_quat_w": np.stack(quat), "joint_pos": np.stack(jpos),
                 "root_lin_vel": np.stack(rootv), "foot_contact": np.stack(contact), "fps": env.fps,
                 "qpos": np.stack(qpos_log)}
        return robot, fell

    def reference(self) -> dict:
        ref = self.env.ref
        return {"body_pos_w": np.asarray(ref.body_pos_w), "joint_pos": np.asarray(ref.joint_pos),
                "root_lin_vel": np.asarray(ref.root_lin_vel_w),
                "foot_contact": np.asarray(ref.foot_contact) if self.fca_available else None,
                "fps": self.env.fps}

    def reference_qpos(self) -> np.ndarray:
        """(T, nq) generalized positions of the reference motion (root pose and joint angles)."""
        ref = self.env.ref
        return np.concatenate([np.asarray(ref.body_pos_w)[:, 0], np.asarray(ref.body_quat_w)[:, 0],
                               np.asarray(ref.joint_pos)], axis=-1)

    def evaluate(self, progress: bool = True, keep_trial: int | None = None) -> dict:
        """Metrics of every trial and their summary; ``keep_trial`` also returns that trial's
        rollout (``out["rollout"]``, with ``qpos`` for videos)."""
        ref = self.reference()
        trials = []
        kept = None
        t0 = time.perf_counter()
        for i in range(self.settings.trials):
            robot, fell = self.run_trial(i)
            if i == keep_trial:
                kept = dict(robot, fell=fell)
            trials.append(M.trial_metrics(robot, ref, fell, n_reference=self.env.num_frames))
            if progress:
                tm = trials[-1]
                print(f"  trial {i + 1:3d}/{self.settings.trials}: {'ok  ' if tm['success'] else 'FAIL'} "
                      f"MC {tm['MC']:.3f} RPE {tm['RPE_raw']:.3f} m  ({time.perf_counter() - t0:.1f} s)", flush=True)
        summary = M.aggregate(trials)
        summary["seconds"] = time.perf_counter() - t0
        summary["contact_labels"] = (self.label_source if self.fca_available
                                     else f"unavailable ({self.label_source}-derived labels; see --fca-labels)")
        out = {"summary": summary, "trials": trials}
        if kept is not None:
            out["rollout"] = kept
        return out
