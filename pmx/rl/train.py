"""The PSP / BeyondMimic PPO loop: one jitted training iteration (rollout under ``scan``, the pressure
curriculum and adaptive-sampling updates, observation statistics, PPO epochs over minibatches with
a KL-adaptive learning rate). Brax provides the networks, the running statistics and the acting
step; the update is rsl_rl's (``PPOConfig.advantage = "gae"``: GAE once over the rollout,
``pmx.rl.advantages``, ``pmx.rl.losses.compute_rsl_rl_loss``) or Brax's ``compute_ppo_loss``
(``"brax"``). The loop is ours because the curriculum acts between iterations. The host only logs
and checkpoints.

Each value that the reward reads and training changes has one owner in ``TrainingState``: o_ref
(C, T) is ``curriculum.o_ref`` (the pressure curriculum moves it), the tracking factors are
``tracking.sigma`` (PBHC), the adaptive-sampling statistics are ``bin_failed`` (C, n_bins) and
``clip_failed`` (C,) (C clips of the motion library, 1 for a single motion). The environment gets
them as ``TaskParams``, built from the owners at the start of each rollout (``task_params``)
and never stored, so nothing is copied back and a checkpoint holds each value once."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax
from brax.training import acting
from brax.training.agents.ppo import losses as ppo_losses
from brax.training.agents.ppo import networks as ppo_networks
from brax.training.acme import running_statistics
from brax.envs.base import State
from flax import struct

from pmx.rl import adaptive_tracking as adapt
from pmx.rl import advantages
from pmx.rl import length_curriculum as lengthcur
from pmx.rl import curriculum as cur
from pmx.rl import losses as vec_losses
from pmx.rl.networks import init_normalizer, make_networks
from pmx.rl.ppo_config import PPOConfig
from pmx.rl.sharding import env_mesh, replicated, state_shardings
from pmx.run.checkpoint import CheckpointError
from pmx.sim import commands, rewards
from pmx.sim.tracking_env import BoundEnv, TrackingEnv, VecTrackingEnv

NORMALIZER_STD_MIN = 1e-2   # as rsl_rl's eps: an observation that barely varies is not blown up 1e6-fold
EXTRA_FIELDS = ("truncation", "done_frame", "done_clip", "completed_return", "completed_length", "failed",
                "nan_reset")


@struct.dataclass
class TrainingState:
    params: ppo_losses.PPONetworkParams
    opt_state: optax.OptState
    normalizer: running_statistics.RunningStatisticsState
    env_state: State
    bin_failed: jax.Array               # (C, n_bins) adaptive-sampling failure statistics per clip
    curriculum: cur.CurriculumState     # owns o_ref, the pressure reference the reward reads
    rng: jax.Array
    iteration: jax.Array
    learning_rate: jax.Array
    # PBHC's adaptive tracking factors, owner of the sigma the reward reads (empty, no leaves, for
    # fixed-factor runs)
    tracking: adapt.AdaptiveTrackingState = None
    clip_failed: jax.Array = None       # (C,) EMA of each clip's failure rate (the clip draw)
    # PBHC's length curriculum, owner of the motion_far threshold and the penalty scale the env reads
    # (empty, no leaves, when off)
    length_curriculum: lengthcur.LengthCurriculumState = None


def task_params(ts: TrainingState) -> commands.TaskParams:
    """The environment's ``TaskParams`` of a training state: views of the owned arrays, no copies."""
    lc = ts.length_curriculum.values if ts.length_curriculum is not None else {}
    return commands.TaskParams(o_ref=ts.curriculum.o_ref, bin_failed=ts.bin_failed,
                               tracking_sigma=dict(ts.tracking.sigma), clip_failed=ts.clip_failed,
                               motion_far=lc.get("motion_far"), penalty_scale=lc.get("penalty_scale"))


# Checkpoints written before o_ref had one owner also stored the environment's TaskParams
# (``.task.o_ref``, ``.task.bin_failed``, ``.task.tracking_sigma[name]``): o_ref and the factors as
# copies of ``.curriculum.o_ref`` and ``.tracking.sigma``, bin_failed now at ``.bin_failed``.
OLD_TASK_PREFIX = ".task."


