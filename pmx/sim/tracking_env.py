"""G1 motion tracking in MJX with foot-pressure sensing (BeyondMimic + PSP's pressure reward).

A pure-functional, Brax-compatible environment over one motion or a motion library (each world tracks
one clip of the library at a time, drawn at every reset; docs/environment.md, "Motion libraries"): ``reset(model, rng, params)`` and
``step(model, state, action, params)`` act on ONE world and return ``brax.envs.base.State``;
``VecTrackingEnv`` vmaps them over N worlds (per-world randomised models). The task parameters
``params`` (pressure reference o_ref(t), adaptive-sampling statistics, PBHC's tracking factors) come
from outside, so the trainer can update them between iterations; the environment keeps only their
starting values (``initial_params``: o_ref from the motion file's ``pressure_offset``).

Action (29,): joint position targets = default (+ per-episode offset) + action_scale * action.
Observations: ``obs["state"]`` (policy) and ``obs["privileged_state"]`` (critic), term order in
``pmx.sim.observations``. ``state.info`` keys:
  rng, clip (the world's clip of the library, int32), frame (frame index t within that clip),
  start_frame, step, last_action, joint_offset, push_countdown,
  o_robot (o_R), o_ref (value used at this step), foot_contact (robot, (2,) bool), truncation,
  failed (the episode that ended at this step fell), done_frame / done_clip (its last frame and its
  clip),
  episode_return (running), completed_return / completed_length (return and length in steps of the
  episode that ended at this step, 0 elsewhere),
  nan_reset (1 when this world was reset because its physics went non-finite).

Physics: MJX's JAX implementation or MJX-Warp, ``cfg.impl`` (``pmx.sim.physics``, the one place they
differ: the model and a fresh world's data). Under Warp the worlds stepped together share one pool of
contact slots, sized by ``for_worlds`` (``VecTrackingEnv`` calls it with its world count).
"""

from __future__ import annotations

import copy

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import State

from pmx.g1 import constants as g1
from pmx.g1 import scene as g1_scene
from pmx.sim import observations, physics, rewards, terminations
from pmx.motion.format import Motion
from pmx.motion.library import MotionLibrary
from pmx.sim.commands import (MotionRef, TaskParams, clip_table, frame_at, initial_task_params, library_ref,
                              pad_frames, sample_start)
from pmx.sim.config import EnvConfig
from pmx.sim.physics import Physics
from pmx.sim.quantities import SceneIndex, relative_reference, robot_pressure, robot_view
from pmx.sim.randomize import (DELAY_STREAM, action_delay, delayed_action, push_interval, push_step,
                               randomize_model)
from pmx.sim.reference_state import check_motion, reference_state, reset_keys, soft_joint_range


