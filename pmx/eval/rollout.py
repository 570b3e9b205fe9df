"""Sim-to-sim evaluation: a policy bundle driving the G1 in CPU MuJoCo (the C engine, not MJX).

Under the run's own environment settings: the ``EnvConfig`` the bundle records
(``policy.json["env_config"]``, ``bundle_env_config``; a bundle written before bundles recorded it
gets pmx's defaults, with the scene and pressure settings it does record, and a
``BundleConfigWarning`` naming its file). The same scene (``g1_scene`` train variant of the run's
``SceneConfig``), actuation (position actuators, the bundle's default pose and action scale),
control rate (``EnvConfig.ctrl_dt``, its physics substeps) and observation pipeline as training, by
the same functions: the robot's view of the simulator state
(``pmx.sim.quantities.robot_view`` of a ``SimState`` read from ``mujoco.MjData``: base velocities from
the pelvis IMU's velocimeter and gyro, as the env reads them), the observation terms named in the
bundle (``pmx.sim.observations``, jitted once per evaluator) and the reference-state start
(``pmx.sim.reference_state``). No MJX model is built. Falls are
``pmx.sim.terminations.compute_falls`` with BeyondMimic's terms (anchor height, anchor orientation,
end effector height; those psp and beyondmimic train with, and the criterion of SR for every
policy) or a diverged physics state. PBHC's completion ratio (``CR``, its ``ratio_eps.py``) is the
fraction of the clip's frames run before PBHC's terminations (gravity, motion_far held at
``TerminationConfig.motion_far_eval``) would have ended the trial: a trial that falls by
BeyondMimic's terms runs on, unrecorded, until PBHC's end too.

Trials differ by seed: reference-state initialisation noise (training's reset noise at the first
frame), observation noise (training's) and, optionally, pushes: training's push process
(``pmx.sim.randomize.push_schedule``: linear and angular root-velocity kicks at the run's
``RandomizationConfig`` ranges and intervals, drawn from a key of their own, so that a trial with
pushes starts exactly as the same trial without). The run's other randomisation (floor friction,
torso centre of mass, default-pose offsets) is not drawn: the robot is the nominal one. The first
frame of each trial is the first frame of the motion.

The policy observation holds no pressure reference (``pressure_reference`` is a critic term), so
the evaluation reads no o_ref; the robot's foot contacts (FCA) come from its touch sensors
(``robot_pressure``).
"""

from __future__ import annotations

import dataclasses
import functools
import time
import warnings
from typing import Literal

import jax
import mujoco
import numpy as np

from pmx.eval import metrics as M
from pmx.motion.library import clip_hashes
from pmx.rl.bundle import PolicyBundle
from pmx.sim import config as env_config
from pmx.g1 import constants as g1
from pmx.g1 import scene as g1_scene
from pmx.sim import observations, terminations
from pmx.sim.commands import frame_at, motion_ref_from_motion
from pmx.sim.randomize import push_schedule
from pmx.sim.quantities import (RobotView, SceneIndex, relative_reference, robot_pressure, robot_view,
                                sim_state_from_mujoco)
from pmx.sim.reference_state import check_motion, reference_state, soft_joint_range


@dataclasses.dataclass(frozen=True)
class EvalSettings:
    """The trials of an evaluation (``python -m pmx.eval policy|onnx`` expose each field as a flag)."""
    trials: int = 20
    """noisy trials per clip"""
    seed: int = 0
    """seed of the first trial"""
    init_noise: bool = True
    """start from the reference's first frame with training's reset noise (--no-init-noise: exactly at it)"""
    obs_noise: bool = True
    """training's observation noise"""
    pushes: bool = False
    """kick the robot as training does (pmx.sim.randomize: linear and angular kicks at the run's ranges)"""
    stop_on_fall: bool = True
    """end a trial when the robot falls (--no-stop-on-fall, benchmarks: every trial runs to the motion's end)"""
    # FCA compares the robot's foot contacts with the reference labels "derived from pressure
    # measurements recorded during human demonstration" (the paper). "human" computes it only for
    # motions whose labels came from the human side (metadata pressure_source "human ...", e.g. a
    # retargeted mat recording) and reports it unavailable otherwise; "any" also accepts labels that
    # pmx derived from the robot reference's foot geometry (the output names the label source; for an
    # ONNX file's own clip, labels from its foot geometry).
    fca_labels: Literal["human", "any"] = "human"
    """human: FCA only against labels from the human demonstration (the paper); any: also pmx's geometric ones"""
    reference_lag: int = 0
    """feed the policy the reference of frame t - N at step t (frame 0 while t < N; holosoma-inference's client
    feeds N = 1); falls and metrics still compare with frame t (pmx.eval policy only)"""