def migrate_checkpoint(stored: dict, where) -> dict:
    """The flat arrays of a checkpoint (``Checkpointer.restore``'s ``migrate``) in this layout. An
    older checkpoint's ``.task`` copies are dropped after checking that they equal their owners (a
    ``CheckpointError`` naming ``where`` and the array otherwise); its ``.task.bin_failed`` becomes
    ``.bin_failed``. A single-clip checkpoint written before motion libraries gets the clip axis
    (``migrate_single_clip``). A checkpoint of this layout is returned as it is."""
    return migrate_single_clip(_migrate_task_params(stored, where))


# the worlds' clip index and the clip of their last transition (motion libraries)
CLIP_INFO_KEYS = (".env_state.info['clip']", ".env_state.info['done_clip']")


def migrate_single_clip(stored: dict) -> dict:
    """A checkpoint written before motion libraries (one clip: ``.curriculum.o_ref`` / ``o_human``
    (T,), ``.bin_failed`` (n_bins,), no clip state) as the one-clip library it is: o_ref, o_human
    and bin_failed get a leading clip axis of 1, ``.clip_failed`` is the zero (1,) it starts as (it
    does not enter a one-clip draw) and every world's clip (``info['clip']``, ``info['done_clip']``)
    is 0. The records (N, T) keep their layout. Returned as it is when it already has a clip axis."""
    o_ref = stored.get(".curriculum.o_ref")
    if o_ref is None or np.ndim(o_ref) != 1:
        return stored
    out = dict(stored)
    for k in (".curriculum.o_ref", ".curriculum.o_human", ".bin_failed"):
        if k in out:
            out[k] = np.asarray(out[k])[None]
    out.setdefault(".clip_failed", np.zeros((1,), np.float32))
    n = np.shape(stored.get(".env_state.info['frame']", np.zeros(0)))
    for k in CLIP_INFO_KEYS:
        out.setdefault(k, np.zeros(n, np.int32))
    return out


def _migrate_task_params(stored: dict, where) -> dict:
    if not any(k.startswith(OLD_TASK_PREFIX) for k in stored):
        return stored
    out = {k: v for k, v in stored.items() if not k.startswith(OLD_TASK_PREFIX)}
    owners = {".task.o_ref": ".curriculum.o_ref"}
    owners.update({k: ".tracking.sigma" + k[len(".task.tracking_sigma"):]
                   for k in stored if k.startswith(".task.tracking_sigma")})
    for old, owner in owners.items():
        if old not in stored:
            continue
        if owner not in stored or not np.array_equal(np.asarray(stored[old]), np.asarray(stored[owner])):
            raise CheckpointError(f"{where}: checkpoint of the older layout (TaskParams stored in the training "
                                  f"state) whose {old} is not a copy of {owner}; this version keeps only {owner}, "
                                  f"so the checkpoint cannot be resumed")
    if ".task.bin_failed" in stored:
        out[".bin_failed"] = stored[".task.bin_failed"]
    unknown = sorted(k for k in stored if k.startswith(OLD_TASK_PREFIX)
                     and k != ".task.bin_failed" and k not in owners)
    if unknown:
        raise CheckpointError(f"{where}: checkpoint of the older layout (TaskParams stored in the training state) "
                              f"with arrays this version has no place for: {unknown[:5]}")
    return out


def restore(ckpt, template: TrainingState, step: int | None = None):
    """``(state, step)`` of a checkpoint of this or the older layout (``migrate_checkpoint``)."""
    return ckpt.restore(template, step, migrate=migrate_checkpoint)


def resume(ckpt, template: TrainingState, report=None):
    """``(state, step, damaged)``: the newest intact checkpoint of this or the older layout, the
    damaged newer ones set aside and reported (``Checkpointer.resume``)."""
    return ckpt.resume(template, migrate=migrate_checkpoint, report=report)


