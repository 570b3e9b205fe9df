"""Advantage estimators of the PPO update (``PPOConfig.advantage``; docs/training.md, "Advantages").

``"gae"`` (the default): generalised advantage estimation as rsl_rl computes it for BeyondMimic
(and HumanoidVerse's MHPPO for PBHC, per reward head), once per iteration over the whole rollout,
from the values the critic gave at acting time (``policy_extras["value"]``, before the update):

    r'_t    = r_t + gamma * V(s_t) * timeout_t                      (a time-out: bootstrap from V(s_t))
    delta_t = r'_t + (1 - d_t) * gamma * V(s_{t+1}) - V(s_t)         (d_t: the episode ended, fall or time-out)
    A_t     = delta_t + (1 - d_t) * gamma * lambda * A_{t+1},         A_T = 0, V(s_T) = the bootstrap value
    R_t     = A_t + V(s_t)                                            (the value target)

then the advantages are normalised once over the batch, ``(A - mean) / (std + 1e-8)`` with torch's
(unbiased) std, and the epochs' minibatches read these stored advantages, returns and old values.

The time-out rule is rsl_rl's: a truncated step is an end of the episode (no bootstrap from the
next observation, which after the auto-reset belongs to the new episode) whose reward gets
``gamma * V(s_t)``, the value of the state the step started from standing in for the value of the
state it reached.

``"brax"``: Brax's ``compute_gae`` inside each minibatch's loss, with the current parameters (the
value targets ``vs`` are lambda-returns, the advantage the one-step ``r + gamma * vs_{t+1} - V``),
a truncated step masked out (advantage 0, target V(s_t)) and the advantage normalised per minibatch;
pmx's estimator before issue 36 (``pmx.rl.losses``, ``pmx.rl.train.Trainer._loss``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

ADVANTAGE_EPS = 1e-8   # rsl_rl's: (A - mean) / (std + 1e-8)


def gae(rewards, values, dones, time_outs, bootstrap_value, gamma: float, lam: float):
    """``(returns, advantages)`` of a rollout by rsl_rl's recursion (module docstring).

    ``rewards``, ``values`` [T, B] or [T, B, K] (K reward heads, PBHC); ``dones``, ``time_outs``
    [T, B] (1.0 where the episode ended at the step / ended by a time-out), shared by the heads;
    ``bootstrap_value`` [B] or [B, K]: the value of the observation after the last step."""
    values = jnp.asarray(values)
    heads = (lambda x: x[..., None]) if values.ndim == 3 else (lambda x: x)
    not_done = heads(1.0 - jnp.asarray(dones, values.dtype))
    rewards = jnp.asarray(rewards) + gamma * values * heads(jnp.asarray(time_outs, values.dtype))
    next_values = jnp.concatenate([values[1:], jnp.asarray(bootstrap_value)[None]], axis=0)
    deltas = rewards + not_done * gamma * next_values - values

    def back(acc, x):
        delta, nd = x
        acc = delta + nd * gamma * lam * acc
        return acc, acc

    _, adv = jax.lax.scan(back, jnp.zeros_like(values[0]), (deltas, not_done), reverse=True)
    adv = jax.lax.stop_gradient(adv)
    return jax.lax.stop_gradient(adv + values), adv


def normalize(advantages):
    """``(A - mean) / (std + 1e-8)`` over every element of ``advantages`` (the whole batch), with
    torch's default std (``ddof=1``), as rsl_rl normalises once per iteration."""
    a = jnp.asarray(advantages)
    return (a - jnp.mean(a)) / (jnp.std(a, ddof=1) + ADVANTAGE_EPS)