def contact_label_source(motion) -> tuple[str, bool]:
    """Where the motion's foot-contact labels come from, and whether they are the human's.

    The retargeter writes ``pressure_source`` "human (mat)" (labels from the human's pressure mat,
    the paper's case) or "human (geometry)" (from the human's own foot heights when no mat was
    recorded); pmx's motion library writes "geometry" when it derived labels from the robot
    reference's feet, which FCA must not be judged against by default."""
    src = str(motion.metadata.get("pressure_source", "unknown"))
    return src, src.startswith("human") or src in ("mat", "file")


class BundleConfigWarning(UserWarning):
    """A policy bundle that does not record its run's ``EnvConfig`` (written before bundles did):
    it is evaluated under pmx's defaults, with the scene and pressure settings it records."""


LEGACY_SECTIONS = ("scene", "pressure")   # what policy.json recorded of the EnvConfig before env_config
FROM_BUNDLE = "the bundle's env_config"


def bundle_source(bundle) -> str:
    """The name of a bundle in messages: its policy.json when loaded from one."""
    src = getattr(bundle, "source", None)
    return str(src) if src is not None else f"policy bundle of {bundle.meta.get('motion', '?')}"


def bundle_env_config(bundle) -> tuple[env_config.EnvConfig, str]:
    """The ``EnvConfig`` of the bundle's run and where it came from: ``policy.json["env_config"]``
    (``pmx.sim.config.to_record``; ``FROM_BUNDLE``); for an older bundle without it, pmx's defaults
    with the bundle's recorded ``scene`` and ``pressure`` sections, a ``BundleConfigWarning`` naming
    the bundle's file and a description saying so. ``state_estimation`` is the bundle's."""
    meta, where = bundle.meta, bundle_source(bundle)
    if "env_config" in meta:
        try:
            cfg = env_config.from_record(meta["env_config"])
        except (ValueError, TypeError) as e:
            raise ValueError(f"{where}: env_config: {e}") from None
        how = FROM_BUNDLE
    else:
        cfg = env_config.default()
        kept = [name for name in LEGACY_SECTIONS if name in meta]
        for name in kept:
            try:
                section = env_config.from_record(meta[name], type(getattr(cfg, name)))
            except (ValueError, TypeError) as e:
                raise ValueError(f"{where}: {name}: {e}") from None
            cfg = dataclasses.replace(cfg, **{name: section})
        used = "pmx's defaults" + (f" with the bundle's {' and '.join(kept)} settings" if kept else "")
        how = f"{used} (the bundle records no env_config)"
        warnings.warn(f"{where}: the bundle records no env_config (written before bundles recorded their run's "
                      f"environment settings): evaluating under {used}, i.e. default noise, "
                      f"reset, randomisation, push and termination settings, which may not be the run's",
                      BundleConfigWarning, stacklevel=2)
    return dataclasses.replace(cfg, state_estimation=bool(meta.get("state_estimation", cfg.state_estimation))), how


def check_bundle(bundle: PolicyBundle, source: str, ctrl_dt: float = env_config.EnvConfig.ctrl_dt) -> None:
    meta = bundle.meta
    if tuple(meta.get("joint_names", ())) != g1.JOINT_NAMES:
        raise ValueError(f"{source}: the bundle's joints are not the G1 29-DoF joints in pmx order "
                         f"(robot {meta.get('robot')!r}); it was trained for another robot")
    if abs(float(meta.get("ctrl_dt", ctrl_dt)) - ctrl_dt) > 1e-9:
        raise ValueError(f"{source}: control dt {meta.get('ctrl_dt')} differs from the scene's {ctrl_dt:g} s")