def strong_types(tree):
    """Every leaf with a fixed (non-weak) dtype. The training state must have the same abstract
    types going in and out of the jitted iteration, or the second call compiles it again (measured
    on the H200: 55 s). Brax's ``std_param`` starts weak-typed and ``running_statistics.update``
    returns a weak ``std_eps``."""
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=jnp.result_type(x)), tree)


def make_optimizer(cfg: PPOConfig):
    """Adam after a gradient-norm clip at ``cfg.max_grad_norm``, the learning rate a hyperparameter
    (the KL-adaptive rule sets it). ``grad_clip="per_network"`` clips the policy's and the value's
    gradients each by its own norm: PBHC's two Adams (actor and critic, each with its clip, their
    rates set by the same rule from the same start, so always equal) are this one Adam, Adam being
    elementwise (tested against two)."""
    clip = optax.clip_by_global_norm(cfg.max_grad_norm)
    if cfg.grad_clip == "per_network":
        clip = per_network(clip)
    return optax.inject_hyperparams(lambda learning_rate: optax.chain(clip, optax.adam(learning_rate)))(
        learning_rate=cfg.learning_rate)


def per_network(tx: optax.GradientTransformation) -> optax.GradientTransformation:
    """The stateless ``tx`` applied to the ``policy`` and the ``value`` part of a
    ``PPONetworkParams`` update separately."""
    def update(updates, state, params=None):
        return updates.replace(policy=tx.update(updates.policy, state)[0], value=tx.update(updates.value, state)[0]), state
    return optax.GradientTransformation(tx.init, update)


