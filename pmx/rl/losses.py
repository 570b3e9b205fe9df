"""PBHC's reward vectorisation (KungfuBot's ``use_vec_reward``, its multi-head PPO; docs/pbhc.md):
the critic has one value head per reward component, each head learns that component's return with
its own GAE, and the policy follows the advantages summed over the components.

``compute_vec_ppo_loss`` is Brax's ``compute_ppo_loss`` with a vector reward ``data.reward`` [B, T, K]
and a value network returning [..., K]: per component ``k`` Brax's ``compute_gae`` gives the value
target ``vs[..., k]`` and the advantage ``A[..., k]`` (the episode's truncation and termination are
shared by all components); the policy loss uses ``sum_k A[..., k]`` (normalised per minibatch, as
pmx's scalar loss normalises its advantage), the value loss is the sum over the components of
Brax's (clipped) squared error. With K = 1 it is Brax's loss exactly (tested). Both are ``PPOConfig.advantage = "brax"``.

``compute_rsl_rl_loss`` is rsl_rl's PPO loss (and MHPPO's, per head) for ``advantage = "gae"``: the
minibatch carries the advantages, returns and old values computed once per iteration
(``pmx.rl.advantages``), the value loss is the (clipped) squared error summed over the heads without
Brax's factor 1/2, and the metrics carry rsl_rl's KL(old || new) of the Gaussians, which the
KL-adaptive learning rate reads (``adapt_learning_rate``).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from brax.training.agents.ppo import losses as ppo_losses
from flax import struct


def compute_vector_gae(truncation, termination, rewards, values, bootstrap_value, lambda_: float, discount: float):
    """Brax's ``compute_gae`` per component: ``rewards`` and ``values`` [T, B, K], ``bootstrap_value``
    [B, K]; ``truncation`` / ``termination`` [T, B] shared. Returns ``(vs, advantages)``, [T, B, K]."""
    gae = functools.partial(ppo_losses.compute_gae, lambda_=lambda_, discount=discount)
    return jax.vmap(gae, in_axes=(None, None, -1, -1, -1), out_axes=-1)(truncation, termination, rewards, values,
                                                                         bootstrap_value)


def compute_vec_ppo_loss(params, normalizer_params, data, rng, ppo_network, entropy_cost: float = 1e-4,
                         discounting: float = 0.9, reward_scaling: float = 1.0, gae_lambda: float = 0.95,
                         clipping_epsilon: float = 0.3, normalize_advantage: bool = True,
                         vf_coefficient: float = 0.5, clipping_epsilon_value: float | None = None):
    """``(loss, metrics)`` of a minibatch ``data`` (a Brax ``Transition`` with leading [B, T], reward
    [B, T, K]); the arguments are Brax's ``compute_ppo_loss``'s."""
    dist = ppo_network.parametric_action_distribution
    data = jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 0, 1), data)   # [T, B, ...]
    logits = ppo_network.policy_network.apply(normalizer_params, params.policy, data.observation)
    baseline = ppo_network.value_network.apply(normalizer_params, params.value, data.observation)   # [T, B, K]
    last_obs = jax.tree_util.tree_map(lambda x: x[-1], data.next_observation)
    bootstrap = ppo_network.value_network.apply(normalizer_params, params.value, last_obs)            # [B, K]

    rewards = data.reward * reward_scaling
    truncation = data.extras["state_extras"]["truncation"]
    termination = (1 - data.discount) * (1 - truncation)
    vs, advantages = compute_vector_gae(truncation, termination, rewards, baseline, bootstrap,
                                        gae_lambda, discounting)
    advantage = jnp.sum(advantages, axis=-1)   # the components' advantages summed (PBHC's aggregation)
    if normalize_advantage:
        advantage = (advantage - advantage.mean()) / (advantage.std() + 1e-8)

    log_prob = dist.log_prob(logits, data.extras["policy_extras"]["raw_action"])
    rho = jnp.exp(log_prob - data.extras["policy_extras"]["log_prob"])
    policy_loss = -jnp.mean(jnp.minimum(rho * advantage,
                                        jnp.clip(rho, 1 - clipping_epsilon, 1 + clipping_epsilon) * advantage))

    v_loss = (vs - baseline) ** 2
    if clipping_epsilon_value is not None:
        old = data.extras["policy_extras"]["value"]
        clipped = old + jnp.clip(baseline - old, -clipping_epsilon_value, clipping_epsilon_value)
        v_loss = jnp.maximum(v_loss, (vs - clipped) ** 2)
    v_loss = jnp.mean(jnp.sum(v_loss, axis=-1)) * 0.5 * vf_coefficient

    entropy = jnp.mean(dist.entropy(logits, rng))
    entropy_loss = entropy_cost * -entropy
    total = policy_loss + v_loss + entropy_loss
    return total, {"total_loss": total, "policy_loss": policy_loss, "v_loss": v_loss, "entropy_loss": entropy_loss}


@struct.dataclass
class Samples:
    """What rsl_rl's update reads of each transition (leading axes [B] or [T, B]): the observation,
    the action and its log-probability, the Gaussian's mean and std at acting time, the value then
    ([..., K] with K heads) and the estimator's return ([..., K]) and (normalised, head-summed)
    advantage."""
    observation: dict
    raw_action: jax.Array
    log_prob: jax.Array
    loc: jax.Array
    scale: jax.Array
    value: jax.Array
    returns: jax.Array
    advantage: jax.Array


def compute_rsl_rl_loss(params, normalizer_params, samples: Samples, rng, ppo_network, entropy_cost: float,
                        clipping_epsilon: float, vf_coefficient: float, clipping_epsilon_value: float | None):
    """``(loss, metrics)`` of a minibatch of ``Samples``: rsl_rl's surrogate (clipped ratio times
    the stored advantage), its value loss ``mean(sum_heads max((R - V)^2, (R - V_clip)^2))`` with
    ``V_clip = V_old + clip(V - V_old, +-clipping_epsilon_value)`` (unclipped when None), minus
    ``entropy_cost`` times the mean entropy; ``metrics["approx_kl"]``: the mean over the minibatch of
    KL(old || new) of the diagonal Gaussians, rsl_rl's formula (Brax's ``kl_divergence``, with its
    +1e-5 inside the log), taken at the parameters before this minibatch's step."""
    dist = ppo_network.parametric_action_distribution
    logits = ppo_network.policy_network.apply(normalizer_params, params.policy, samples.observation)
    value = ppo_network.value_network.apply(normalizer_params, params.value, samples.observation)
    ratio = jnp.exp(dist.log_prob(logits, samples.raw_action) - samples.log_prob)
    adv = samples.advantage
    policy_loss = -jnp.mean(jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - clipping_epsilon, 1 + clipping_epsilon) * adv))
    v_loss = (samples.returns - value) ** 2
    if clipping_epsilon_value is not None:
        clipped = samples.value + jnp.clip(value - samples.value, -clipping_epsilon_value, clipping_epsilon_value)
        v_loss = jnp.maximum(v_loss, (samples.returns - clipped) ** 2)
    if v_loss.ndim > adv.ndim:   # one value head per reward term: summed over the heads
        v_loss = jnp.sum(v_loss, axis=-1)
    v_loss = vf_coefficient * jnp.mean(v_loss)
    entropy = jnp.mean(dist.entropy(logits, rng))
    entropy_loss = -entropy_cost * entropy
    total = policy_loss + v_loss + entropy_loss
    old = dist.create_dist((samples.loc, samples.scale))
    kl = jnp.mean(dist.create_dist(logits).kl_divergence(old))
    return total, {"total_loss": total, "policy_loss": policy_loss, "v_loss": v_loss, "entropy_loss": entropy_loss,
                   "approx_kl": jax.lax.stop_gradient(kl)}


def adapt_learning_rate(lr, kl, desired_kl: float, bounds: tuple[float, float], positive_kl_only: bool = True):
    """rsl_rl's KL-adaptive rule, applied before every minibatch step: ``lr / 1.5`` (at least
    ``bounds[0]``) when ``kl > 2 desired_kl``, ``lr * 1.5`` (at most ``bounds[1]``) when
    ``kl < desired_kl / 2`` and (rsl_rl's ``kl_mean > 0``; ``positive_kl_only``) ``kl > 0``, else
    ``lr``. ``positive_kl_only=False`` is pmx's rule before issue 36 (``advantage = "brax"``)."""
    lo, hi = bounds
    grow = kl < 0.5 * desired_kl
    if positive_kl_only:
        grow = grow & (kl > 0)
    return jnp.where(kl > 2.0 * desired_kl, jnp.maximum(lr / 1.5, lo), jnp.where(grow, jnp.minimum(lr * 1.5, hi), lr))