class CpuEvaluator:
    """Runs trials of one bundle on one motion (a ``pmx.motion.Motion`` at the control rate).

    ``cfg``: the run's ``EnvConfig``; by default ``bundle_env_config(bundle)`` (``self.cfg_source``
    says where it came from). The settings' switches turn its noise off (``obs_noise``,
    ``init_noise``) and its pushes on (``pushes``).

    PBHC's actor (``cfg.actor.enabled``): the observation is a frame of proprioceptive terms and the
    frames before it, kept here from step to step (zeros at a trial's start) exactly as the env keeps
    them (``pmx.sim.observations.proprio_*``), with the motion phase t / T of this motion. A bundle
    trained on a motion library also sees its clip's one-hot: ``clip`` (the clip's index, content
    hash or name in the bundle's library, ``bundle_clip``) or, by default, the clip of the motion's
    content hash (else named like the motion's file)."""

    def __init__(self, bundle: PolicyBundle, motion, settings: EvalSettings = EvalSettings(),
                 cfg: env_config.EnvConfig | None = None, clip: int | str | None = None):
        if cfg is None:
            cfg, self.cfg_source = bundle_env_config(bundle)
        else:
            self.cfg_source = "given"
        self.run_cfg = cfg
        check_bundle(bundle, bundle_source(bundle), cfg.ctrl_dt)
        if settings.fca_labels not in ("human", "any"):
            raise ValueError(f"fca_labels must be 'human' or 'any', got {settings.fca_labels!r}")
        if settings.reference_lag < 0:
            raise ValueError(f"--reference-lag must be 0 or more control steps, got {settings.reference_lag}")
        check_motion(motion, cfg.ctrl_dt)
        self.bundle = bundle
        self.settings = settings
        self.label_source, human = contact_label_source(motion)
        self.fca_available = human or settings.fca_labels == "any"
        if not settings.obs_noise:
            cfg = dataclasses.replace(cfg, noise=dataclasses.replace(cfg.noise, enabled=False))
        if not settings.init_noise:
            cfg = env_config.without_reset_noise(cfg)
        self.cfg = cfg = dataclasses.replace(cfg, state_estimation=bool(bundle.meta.get("state_estimation",
                                                                                        cfg.state_estimation)))
        self.proprio = cfg.actor if cfg.actor.enabled else None
        self.policy_terms = (observations.policy_terms(cfg.state_estimation) if self.proprio is None
                             else tuple(cfg.actor.terms))
        if list(self.policy_terms) != list(bundle.meta.get("observation_terms", self.policy_terms)):
            raise ValueError(f"{bundle_source(bundle)}: bundle observation terms {bundle.meta.get('observation_terms')} differ from "
                             f"the environment's {list(self.policy_terms)}")
        self.model = g1_scene.load_model("train", cfg.scene)
        self.data = mujoco.MjData(self.model)
        self.idx = idx = SceneIndex.from_model(self.model)
        self.ref = ref = motion_ref_from_motion(motion)
        self.fps = float(motion.fps)
        self.num_frames = ref.num_frames
        self.n_substeps = cfg.n_substeps
        self.default = np.asarray(bundle.meta["default_joint_pos"], np.float32)
        self.scale = np.asarray(bundle.meta["action_scale"], np.float32)
        soft = soft_joint_range(idx.jnt_range, cfg.rewards.soft_joint_limit_factor)
        self._ref_np = jax.tree_util.tree_map(np.asarray, ref)   # per-step lookups in numpy
        self._ee = tuple(int(i) for i in idx.end_effectors)
        # SR's falls are BeyondMimic's for every policy (the paper's table compares them on one
        # criterion); PBHC's terminations, motion_far held at its evaluation threshold, give CR
        self._sr_falls = dataclasses.replace(cfg.terminations, terms=env_config.BEYONDMIMIC_FALLS)
        self._pbhc_falls = dataclasses.replace(cfg.terminations, terms=env_config.PBHC_FALLS)
        terms, noise = self.policy_terms, cfg.noise
        self.obs_dim = observations.layout(terms)[-1][2]
        self._clip_one_hot = None
        if self.proprio is not None:
            clips = (bundle.meta.get("library") or {}).get("clips", []) or [{"name": "motion"}]
            self.obs_dim = observations.proprio_size(self.proprio, len(clips))
            if observations.clip_one_hot_size(self.proprio, len(clips)):
                self._clip_one_hot = np.eye(len(clips), dtype=np.float32)[bundle_clip(clips, motion, clip,
                                                                                       bundle_source(bundle))]
            self._history = np.zeros((self.proprio.history, observations.frame_size(self.proprio)), np.float32)
        # the few compilations of an evaluator: the reference-state start and a trial's noise table
        self._init = jax.jit(lambda k: reference_state(frame_at(ref, 0), k, cfg.reset, soft))
        self._noise_table = jax.jit(functools.partial(noise_table, terms=terms, noise=noise, n=self.num_frames - 1)
                                    if self.proprio is None else
                                    functools.partial(frame_noise_table, cfg=self.proprio, n=self.num_frames - 1))
        self._push_table = jax.jit(functools.partial(push_schedule, cfg=cfg.randomization, ctrl_dt=cfg.ctrl_dt,
                                                     n=self.num_frames - 1))

    def _frame(self, t: int):
        """Reference frame ``t`` (numpy; the fields of ``pmx.sim.commands.Frame``)."""
        return jax.tree_util.tree_map(lambda a: a[t], self._ref_np)

    # the policy seams (``OnnxEvaluator`` replaces them, with ``obs_dim`` and ``_noise_table``): plain
    # numpy, the training env's functions
    def _obs(self, view: RobotView, t: int, last, noise) -> np.ndarray:
        """The policy observation of step ``t`` (the reference of frame ``t - reference_lag``, at least 0)
        with its noise row (pmx's layout) added; for PBHC's actor the row is the frame's noise and the
        step's frame joins the history."""
        phase = observations.motion_phase(np.float32(t), np.float32(self.num_frames))
        frame = self._frame(max(t - self.settings.reference_lag, 0))
        ctx = observations.context(view, frame, self.idx, self.default, last, phase=phase)
        if self.proprio is None:
            return (observations.build(ctx, self.policy_terms) + noise).astype(np.float32)
        frame = observations.proprio_frame(ctx, self.proprio, noise)
        obs = observations.proprio_obs(frame, self._history, self.proprio, self._clip_one_hot)
        self._history = observations.push_history(self._history, frame)
        return obs.astype(np.float32)

    def _control(self, view: RobotView, t: int, last, noise) -> np.ndarray:
        """Step ``t``'s action, sent to the motors (position targets ``default + scale * action``): the
        policy's observation of ``view`` (``_obs``) through the bundle (``OnnxEvaluator`` drives the
        bundle seam; ``pmx.eval.holosoma_client`` replaces this whole step by holosoma's control loop)."""
        action = self.bundle.act(self._obs(view, t, last, noise))
        self.data.ctrl[:] = self.default + self.scale * action
        return action

    def reset_history(self) -> None:
        """PBHC's actor: no frames before a trial's first step (zeros, as after an env reset)."""
        if self.proprio is not None:
            self._history = np.zeros_like(self._history)

    def _falls(self, view: RobotView, t: int, pbhc: bool = False) -> bool:
        """BeyondMimic's falls (SR, MC) at frame ``t``; ``pbhc``: PBHC's terminations with motion_far
        at ``TerminationConfig.motion_far_eval`` (its evaluation, CR)."""
        f = self._frame(t)
        rel = relative_reference(view, f, self.idx.anchor)
        cfg = self._pbhc_falls if pbhc else self._sr_falls
        return bool(terminations.compute_falls(view, f, rel, self.idx.anchor, self._ee, cfg,
                                               cfg.motion_far_eval if pbhc else None)[0])

    def _view(self) -> RobotView:
        """The robot's view of the current MuJoCo state (float64 numpy), as the env reads MJX's."""
        return robot_view(sim_state_from_mujoco(self.model, self.data), self.idx,
                          self.cfg.rewards.undesired_contact_force)

    def push_kicks(self, trial: int) -> np.ndarray:
        """(T - 1, 6) the root-velocity kicks of trial ``trial``'s control steps (zero rows where
        none; ``pmx.sim.randomize.push_schedule``), from the trial's own push key."""
        if self.num_frames < 2:
            return np.zeros((0, 6))
        return np.asarray(self._push_table(jax.random.fold_in(trial_key(self.settings.seed, trial), PUSH_STREAM)),
                          np.float64)

    def run_trial(self, trial: int) -> dict:
        s, cfg, m, d = self.settings, self.cfg, self.model, self.data
        k_init, key = jax.random.split(trial_key(s.seed, trial))
        qpos, qvel = self._init(k_init)
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:] = np.asarray(qpos), np.asarray(qvel)
        mujoco.mj_forward(m, d)
        kicks = self.push_kicks(trial) if s.pushes else None
        T = self.num_frames
        width = self.obs_dim if self.proprio is None else observations.frame_size(self.proprio)
        noise = (np.asarray(self._noise_table(key)) if cfg.noise.enabled and T > 1
                 else np.zeros((max(T - 1, 0), width), np.float32))
        self.reset_history()
        last = np.zeros(g1.NUM_JOINTS, np.float32)
        pos, quat, jpos, rootv, contact, qpos_log = [], [], [], [], [], []
        fell = False
        pbhc_end = None   # the frame at which PBHC's terminations end the trial (CR); None: never
        view = self._view()
        for t in range(T):
            if not (fell and s.stop_on_fall):   # the record ends at a fall; the trial runs on for CR
                pos.append(view.body_pos_w)
                qpos_log.append(d.qpos.copy())
                quat.append(view.body_quat_w)
                jpos.append(view.joint_pos)
                rootv.append(d.qvel[:3].copy())
                _, c = robot_pressure(view.foot_force, cfg.pressure.contact_force, cfg.pressure.k)
                contact.append(c)
            if t > 0:
                if not fell and self._falls(view, t):
                    fell = True
                if pbhc_end is None and self._falls(view, t, pbhc=True):
                    pbhc_end = t
                if fell and s.stop_on_fall and pbhc_end is not None:
                    break
            if t == T - 1:
                break
            action = self._control(view, t, last, noise[t])
            if kicks is not None:
                d.qvel[:6] += kicks[t]   # the env's push of this step (zero on most steps)
            for _ in range(self.n_substeps):
                mujoco.mj_step(m, d)
            last = action.astype(np.float32)
            mujoco.mj_kinematics(m, d)   # poses of the new state (mj_step leaves them one substep behind)
            mujoco.mj_comPos(m, d)
            mujoco.mj_comVel(m, d)
            if not (np.isfinite(d.qpos).all() and np.abs(d.qvel).max() < terminations.MAX_ABS_QVEL):
                fell = True
                pbhc_end = t if pbhc_end is None else pbhc_end
                break   # a diverged state cannot be continued
            view = self._view()
        robot = {"body_pos_w": np.stack(pos), "body_quat_w": np.stack(quat), "joint_pos": np.stack(jpos),
                 "root_lin_vel": np.stack(rootv), "foot_contact": np.stack(contact), "fps": self.fps,
                 "qpos": np.stack(qpos_log), "pbhc_completed": T if pbhc_end is None else pbhc_end + 1}
        return robot, fell

    def reference(self) -> dict:
        ref = self.ref
        return {"body_pos_w": np.asarray(ref.body_pos_w), "joint_pos": np.asarray(ref.joint_pos),
                "root_lin_vel": np.asarray(ref.root_lin_vel_w),
                "foot_contact": np.asarray(ref.foot_contact) if self.fca_available else None,
                "fps": self.fps}

    def reference_qpos(self) -> np.ndarray:
        """(T, nq) generalized positions of the reference motion (root pose and joint angles)."""
        ref = self.ref
        return np.concatenate([np.asarray(ref.body_pos_w)[:, 0], np.asarray(ref.body_quat_w)[:, 0],
                               np.asarray(ref.joint_pos)], axis=-1)

    def ground_truth_reference(self, motion) -> dict:
        """The reference dict of a second motion of the same clip (e.g. the ground-truth robot motion
        when the policy was given an estimate): same frame count and rate required; its contact labels
        only when they are the human's (or ``fca_labels`` "any")."""
        check_motion(motion, self.cfg.ctrl_dt)
        if motion.num_frames != self.num_frames:
            raise ValueError(f"the ground-truth motion has {motion.num_frames} frames, the reference "
                             f"{self.num_frames}: they must be the same clip at the same rate")
        gt = motion_ref_from_motion(motion)
        _, human = contact_label_source(motion)
        return {"body_pos_w": np.asarray(gt.body_pos_w), "joint_pos": np.asarray(gt.joint_pos),
                "root_lin_vel": np.asarray(gt.root_lin_vel_w),
                "foot_contact": (np.asarray(gt.foot_contact) if human or self.settings.fca_labels == "any"
                                 else None), "fps": self.fps}

    def evaluate(self, progress: bool = True, keep_trial: int | None = None, ground_truth=None) -> dict:
        """Metrics of every trial and their summary; ``keep_trial`` also returns that trial's
        rollout (``out["rollout"]``, with ``qpos`` for videos). ``ground_truth`` (a motion of the same
        clip, ``ground_truth_reference``) adds ``WMPJPE_gt`` (``_raw``: m; the plain value divided by
        the trial's MC) and ``FCA_gt`` (None without human labels) to every trial: the robot judged
        against that motion rather than the reference it followed."""
        ref = self.reference()
        gt_ref = None if ground_truth is None else self.ground_truth_reference(ground_truth)
        trials = []
        kept = None
        t0 = time.perf_counter()
        for i in range(self.settings.trials):
            robot, fell = self.run_trial(i)
            if i == keep_trial:
                kept = dict(robot, fell=fell)
            trials.append(M.trial_metrics(robot, ref, fell, n_reference=self.num_frames))
            if gt_ref is not None:
                g = M.trial_metrics(robot, gt_ref, fell, n_reference=self.num_frames)
                trials[-1].update(WMPJPE_gt_raw=g["WMPJPE_raw"], WMPJPE_gt=g["WMPJPE"], FCA_gt=g["FCA"])
            if progress:
                tm = trials[-1]
                print(f"  trial {i + 1:3d}/{self.settings.trials}: {'ok  ' if tm['success'] else 'FAIL'} "
                      f"MC {tm['MC']:.3f} RPE {tm['RPE_raw']:.3f} m  ({time.perf_counter() - t0:.1f} s)", flush=True)
        summary = M.aggregate(trials)
        summary["seconds"] = time.perf_counter() - t0
        summary["contact_labels"] = (self.label_source if self.fca_available
                                     else f"unavailable ({self.label_source}-derived labels; see --fca-labels)")
        if gt_ref is not None:
            src, human = contact_label_source(ground_truth)
            summary["ground_truth_contact_labels"] = (src if human or self.settings.fca_labels == "any"
                                                      else f"unavailable ({src}-derived labels)")
        out = {"summary": summary, "trials": trials}
        if kept is not None:
            out["rollout"] = kept
        return out