class Trainer:
    """Builds the networks, the optimiser and the jitted iteration for one env and one config."""

    def __init__(self, env: TrackingEnv, ppo: PPOConfig, curriculum_cfg: cur.CurriculumConfig):
        self.env = env
        self.cfg = ppo
        self.curriculum_cfg = curriculum_cfg
        self.venv = VecTrackingEnv(env, ppo.num_envs, jax.random.PRNGKey(ppo.seed + 1))
        obs = jax.eval_shape(lambda k: env.reset(env.mjx_model, k, env.initial_params()), jax.random.PRNGKey(0)).obs
        self.obs_sizes = {k: int(v.shape[-1]) for k, v in obs.items()}
        # PBHC's reward vectorisation: one value head per active reward term (its reward/<name> metric)
        self.reward_components = rewards.active_terms(env.cfg.rewards) if env.cfg.vector_reward else ()
        self.networks = make_networks(self.obs_sizes, env.action_size, ppo, value_heads=len(self.reward_components))
        self.make_policy = ppo_networks.make_inference_fn(self.networks, compute_value=True)
        self.optimizer = make_optimizer(ppo)
        self.devices = jax.local_devices()
        if env.impl == "warp" and len(self.devices) > 1:
            raise ValueError(f"physics implementation 'warp' on {len(self.devices)} devices: MJX-Warp's contact "
                             f"arrays are one pool for all worlds, which the env-axis sharding (pmx.rl.sharding) "
                             f"cannot split; train on one device (e.g. CUDA_VISIBLE_DEVICES=0) or with impl 'jax'")
        self.mesh = env_mesh(self.devices) if len(self.devices) > 1 else None
        self._jit_iteration = None
        self._jit_reset = None
        self._shardings = None

    def place(self, ts: TrainingState) -> TrainingState:
        """Put a state on the devices: environments split over all local devices when there are
        several (see ``pmx.rl.sharding``), otherwise unchanged."""
        if self.mesh is None:
            return ts
        if self._shardings is None:
            self._shardings = state_shardings(ts, self.cfg.num_envs, self.mesh)
        return jax.device_put(ts, self._shardings)

    def iteration(self, ts: TrainingState):
        """One training iteration, jitted once (with the env-axis shardings when multi-device)."""
        if self._jit_iteration is None:
            if self.mesh is None:
                self._jit_iteration = jax.jit(self._iteration)
            else:
                self.place(ts)
                self._jit_iteration = jax.jit(self._iteration, in_shardings=(self._shardings,),
                                              out_shardings=(self._shardings, replicated(self.mesh)))
        return self._jit_iteration(ts)

    # ------------------------------------------------------------------------------------ state
    def init(self, seed: int | None = None) -> TrainingState:
        key = jax.random.PRNGKey(self.cfg.seed if seed is None else seed)
        k_pol, k_val, k_env, k_run = jax.random.split(key, 4)
        params = ppo_losses.PPONetworkParams(policy=self.networks.policy_network.init(k_pol),
                                             value=self.networks.value_network.init(k_val))
        task = self.env.initial_params()
        env_state = self.reset_worlds(k_env, task)
        normalizer = init_normalizer(self.obs_sizes)
        return self.place(strong_types(TrainingState(
            params=params, opt_state=self.optimizer.init(params), normalizer=normalizer,
            env_state=env_state, bin_failed=task.bin_failed,
            curriculum=cur.init(task.o_ref, self.cfg.num_envs),
            rng=k_run, iteration=jnp.zeros((), jnp.int32),
            learning_rate=jnp.asarray(self.cfg.learning_rate, jnp.float32),
            tracking=adapt.init(self.env.cfg.rewards, self.env.cfg.tracking, self.env.adaptive_terms),
            clip_failed=task.clip_failed,
            length_curriculum=lengthcur.init(self.env.cfg.length_curriculum, self.env.cfg.terminations))))

    def reset_worlds(self, key, task: commands.TaskParams) -> State:
        """Every world reset (clips and start frames sampled with ``task``), jitted once per trainer
        (``init`` and a portable resume, ``pmx.rl.portable.restore``, share it)."""
        if self._jit_reset is None:
            self._jit_reset = jax.jit(self.venv.reset)
        return self._jit_reset(key, task)

    # -------------------------------------------------------------------------------- iteration
    def _rollout(self, ts: TrainingState, key):
        policy = self.make_policy((ts.normalizer, ts.params.policy, ts.params.value))
        env = BoundEnv(self.venv, task_params(ts))

        def body(carry, _):
            state, k = carry
            k, k_step = jax.random.split(k)
            nstate, transition = acting.actor_step(env, state, policy, k_step, extra_fields=EXTRA_FIELDS)
            if self.reward_components:   # the reward's components [N, K] (they sum to the reward)
                transition = transition._replace(reward=jnp.stack(
                    [nstate.metrics[f"reward/{k}"] for k in self.reward_components], axis=-1))
            return (nstate, k), (transition, nstate.metrics)

        (final, _), (data, metrics) = jax.lax.scan(body, (ts.env_state, key), None, length=self.cfg.unroll_length)
        return final, data, metrics

    def _loss(self, params, normalizer, batch, key):
        loss = vec_losses.compute_vec_ppo_loss if self.reward_components else ppo_losses.compute_ppo_loss
        return loss(
            params, normalizer, batch, key, self.networks, entropy_cost=self.cfg.entropy_cost,
            discounting=self.cfg.discounting, reward_scaling=self.cfg.reward_scaling,
            gae_lambda=self.cfg.gae_lambda, clipping_epsilon=self.cfg.clipping_epsilon,
            normalize_advantage=self.cfg.normalize_advantage, vf_coefficient=self.cfg.vf_coefficient,
            clipping_epsilon_value=self.cfg.clipping_epsilon_value)

    def _approx_kl(self, params, normalizer, batch):
        """KL(old || current) estimated from log-probs of the rollout actions (k3 estimator; the
        ``"brax"`` update's)."""
        dist = self.networks.parametric_action_distribution
        logits = self.networks.policy_network.apply(normalizer, params.policy, batch.observation)
        logp = dist.log_prob(logits, batch.extras["policy_extras"]["raw_action"])
        log_ratio = logp - batch.extras["policy_extras"]["log_prob"]
        return jnp.mean(jnp.expm1(log_ratio) - log_ratio)

    def _sgd(self, ts: TrainingState, data, key):
        """``(params, opt_state, learning_rate, metrics)`` after the epochs over the rollout ``data``
        [T, N] by the configured update (``PPOConfig.advantage``)."""
        return self._sgd_gae(ts, data, key) if self.cfg.advantage == "gae" else self._sgd_brax(ts, data, key)

    def gae_samples(self, params, normalizer, data) -> vec_losses.Samples:
        """The ``Samples`` [T, N] of a rollout for rsl_rl's update: returns and advantages by
        ``pmx.rl.advantages.gae`` from the values of acting time and the value of the observation
        after the last step (``params``, ``normalizer``: the rollout's), the advantage summed over
        the reward heads (PBHC) and normalised once over the batch."""
        cfg = self.cfg
        pe = data.extras["policy_extras"]
        last_obs = jax.tree_util.tree_map(lambda x: x[-1], data.next_observation)
        bootstrap = self.networks.value_network.apply(normalizer, params.value, last_obs)
        returns, adv = advantages.gae(data.reward * cfg.reward_scaling, pe["value"], 1.0 - data.discount,
                                      data.extras["state_extras"]["truncation"], bootstrap, cfg.discounting,
                                      cfg.gae_lambda)
        if self.reward_components:
            adv = jnp.sum(adv, axis=-1)
        if cfg.normalize_advantage:
            adv = advantages.normalize(adv)
        loc, scale = pe["distribution_params"]
        return vec_losses.Samples(observation=data.observation, raw_action=pe["raw_action"], log_prob=pe["log_prob"],
                                  loc=loc, scale=scale, value=pe["value"], returns=returns, advantage=adv)

    def _rsl_rl_loss(self, params, normalizer, samples, key):
        cfg = self.cfg
        return vec_losses.compute_rsl_rl_loss(params, normalizer, samples, key, self.networks, cfg.entropy_cost,
                                              cfg.clipping_epsilon, cfg.vf_coefficient, cfg.clipping_epsilon_value)

    def _sgd_gae(self, ts: TrainingState, data, key):
        """rsl_rl's epochs: the samples computed once (``gae_samples``), one permutation of the
        T * N transitions per iteration cut into the minibatches that every epoch visits in the same
        order; per minibatch the KL at the parameters before its step sets the learning rate
        (``losses.adapt_learning_rate``), then one Adam step."""
        cfg = self.cfg
        samples = self.gae_samples(ts.params, ts.normalizer, data)
        flat = jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), samples)
        k_perm, k_loss = jax.random.split(key)
        n = cfg.unroll_length * cfg.num_envs
        order = jax.random.permutation(k_perm, n).reshape(cfg.num_minibatches, -1)
        grad_fn = jax.value_and_grad(self._rsl_rl_loss, has_aux=True)

        def minibatch(carry, idx):
            params, opt_state, lr, k = carry
            k, k_ent = jax.random.split(k)
            batch = jax.tree_util.tree_map(lambda x: x[idx], flat)
            (loss, metrics), grads = grad_fn(params, ts.normalizer, batch, k_ent)
            lr = vec_losses.adapt_learning_rate(lr, metrics["approx_kl"], cfg.desired_kl, cfg.lr_bounds)
            opt_state.hyperparams["learning_rate"] = lr
            updates, opt_state = self.optimizer.update(grads, opt_state, params)
            params = optax.apply_updates(params, updates)
            return (params, opt_state, lr, k), dict(metrics, loss=loss, learning_rate=lr)

        def epoch(carry, _):
            return jax.lax.scan(minibatch, carry, order)

        carry = (ts.params, ts.opt_state, ts.learning_rate, k_loss)
        (params, opt_state, lr, _), metrics = jax.lax.scan(epoch, carry, None, length=cfg.num_epochs)
        return params, opt_state, lr, jax.tree_util.tree_map(jnp.mean, metrics)

    def _sgd_brax(self, ts: TrainingState, data, key):
        """pmx's epochs before issue 36 (``advantage = "brax"``): per epoch a permutation of the
        worlds, minibatches of whole trajectories, Brax's loss (its GAE with the current parameters)."""
        cfg = self.cfg
        # [T, N, ...] -> [N, T, ...]: minibatches are sets of whole env trajectories
        data = jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 0, 1), data)
        grad_fn = jax.value_and_grad(self._loss, has_aux=True)

        def minibatch(carry, batch):
            params, opt_state, lr, k = carry
            k, k_loss = jax.random.split(k)
            kl = self._approx_kl(params, ts.normalizer, batch)
            lr = vec_losses.adapt_learning_rate(lr, kl, cfg.desired_kl, cfg.lr_bounds, positive_kl_only=False)
            opt_state.hyperparams["learning_rate"] = lr
            (loss, metrics), grads = grad_fn(params, ts.normalizer, batch, k_loss)
            updates, opt_state = self.optimizer.update(grads, opt_state, params)
            params = optax.apply_updates(params, updates)
            metrics = dict(metrics, loss=loss, approx_kl=kl, learning_rate=lr)
            return (params, opt_state, lr, k), metrics

        def epoch(carry, k):
            k_perm, k_mb = jax.random.split(k)
            perm = jax.random.permutation(k_perm, cfg.num_envs)
            shuffled = jax.tree_util.tree_map(
                lambda x: x[perm].reshape((cfg.num_minibatches, -1) + x.shape[1:]), data)
            carry, metrics = jax.lax.scan(minibatch, (*carry, k_mb), shuffled)
            return carry[:3], metrics

        carry = (ts.params, ts.opt_state, ts.learning_rate)
        (params, opt_state, lr), metrics = jax.lax.scan(epoch, carry, jax.random.split(key, cfg.num_epochs))
        return params, opt_state, lr, jax.tree_util.tree_map(jnp.mean, metrics)

    def _iteration(self, ts: TrainingState):
        key, k_roll, k_sgd = jax.random.split(ts.rng, 3)
        env_state, data, step_metrics = self._rollout(ts, k_roll)
        ex = data.extras["state_extras"]
        done = data.discount < 0.5            # an episode ended at this step (fall or time-out) [T, N]

        # pressure curriculum: record o_R per motion frame, update o_ref at episode ends (stage 2).
        # A transition's frame is info["done_frame"] and its o_R metrics["pressure/o_robot"] (on a done
        # step info["frame"] / info["o_robot"] already belong to the reset world).
        def cur_step(c, x):
            return cur.step_update(c, x["frame"], x["o_robot"], x["done"], x["completed_return"],
                                   self.curriculum_cfg, valid=x["valid"], clip=x["clip"]), None

        xs = {"frame": ex["done_frame"], "o_robot": step_metrics["pressure/o_robot"], "done": done,
              "completed_return": ex["completed_return"], "valid": ex["nan_reset"] < 0.5, "clip": ex["done_clip"]}
        curriculum, _ = jax.lax.scan(cur_step, ts.curriculum, xs)

        # adaptive start sampling: failures per clip and bin (about 1 s), one reduction over all steps
        # and worlds; each clip's failure rate over the episodes of it that ended (the clip draw)
        fell = ex["failed"] & done
        sampling = self.env.cfg.sampling
        bin_failed = commands.update_bin_failures(
            ts.bin_failed, fell.reshape(-1), ex["done_clip"].reshape(-1), ex["done_frame"].reshape(-1),
            self.env.table, sampling)
        clip_failed = (commands.update_clip_failures(ts.clip_failed, fell, done, ex["done_clip"], sampling)
                       if self.env.num_clips > 1 else ts.clip_failed)
        clip_falls, clip_episodes = commands.clip_counts(fell, done, ex["done_clip"], self.env.num_clips)

        # PPO epochs with the normaliser the rollout acted with (so the log-prob ratios and the KL
        # compare like with like), then fold this rollout's observations into the statistics.
        params, opt_state, lr, sgd_metrics = self._sgd(ts, data, k_sgd)
        normalizer = update_normalizer(ts.normalizer, data.observation, self.cfg.normalizer_until) \
            if self.cfg.normalize_observations else ts.normalizer

        n_done = jnp.sum(done)
        safe = jnp.maximum(n_done, 1)
        ep_return = jnp.sum(ex["completed_return"]) / safe
        ep_length = jnp.sum(ex["completed_length"]) / safe
        step_reward = jnp.mean(jnp.sum(data.reward, axis=-1) if self.reward_components else data.reward)
        switch_metric = cur.mean_metric(curriculum, self.curriculum_cfg)
        curriculum, switched = cur.maybe_switch(curriculum, switch_metric, ts.iteration + 1, self.curriculum_cfg)
        curriculum = cur.reset_stats(curriculum)
        # PBHC's adaptive tracking factors: per step the mean error over the valid worlds, then the
        # moving average and sigma <- min(sigma, ema) over the rollout's steps
        valid = ex["nan_reset"] < 0.5
        tracking = adapt.update(ts.tracking, {k: adapt.env_mean(step_metrics[f"error/{k}"], valid)
                                              for k in ts.tracking.sigma}, self.env.cfg.tracking.alpha)
        # PBHC's length curriculum: the running mean episode length, the motion_far threshold and the
        # penalty scale, step by step over the rollout's ended episodes
        length_curriculum = lengthcur.update(ts.length_curriculum, done, ex["completed_length"], valid,
                                             self.env.cfg.length_curriculum)

        metrics = {k: jnp.mean(v) for k, v in step_metrics.items()}
        metrics.update(adapt.metrics(tracking))
        metrics.update(lengthcur.metrics(length_curriculum))
        metrics.update({f"ppo/{k}": v for k, v in sgd_metrics.items()})
        metrics.update({
            "episode/return": ep_return, "episode/length": ep_length, "episode/count": n_done.astype(jnp.float32),
            "episode/fall_fraction": jnp.sum(ex["failed"] & done) / safe,
            "episode/completion": episode_completion(done, ex["completed_length"], ex["done_frame"],
                                                     self.env.table.frames, self.env.max_episode_steps,
                                                     ex["done_clip"]),
            "reward/step_mean": step_reward, "curriculum/stage": curriculum.stage.astype(jnp.float32),
            "curriculum/switched": switched.astype(jnp.float32), "curriculum/switch_metric": switch_metric,
            "curriculum/o_ref_minus_human": jnp.sum(jnp.where(self._valid_frames, jnp.abs(
                curriculum.o_ref - curriculum.o_human), 0.0)) / float(self.env.table.frames.sum()),
            # per clip (C,) arrays: RunLogger writes them to clips.jsonl, not to the scalar row
            "clip/falls": clip_falls, "clip/episodes": clip_episodes, "clip/failure_rate_ema": clip_failed,
        })
        new = ts.replace(params=params, opt_state=opt_state, normalizer=normalizer, env_state=env_state,
                         bin_failed=bin_failed, curriculum=curriculum, rng=key, iteration=ts.iteration + 1,
                         learning_rate=lr, tracking=tracking, clip_failed=clip_failed,
                         length_curriculum=length_curriculum)
        return strong_types(new), metrics

    @property
    def _valid_frames(self):
        """(C, T_max) bool: the frames each clip has (the rest is padding)."""
        return jnp.asarray(np.arange(self.env.num_frames)[None] < self.env.table.frames[:, None])


