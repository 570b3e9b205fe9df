"""Domain randomisation (ranges in ``RandomizationConfig``; BeyondMimic's, except friction, see its
comment; PBHC's in ``pmx.sim.config.PBHC_RANDOMIZATION``): the per-environment draw of the MJX
model (floor friction of every contact pair and the torso's centre-of-mass offset; PBHC's link
masses and inertias and PD gains, ``randomize_model``), PBHC's control delay (``action_delay``,
``delayed_action``) and the push process (root-velocity kicks at
random intervals, ``push_interval`` / ``push_velocity`` / ``push_step``), which the training env
steps and the CPU evaluation replays for a whole trial (``push_schedule``): one definition of both.
The per-episode default joint offsets are drawn in the environment's reset."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from pmx.sim.config import RandomizationConfig


def randomize_model(mjx_model, rng: jax.Array, num_envs: int, cfg: RandomizationConfig, torso_body: int):
    """Returns (batched model, in_axes) for ``jax.vmap`` over environments."""
    k_f, k_c = jax.random.split(rng)

    def one(key_f, key_c):
        mu = jax.random.uniform(key_f, (), minval=cfg.friction[0], maxval=cfg.friction[1])
        friction = mjx_model.pair_friction.at[:, 0].set(mu).at[:, 1].set(mu)
        half = jnp.asarray(cfg.torso_com_offset)
        offset = jax.random.uniform(key_c, (3,), minval=-half, maxval=half)
        ipos = mjx_model.body_ipos.at[torso_body].add(offset)
        return friction, ipos

    friction, ipos = jax.vmap(one)(jax.random.split(k_f, num_envs), jax.random.split(k_c, num_envs))
    fields = {"pair_friction": friction, "body_ipos": ipos}
    fields.update(_pbhc_draws(mjx_model, rng, num_envs, cfg))
    model = mjx_model.tree_replace(fields)
    in_axes = jax.tree_util.tree_map(lambda _: None, mjx_model)
    in_axes = in_axes.tree_replace({k: 0 for k in fields})
    return model, in_axes


# folded into the model key (and the episode's key): the other draws are the same with or without these
MASS_STREAM, GAIN_STREAM, DELAY_STREAM = 11, 12, 13


def _pbhc_draws(mjx_model, rng, num_envs: int, cfg: RandomizationConfig) -> dict:
    """PBHC's model draws, per world: each link's mass and inertia times one U(link_mass_scale)
    factor; each actuator's Kp (gain, and the bias's position term) and Kd (the bias's velocity
    term) times their own U(pd_gain_scale) factors. Empty when both are off."""
    out = {}
    if cfg.link_mass_scale is not None:
        lo, hi = cfg.link_mass_scale
        s = jax.random.uniform(jax.random.fold_in(rng, MASS_STREAM), (num_envs,) + mjx_model.body_mass.shape,
                               minval=lo, maxval=hi)
        out["body_mass"] = mjx_model.body_mass[None] * s
        out["body_inertia"] = mjx_model.body_inertia[None] * s[..., None]
    if cfg.pd_gain_scale is not None:
        lo, hi = cfg.pd_gain_scale
        nu = mjx_model.actuator_gainprm.shape[0]
        kp, kd = jax.random.uniform(jax.random.fold_in(rng, GAIN_STREAM), (2, num_envs, nu), minval=lo, maxval=hi)
        out["actuator_gainprm"] = jnp.broadcast_to(mjx_model.actuator_gainprm, (num_envs,) + mjx_model.actuator_gainprm.shape
                                                   ).at[:, :, 0].multiply(kp)
        out["actuator_biasprm"] = (jnp.broadcast_to(mjx_model.actuator_biasprm, (num_envs,) + mjx_model.actuator_biasprm.shape)
                                   .at[:, :, 1].multiply(kp).at[:, :, 2].multiply(kd))
    return out


def action_delay(rng: jax.Array, cfg: RandomizationConfig) -> jax.Array:
    """The episode's control delay in steps: uniform over the integers of ``action_delay_steps``."""
    lo, hi = cfg.action_delay_steps
    return jax.random.randint(rng, (), lo, hi + 1)


def delayed_action(action, queue, delay):
    """``(applied, queue)``: the action of ``delay`` steps before (``queue`` (D, A): the last D
    actions, newest first; 0 = this one) and the queue with ``action`` pushed in."""
    applied = jnp.where(delay == 0, action, queue[jnp.maximum(delay - 1, 0)])
    return applied, jnp.concatenate([action[None], queue[:-1]], axis=0)


# --- pushes: a kick added to the free joint's velocity (qvel[:6]: linear, world frame; angular, the
# pelvis frame) whenever a countdown of control steps runs out, the countdown then drawn afresh

def push_interval_steps(cfg: RandomizationConfig, ctrl_dt: float) -> tuple[int, int]:
    """The smallest and largest number of control steps between two pushes (``push_interval_s``),
    rounded to the nearest step: a quotient of two decimals is rarely exact (0.58 s / 0.02 s is
    28.999999999999996), and truncating it would drop a step."""
    lo, hi = cfg.push_interval_s
    return round(lo / ctrl_dt), round(hi / ctrl_dt)


def push_interval(rng: jax.Array, cfg: RandomizationConfig, ctrl_dt: float) -> jax.Array:
    """Control steps until the next push: uniform over the integers of ``push_interval_steps``."""
    lo, hi = push_interval_steps(cfg, ctrl_dt)
    return jax.random.randint(rng, (), lo, hi + 1)


def push_velocity(rng: jax.Array, cfg: RandomizationConfig) -> jax.Array:
    """(6,) one kick: linear U(±push_lin_vel) m/s, then angular U(±push_ang_vel) rad/s."""
    lin, ang = jnp.asarray(cfg.push_lin_vel), jnp.asarray(cfg.push_ang_vel)
    return jnp.concatenate([jax.random.uniform(rng, (3,), minval=-lin, maxval=lin),
                            jax.random.uniform(jax.random.fold_in(rng, 1), (3,), minval=-ang, maxval=ang)])


def push_step(k_push: jax.Array, k_interval: jax.Array, countdown, cfg: RandomizationConfig,
              ctrl_dt: float) -> tuple[jax.Array, jax.Array]:
    """One control step of the push process: ``(kick (6,), countdown)``. The countdown drops by one;
    where it reaches 0 the kick is ``push_velocity(k_push)`` and the countdown restarts at
    ``push_interval(k_interval)``, elsewhere the kick is zero."""
    countdown = countdown - 1
    do_push = countdown <= 0
    kick = jnp.where(do_push, push_velocity(k_push, cfg), 0.0)
    return kick, jnp.where(do_push, push_interval(k_interval, cfg, ctrl_dt), countdown)


def push_schedule(rng: jax.Array, cfg: RandomizationConfig, ctrl_dt: float, n: int) -> jax.Array:
    """(n, 6) the kicks of an episode's first ``n`` control steps (zero rows where none): the env's
    process from its reset (a countdown of ``push_interval``, then ``push_step`` every step), in
    one scan."""
    k0, k = jax.random.split(rng)

    def step(countdown, key):
        k_push, k_interval = jax.random.split(key)
        kick, countdown = push_step(k_push, k_interval, countdown, cfg, ctrl_dt)
        return countdown, kick

    return jax.lax.scan(step, push_interval(k0, cfg, ctrl_dt), jax.random.split(k, n))[1]
