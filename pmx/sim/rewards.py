"""Reward terms. Each is a pure, unbatched function ``(ctx, cfg) -> scalar``; costs return positive
magnitudes and take negative weights in ``RewardConfig.weights`` (same keys as ``REWARD_FNS``).
Adding a term costs one function here and one weight line in the config."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from pmx import rotations as R
from pmx.sim.commands import Frame
from pmx.sim.config import RewardConfig
from pmx.sim.quantities import Relative, RobotView


@struct.dataclass
class RewardContext:
    robot: RobotView
    ref: Frame
    rel: Relative
    anchor: int = struct.field(pytree_node=False)
    tracked: tuple = struct.field(pytree_node=False)
    action: jax.Array = None
    last_action: jax.Array = None
    jnt_soft_range: jax.Array = None   # (29, 2)
    o_robot: jax.Array = None          # robot pressure offset o_R
    o_ref: jax.Array = None            # reference pressure offset o_ref(t)


def _exp(err, std):
    return jnp.exp(-err / std**2)


def motion_global_anchor_pos(c: RewardContext, cfg: RewardConfig):
    err = jnp.sum((c.ref.body_pos_w[c.anchor] - c.robot.body_pos_w[c.anchor]) ** 2)
    return _exp(err, cfg.stds["motion_global_anchor_pos"])


def motion_global_anchor_ori(c: RewardContext, cfg: RewardConfig):
    err = R.quat_error_angle(c.ref.body_quat_w[c.anchor], c.robot.body_quat_w[c.anchor]) ** 2
    return _exp(err, cfg.stds["motion_global_anchor_ori"])


def motion_body_pos(c: RewardContext, cfg: RewardConfig):
    t = jnp.asarray(c.tracked)
    err = jnp.mean(jnp.sum((c.rel.body_pos_w[t] - c.robot.body_pos_w[t]) ** 2, axis=-1))
    return _exp(err, cfg.stds["motion_body_pos"])


def motion_body_ori(c: RewardContext, cfg: RewardConfig):
    t = jnp.asarray(c.tracked)
    err = jnp.mean(R.quat_error_angle(c.rel.body_quat_w[t], c.robot.body_quat_w[t]) ** 2)
    return _exp(err, cfg.stds["motion_body_ori"])


def motion_body_lin_vel(c: RewardContext, cfg: RewardConfig):
    t = jnp.asarray(c.tracked)
    err = jnp.mean(jnp.sum((c.ref.body_lin_vel_w[t] - c.robot.body_lin_vel_w[t]) ** 2, axis=-1))
    return _exp(err, cfg.stds["motion_body_lin_vel"])


def motion_body_ang_vel(c: RewardContext, cfg: RewardConfig):
    t = jnp.asarray(c.tracked)
    err = jnp.mean(jnp.sum((c.ref.body_ang_vel_w[t] - c.robot.body_ang_vel_w[t]) ** 2, axis=-1))
    return _exp(err, cfg.stds["motion_body_ang_vel"])


def action_rate_l2(c: RewardContext, cfg: RewardConfig):
    return jnp.sum((c.action - c.last_action) ** 2)


def joint_limit(c: RewardContext, cfg: RewardConfig):
    q = c.robot.joint_pos
    below = jnp.clip(c.jnt_soft_range[:, 0] - q, 0.0, None)
    above = jnp.clip(q - c.jnt_soft_range[:, 1], 0.0, None)
    return jnp.sum(below + above)


def undesired_contacts(c: RewardContext, cfg: RewardConfig):
    return c.robot.undesired_count


def foot_pressure_offset(c: RewardContext, cfg: RewardConfig):
    """PSP: r_p = exp(-|o_R - o_ref|^2 / std^2) (the weight w multiplies it)."""
    return _exp((c.o_robot - c.o_ref) ** 2, cfg.stds["foot_pressure_offset"])


REWARD_FNS = {
    "motion_global_anchor_pos": motion_global_anchor_pos,
    "motion_global_anchor_ori": motion_global_anchor_ori,
    "motion_body_pos": motion_body_pos,
    "motion_body_ori": motion_body_ori,
    "motion_body_lin_vel": motion_body_lin_vel,
    "motion_body_ang_vel": motion_body_ang_vel,
    "action_rate_l2": action_rate_l2,
    "joint_limit": joint_limit,
    "undesired_contacts": undesired_contacts,
    "foot_pressure_offset": foot_pressure_offset,
}


def compute_rewards(c: RewardContext, cfg: RewardConfig, dt: float) -> tuple[jax.Array, dict]:
    """Weighted sum of the active terms (weight != 0) and the per-term values ``reward/<name>``
    (weighted, dt-scaled: the contribution of each term to the total)."""
    unknown = set(cfg.weights) - set(REWARD_FNS)
    if unknown:
        raise KeyError(f"reward weights name unknown terms {sorted(unknown)}; known: {sorted(REWARD_FNS)}")
    scale = dt if cfg.scale_by_dt else 1.0
    terms = {name: w * REWARD_FNS[name](c, cfg) * scale for name, w in cfg.weights.items() if w != 0.0}
    total = sum(terms.values()) if terms else jnp.zeros(())
    return total, {f"reward/{k}": v for k, v in terms.items()}