def update_normalizer(state: running_statistics.RunningStatisticsState, observation, until: float | None):
    """The observation statistics after folding in ``observation`` (std at least
    ``NORMALIZER_STD_MIN``), unless they already count ``until`` samples: then frozen, as rsl_rl's
    ``EmpiricalNormalization(until=1e8)`` stops (the update that crosses it still happens)."""
    new = running_statistics.update(state, observation, std_min_value=NORMALIZER_STD_MIN)
    if until is None:
        return new
    count = state.count   # Brax's UInt64 (two uint32 halves) or a number
    if hasattr(count, "hi"):
        count = jnp.float32(count.hi) * jnp.float32(2.0 ** 32) + jnp.float32(count.lo)
    frozen = count >= until
    return jax.tree_util.tree_map(lambda old, upd: jnp.where(frozen, old, upd), state, new)


def episode_completion(done, completed_length, done_frame, num_frames, max_episode_steps: int, clip=None):
    """Training's counterpart of the evaluation's motion completion (MC): over the episodes that
    ended (``done``), the steps they ran divided by the steps they could have run, from their start
    frame (``done_frame - completed_length``) to the clip's last frame or the episode-length cap.
    ``num_frames``: the clip's frame count, or (C,) frame counts of a library, indexed by ``clip``.
    1 when every ended episode reached the clip's end; unlike the mean episode length it does not
    depend on where the starts were sampled. 0 when no episode ended."""
    length = jnp.asarray(completed_length, jnp.float32)
    start = jnp.asarray(done_frame, jnp.int32) - jnp.asarray(completed_length, jnp.int32)
    if np.ndim(num_frames) == 1:
        num_frames = jnp.asarray(num_frames, jnp.int32)[jnp.zeros_like(start) if clip is None else clip]
    possible = jnp.maximum(jnp.minimum(num_frames - 1 - start, max_episode_steps), 1).astype(jnp.float32)
    done = jnp.asarray(done, bool)
    ran = jnp.sum(jnp.where(done, length, 0.0))
    could = jnp.sum(jnp.where(done, possible, 0.0))
    return jnp.where(could > 0, ran / jnp.maximum(could, 1.0), 0.0)