PUSH_STREAM = 1   # a trial's push key: jax.random.fold_in(trial_key, PUSH_STREAM), apart from its other draws


def trial_key(seed: int, trial: int) -> jax.Array:
    """The key of trial ``trial`` (its reset noise, observation noise and pushes derive from it)."""
    return jax.random.fold_in(jax.random.PRNGKey(seed), trial)


def noise_table(key: jax.Array, terms, noise: env_config.NoiseConfig, n: int) -> jax.Array:
    """(n, obs) the observation noise of a trial's n steps (``observations.noise_vector``): step t's
    from the t-th key of ``key, k = jax.random.split(key)`` (one scan, not n dispatches)."""
    def step(k, _):
        k, sub = jax.random.split(k)
        return k, observations.noise_vector(sub, terms, noise)
    return jax.lax.scan(step, key, None, length=n)[1]


def frame_noise_table(key: jax.Array, cfg: env_config.ProprioObsConfig, n: int) -> jax.Array:
    """(n, D) PBHC's frame noise (``observations.frame_noise``) of a trial's n steps, keyed as
    ``noise_table``."""
    def step(k, _):
        k, sub = jax.random.split(k)
        return k, observations.frame_noise(sub, cfg)
    return jax.lax.scan(step, key, None, length=n)[1]