class TrackingEnv:
    """One-world G1 tracking environment over a fixed reference: a ``Motion`` (a one-clip library)
    or a ``MotionLibrary``."""

    def __init__(self, motion: Motion | MotionLibrary, cfg: EnvConfig = EnvConfig(),
                 mj_model: mujoco.MjModel | None = None):
        if isinstance(motion, MotionLibrary):
            library = motion
        else:
            src = str(motion.metadata.get("source", "motion"))
            library = MotionLibrary.single(motion, name=src.rsplit("/", 1)[-1].rsplit(".", 1)[0] or "motion",
                                           source=src)
        for name, m in zip(library.names, library.motions):
            try:
                check_motion(m, cfg.ctrl_dt)
            except ValueError as e:
                raise ValueError(f"clip {name!r}: {e}") from None
        self.library = library
        fps = library.fps
        self.cfg = cfg
        self.fps = fps
        self.mj_model = mj_model if mj_model is not None else g1_scene.load_model("train", cfg.scene)
        # cfg.impl resolved ("auto": the faster one here); a "warp" without Warp installed stops here
        self.physics = Physics.of(self.mj_model, cfg.impl)
        self.impl = self.physics.impl
        self.mjx_model = self.physics.put_model()
        self.idx = SceneIndex.from_model(self.mj_model)
        self.ref: MotionRef = library_ref(library.motions)
        self.num_clips = library.num_clips
        self.clip_frames = np.asarray(library.frame_counts, int)        # (C,)
        self.table = clip_table(self.clip_frames, fps, cfg.sampling)    # the sampler's per-clip constants
        # the motion files' o_ref (C, T_max), padded by each clip's last value: only the starting value
        # of TaskParams.o_ref (initial_params)
        self.num_frames = self.ref.num_frames                           # T_max
        self.o_human = np.stack([pad_frames(np.asarray(m.pressure_offset, np.float32), self.num_frames)
                                 for m in library.motions])
        self.n_substeps = cfg.n_substeps
        self.max_episode_steps = int(round(cfg.terminations.episode_length_s / cfg.ctrl_dt))
        # PBHC's control delay: the most steps an action waits (0: none, no queue in the env state)
        self.max_delay = int(cfg.randomization.action_delay_steps[1]) if cfg.randomization.enabled else 0
        self.default_joint_pos = jnp.asarray([g1.DEFAULT_JOINT_POS[j] for j in g1.JOINT_NAMES], jnp.float32)
        self.action_scale = jnp.asarray([g1.action_scale(j) for j in g1.JOINT_NAMES], jnp.float32)
        self.jnt_soft_range = soft_joint_range(self.idx.jnt_range, cfg.rewards.soft_joint_limit_factor)
        self.critic_terms = observations.CRITIC_TERMS + tuple(cfg.extra_critic_terms)
        # per-term scales of the critic's terms (PBHC's obs_scales, which it applies to actor and critic alike)
        self.critic_scale = (observations.term_scale(self.critic_terms, cfg.critic_scales)
                             if cfg.critic_scales else None)
        # PBHC's actor (cfg.actor.enabled): a frame of proprioceptive terms and its history, which the
        # env state carries (info["obs_history"]); otherwise BeyondMimic's policy terms
        self.proprio = cfg.actor if cfg.actor.enabled else None
        if self.proprio is None:
            self.policy_terms = observations.policy_terms(cfg.state_estimation)
        else:
            self.policy_terms = tuple(cfg.actor.terms)
            self.history_shape = (cfg.actor.history, observations.frame_size(cfg.actor))
            self.clip_one_hot = observations.clip_one_hot_size(cfg.actor, self.num_clips) > 0
        self.adaptive_terms = rewards.adaptive_terms(cfg.rewards, cfg.tracking)
        self._torso_body = self.mj_model.body(g1.ANCHOR_BODY).id

    # ----------------------------------------------------------------------------------- helpers
    @property
    def action_size(self) -> int:
        return g1.NUM_JOINTS

    def initial_params(self) -> TaskParams:
        """The motion's o_ref, empty sampling statistics and (PBHC) the initial tracking factors."""
        params = initial_task_params(self.o_human, self.table, self.cfg.sampling)
        params = params.replace(tracking_sigma=rewards.initial_tracking_sigma(self.cfg.rewards, self.adaptive_terms))
        lc = self.cfg.length_curriculum
        if lc.enabled:   # PBHC's length curriculum: its starting values (pmx.rl.length_curriculum moves them)
            params = params.replace(motion_far=jnp.float32(self.cfg.terminations.motion_far),
                                    penalty_scale=jnp.float32(lc.penalty_start))
        return params

    def _reference_state(self, model, rng, params: TaskParams, frame=None, clip=None):
        """Reference-state initialisation with noise at a sampled (or given) clip and start frame."""
        if frame is None:
            s_clip, frame = sample_start(reset_keys(rng)[0], params, self.table, self.cfg.sampling)
            clip = s_clip if clip is None else clip
        clip = jnp.zeros((), jnp.int32) if clip is None else jnp.asarray(clip, jnp.int32)
        qpos, qvel = reference_state(frame_at(self.ref, frame, clip), rng, self.cfg.reset, self.jnt_soft_range)
        return clip, frame, qpos, qvel

    def policy_layout(self) -> list[tuple[str, int, int]]:
        """(name, start, stop) of the pieces of the policy observation ``obs["state"]``."""
        if self.proprio is None:
            return observations.layout(self.policy_terms)
        return observations.proprio_layout(self.proprio, self.num_clips)

    def _obs(self, view, clip, frame, joint_default, last_action, o_ref, o_robot, rng, history=None):
        """``(obs, history)``: the observations of a step and, for PBHC's actor, the history after it
        (None otherwise). ``history``: (H, D) frames before this step (PBHC's actor only)."""
        phase = observations.motion_phase(frame, self.ref.clip_frames[clip])
        ctx = observations.context(view, frame_at(self.ref, frame, clip), self.idx, joint_default, last_action,
                                   o_ref, o_robot, phase)
        critic = observations.build(ctx, self.critic_terms)
        if self.critic_scale is not None:
            critic = critic * self.critic_scale
        if self.proprio is None:
            return {"state": observations.build(ctx, self.policy_terms, self.cfg.noise, rng),
                    "privileged_state": critic}, None
        cfg = self.proprio
        noise = observations.frame_noise(rng, cfg) if self.cfg.noise.enabled else None
        current = observations.proprio_frame(ctx, cfg, noise)
        one_hot = jax.nn.one_hot(clip, self.num_clips, dtype=jnp.float32) if self.clip_one_hot else None
        return ({"state": observations.proprio_obs(current, history, cfg, one_hot),
                 "privileged_state": jnp.concatenate([critic, history.reshape(-1)])},
                observations.push_history(history, current))

    def for_worlds(self, num_worlds: int) -> "TrackingEnv":
        """This env for ``num_worlds`` worlds stepped together: itself under MJX-JAX, whose worlds
        share nothing; under MJX-Warp a copy whose fresh data has contact room for all of them."""
        phys = self.physics.for_worlds(num_worlds)
        if phys is self.physics:
            return self
        env = copy.copy(self)
        env.physics = phys
        return env

    def _make_data(self, model):
        """A fresh one-world ``mjx.Data`` of the world's ``model`` (``pmx.sim.physics.Physics.make_data``)."""
        return self.physics.make_data(model)

    def _fresh(self, model, rng, params: TaskParams, frame=None, clip=None):
        """Data, obs and per-episode info of a newly initialised world (no physics step)."""
        k_init, k_off, k_push, k_obs, k_next = jax.random.split(rng, 5)
        clip, frame, qpos, qvel = self._reference_state(model, k_init, params, frame, clip)
        rc = self.cfg.randomization
        offset = (jax.random.uniform(k_off, (g1.NUM_JOINTS,), minval=-rc.joint_default_offset,
                                     maxval=rc.joint_default_offset) if rc.enabled else jnp.zeros(g1.NUM_JOINTS))
        joint_default = self.default_joint_pos + offset
        data = self._make_data(model)
        ref = frame_at(self.ref, frame, clip)
        data = data.replace(qpos=qpos, qvel=qvel, ctrl=ref.joint_pos)
        data = physics.kinematics(model, data)
        data = physics.com_pos(model, data)
        view = robot_view(data, self.idx, self.cfg.rewards.undesired_contact_force)
        o_ref = params.o_ref[clip, frame]
        zeros = jnp.zeros(g1.NUM_JOINTS)
        history = None if self.proprio is None else jnp.zeros(self.history_shape, jnp.float32)
        obs, history = self._obs(view, clip, frame, joint_default, zeros, o_ref, o_ref, k_obs, history)
        info = {
            "rng": k_next, "clip": clip, "frame": jnp.asarray(frame, jnp.int32), "start_frame": jnp.asarray(frame, jnp.int32),
            "step": jnp.zeros((), jnp.int32), "last_action": zeros, "joint_offset": offset,
            "push_countdown": push_interval(k_push, self.cfg.randomization, self.cfg.ctrl_dt), "o_robot": o_ref, "o_ref": o_ref,
            "foot_contact": ref.foot_contact,
            "episode_return": jnp.zeros(()),
        }
        if history is not None:
            info["obs_history"] = history
        if self.max_delay:   # PBHC's control delay: this episode's, and the actions before (none yet)
            info["action_delay"] = action_delay(jax.random.fold_in(k_next, DELAY_STREAM), rc)
            info["action_queue"] = jnp.zeros((self.max_delay, g1.NUM_JOINTS), jnp.float32)
        return data, obs, info

    # --------------------------------------------------------------------------------- interface
    def reset(self, model, rng: jax.Array, params: TaskParams, frame=None, clip=None) -> State:
        """A fresh world at a sampled clip and start frame, or at ``frame`` of ``clip`` (default 0)."""
        data, obs, info = self._fresh(model, rng, params, frame, clip)
        info.update({"truncation": jnp.zeros(()), "failed": jnp.zeros((), bool),
                     "done_frame": info["frame"], "done_clip": info["clip"], "completed_return": jnp.zeros(()),
                     "completed_length": jnp.zeros((), jnp.int32),
                     "nan_reset": jnp.zeros(())})
        metrics = self._zero_metrics()
        return State(pipeline_state=data, obs=obs, reward=jnp.zeros(()), done=jnp.zeros(()),
                     metrics=metrics, info=info)

    def _zero_metrics(self):
        m = {f"reward/{k}": jnp.zeros(()) for k, w in self.cfg.rewards.weights.items() if w != 0.0}
        m.update({f"termination/{k}": jnp.zeros(()) for k in self.cfg.terminations.terms})
        m.update({f"error/{k}": jnp.zeros(()) for k in self.adaptive_terms})
        m.update({"termination/time_out": jnp.zeros(()), "termination/nan": jnp.zeros(()),
                  "pressure/o_robot": jnp.zeros(()), "pressure/o_ref": jnp.zeros(()),
                  "pressure/abs_error": jnp.zeros(())})
        return m

    def step(self, model, state: State, action: jax.Array, params: TaskParams) -> State:
        info = state.info
        cfg = self.cfg
        rng, k_push, k_push_t, k_obs, k_reset = jax.random.split(info["rng"], 5)
        data = state.pipeline_state
        joint_default = self.default_joint_pos + info["joint_offset"]
        applied = action
        if self.max_delay:   # the joints get the action of info["action_delay"] steps before
            applied, queue = delayed_action(action, info["action_queue"], info["action_delay"])
        ctrl = joint_default + self.action_scale * applied

        # pushes (root velocity kicks, linear and angular, every 1-3 s: pmx.sim.randomize.push_step)
        if cfg.randomization.enabled:
            kick, countdown = push_step(k_push, k_push_t, info["push_countdown"], cfg.randomization, cfg.ctrl_dt)
            data = data.replace(qvel=data.qvel.at[:6].add(kick))
        else:
            countdown = info["push_countdown"] - 1

        data = data.replace(ctrl=ctrl)
        data = jax.lax.fori_loop(0, self.n_substeps, lambda _, d: physics.step(model, d), data)

        clip = info["clip"]
        frame = info["frame"] + 1
        step = info["step"] + 1
        clip_frames = self.ref.clip_frames[clip]
        ref = frame_at(self.ref, frame, clip)
        view = robot_view(data, self.idx, cfg.rewards.undesired_contact_force)
        rel = relative_reference(view, ref, self.idx.anchor)
        o_robot, contact = robot_pressure(view.foot_force, cfg.pressure.contact_force, cfg.pressure.k)
        o_ref = params.o_ref[clip, jnp.clip(frame, 0, clip_frames - 1)]
        tracked = tuple(int(i) for i in self.idx.tracked)
        fell, term_flags = terminations.compute_falls(view, ref, rel, self.idx.anchor,
                                                      tuple(int(i) for i in self.idx.end_effectors),
                                                      cfg.terminations, params.motion_far)
        rctx = rewards.RewardContext(robot=view, ref=ref, rel=rel, anchor=self.idx.anchor, tracked=tracked,
                                     action=action, last_action=info["last_action"],
                                     jnt_soft_range=self.jnt_soft_range, o_robot=o_robot, o_ref=o_ref,
                                     feet=tuple(int(i) for i in self.idx.feet), foot_contact=contact,
                                     tracking_sigma=params.tracking_sigma, terminated=fell,
                                     penalty_scale=params.penalty_scale,
                                     penalty_terms=tuple(cfg.length_curriculum.penalty_terms))
        reward, reward_terms = rewards.compute_rewards(rctx, cfg.rewards, cfg.ctrl_dt)
        reward_terms.update(rewards.tracking_errors(rctx, self.adaptive_terms))
        finite = terminations.physics_ok(data) & jnp.isfinite(reward)
        time_out = (frame >= clip_frames - 1) | (step >= self.max_episode_steps)   # the world's clip ends
        failed = fell | ~finite
        done = failed | time_out
        reward = jnp.where(finite, reward, 0.0)
        episode_return = info["episode_return"] + reward

        obs, history = self._obs(view, clip, frame, joint_default, action, o_ref, o_robot, k_obs,
                                 info.get("obs_history"))
        new_info = dict(info, rng=rng, frame=frame, step=step, last_action=action,
                        push_countdown=countdown, o_robot=o_robot, o_ref=o_ref, foot_contact=contact,
                        episode_return=episode_return)
        if history is not None:
            new_info["obs_history"] = history
        if self.max_delay:
            new_info["action_queue"] = queue

        # auto-reset: a fresh reference-state initialisation replaces finished worlds
        r_data, r_obs, r_info = self._fresh(model, k_reset, params)
        pick = lambda a, b: jax.tree_util.tree_map(lambda x, y: jnp.where(done, x, y), a, b)  # noqa: E731
        # mjx.Data.where: for MJX-JAX the same per-leaf where as ``pick``; MJX-Warp's contact arrays,
        # shared by all worlds, are kept rather than merged
        data = data.where(done, r_data)
        obs = pick(r_obs, obs)
        new_info = pick(dict(r_info, rng=rng), {k: new_info[k] for k in r_info})
        new_info.update({
            "truncation": (time_out & ~failed).astype(jnp.float32),
            "failed": failed, "done_frame": frame, "done_clip": clip, "completed_return": jnp.where(done, episode_return, 0.0),
            "completed_length": jnp.where(done, step, 0),
            "nan_reset": (~finite).astype(jnp.float32),
        })
        metrics = dict(reward_terms)
        metrics.update(term_flags)
        metrics.update({"termination/time_out": (time_out & ~failed).astype(jnp.float32),
                        "termination/nan": (~finite).astype(jnp.float32),
                        "pressure/o_robot": o_robot, "pressure/o_ref": o_ref,
                        "pressure/abs_error": jnp.abs(o_robot - o_ref)})
        metrics = {k: jnp.where(finite, v, 0.0) if k != "termination/nan" else v for k, v in metrics.items()}
        return State(pipeline_state=data, obs=obs, reward=reward, done=done.astype(jnp.float32),
                     metrics=metrics, info=new_info)