def env_steps_per_iteration(cfg: PPOConfig) -> int:
    return cfg.num_envs * cfg.unroll_length



# ------------------------------------------------------------------------------- motion library
LIBRARY_FILE = "library.json"   # beside the checkpoints: the library.record() of the run


class LibraryMismatchError(CheckpointError):
    """A resume (or a checkpoint) with another motion library than the run's."""


def _same_content(a: dict, b: dict) -> bool:
    """Whether two clip entries of library records hash alike: any content hash of one (``sha256``,
    and ``sha256_float32``, the older hash that newer records also hold) is one of the other's, or
    one of them records none."""
    ha, hb = ({e.get(f) for f in ("sha256", "sha256_float32")} - {None, ""} for e in (a, b))
    return not ha or not hb or bool(ha & hb)


def library_differences(old: dict, new: dict) -> list[str]:
    """What differs between two ``MotionLibrary.record()`` dicts, clip by clip (by name): clips
    only in one, other frame counts or content hashes, another order."""
    o = {c["name"]: c for c in old.get("clips", [])}
    n = {c["name"]: c for c in new.get("clips", [])}
    out = [f"clip {k!r} only in the run's library" for k in o if k not in n]
    out += [f"clip {k!r} is new" for k in n if k not in o]
    for k in o:
        if k in n:
            if int(o[k]["frames"]) != int(n[k]["frames"]):
                out.append(f"clip {k!r} has {n[k]['frames']} frames, the run's {o[k]['frames']}")
            elif not _same_content(o[k], n[k]):
                out.append(f"clip {k!r} has other content (sha256 {n[k]['sha256'][:12]}..., the run's "
                           f"{o[k]['sha256'][:12]}...)")
    if not out and list(o) != list(n):
        out.append("the clips are in another order")
    return out


def check_library(old: dict, new: dict, where) -> None:
    """A ``LibraryMismatchError`` naming ``where`` and the differing clips unless the library record
    ``new`` is the run's ``old``."""
    diff = library_differences(old, new)
    if diff:
        more = f" (and {len(diff) - 8} more)" if len(diff) > 8 else ""
        raise LibraryMismatchError(f"{where}: --resume with another motion library than the run's "
                                   f"({len(old.get('clips', []))} clips): {'; '.join(diff[:8])}{more}")


def save_library_record(directory, record: dict) -> None:
    """Write the run's library record beside its checkpoints (once; an existing one is kept, the
    resume has checked it)."""
    import json
    from pathlib import Path
    path = Path(directory) / LIBRARY_FILE
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(record, indent=1))
