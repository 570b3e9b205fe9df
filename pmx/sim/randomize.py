"""Domain randomisation of the MJX model, one draw per environment (ranges in
``RandomizationConfig``; BeyondMimic's, except friction, see its comment):
floor friction of every contact pair and the torso's centre-of-mass offset. Per-episode draws
(default joint offsets, pushes) live in the environment's reset and step."""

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
    model = mjx_model.tree_replace({"pair_friction": friction, "body_ipos": ipos})
    in_axes = jax.tree_util.tree_map(lambda _: None, mjx_model)
    in_axes = in_axes.tree_replace({"pair_friction": 0, "body_ipos": 0})
    return model, in_axes