class VecTrackingEnv:
    """N worlds of a ``TrackingEnv`` under ``vmap``; each world may have its own randomised model.
    ``reset(rng, params)`` / ``step(state, action, params)`` act on the batch; jit them once."""

    def __init__(self, env: TrackingEnv, num_envs: int, rng: jax.Array | None = None):
        self.env = env.for_worlds(num_envs)
        self.num_envs = num_envs
        rc = env.cfg.randomization
        if rc.enabled:
            rng = jax.random.PRNGKey(0) if rng is None else rng
            self.model, self.model_axes = randomize_model(env.mjx_model, rng, num_envs, rc, env._torso_body)
        else:
            self.model, self.model_axes = env.mjx_model, None

    def reset(self, rng: jax.Array, params: TaskParams, frames: jax.Array | None = None,
              clips: jax.Array | None = None) -> State:
        """Reset every world; its clip and start frame are sampled (adaptive sampling) unless
        ``frames`` (N,) gives one per world (e.g. all 0 to evaluate whole clips in MJX), in the clips
        ``clips`` (N,) (default clip 0)."""
        keys = jax.random.split(rng, self.num_envs)
        if frames is None:
            if clips is not None:
                raise ValueError("clips without frames: give the start frame of each world too")
            return jax.vmap(self.env.reset, in_axes=(self.model_axes, 0, None))(self.model, keys, params)
        frames = jnp.asarray(frames, jnp.int32)
        clips = jnp.zeros((self.num_envs,), jnp.int32) if clips is None else jnp.asarray(clips, jnp.int32)
        for name, a in (("frames", frames), ("clips", clips)):
            if a.shape != (self.num_envs,):
                raise ValueError(f"{name} must have shape ({self.num_envs},), got {a.shape}")
        return jax.vmap(self.env.reset, in_axes=(self.model_axes, 0, None, 0, 0))(self.model, keys, params,
                                                                                  frames, clips)

    def step(self, state: State, action: jax.Array, params: TaskParams) -> State:
        return jax.vmap(self.env.step, in_axes=(self.model_axes, 0, 0, None))(self.model, state, action, params)

    def bind(self, params: TaskParams) -> "BoundEnv":
        return BoundEnv(self, params)


class BoundEnv:
    """``step(state, action)`` with the task parameters fixed (what Brax's acting helpers call)."""

    def __init__(self, venv: VecTrackingEnv, params: TaskParams):
        self.venv, self.params = venv, params

    def reset(self, rng):
        return self.venv.reset(rng, self.params)

    def step(self, state, action):
        return self.venv.step(state, action, self.params)