def bundle_clip(clips: list[dict], motion, clip: int | str | tuple[str, ...] | None, where) -> int:
    """The index of the evaluated clip in the bundle's library ``clips`` (its record's entries:
    ``name``, ``sha256``): ``clip`` as an index, or as a key (or keys, tried in order) that is a
    clip's content hash or name; by default the motion's own content hashes
    (``pmx.motion.library.clip_hashes``), then the name of its file (its ``metadata["source"]`` stem)."""
    if isinstance(clip, (int, np.integer)):
        if not 0 <= int(clip) < len(clips):
            raise ValueError(f"{where}: clip {clip} of a library of {len(clips)} clips")
        return int(clip)
    if clip is None:
        clip = (*clip_hashes(motion), str(motion.metadata.get("source", "")).rsplit("/", 1)[-1].rsplit(".", 1)[0])
    keys = (clip,) if isinstance(clip, str) else tuple(clip)
    for key in keys:
        for field in ("sha256", "name"):
            hits = [i for i, c in enumerate(clips) if c.get(field) == key]
            if hits:
                return hits[0]
    names = [c["name"] for c in clips]
    raise ValueError(f"{where}: a PBHC policy of a {len(clips)}-clip library sees its clip's one-hot; the motion "
                     f"({', '.join(map(repr, keys))}) is none of its clips by content hash or name "
                     f"({', '.join(names[:6])}{', ...' if len(names) > 6 else ''}): pass the clip")
