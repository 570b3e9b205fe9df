"""Reward terms. Each is a pure, unbatched function ``(ctx, cfg) -> scalar``; costs return positive
magnitudes and take negative weights in ``RewardConfig.weights`` (same keys as ``REWARD_FNS``).
Adding a term costs one function here and one weight line in the config."""

from __future__ import annotations

import functools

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
    feet: tuple = struct.field(pytree_node=False, default=())
    foot_contact: jax.Array = None     # (2,) robot foot contact [left, right]
    tracking_sigma: dict = None        # name -> adaptive tracking factor (PBHC); None / {}: fixed std**2
    terminated: jax.Array = None       # () bool: this step ends the episode by a fall (not a time-out)
    # PBHC's penalty curriculum: these terms are multiplied by penalty_scale (None: not at all)
    penalty_scale: jax.Array = None
    penalty_terms: tuple = struct.field(pytree_node=False, default=())


def _exp(err, std):
    return jnp.exp(-err / std**2)


# ----------------------------------------------------------------------------- tracking errors
# The squared error x of each exponential tracking term, r = exp(-x / sigma). BeyondMimic writes
# sigma = std**2 (``RewardConfig.stds``); PBHC adapts sigma online (``tracking_kernel``).

def motion_global_anchor_pos_error(c: RewardContext):
    return jnp.sum((c.ref.body_pos_w[c.anchor] - c.robot.body_pos_w[c.anchor]) ** 2)


def motion_global_anchor_ori_error(c: RewardContext):
    return R.quat_error_angle(c.ref.body_quat_w[c.anchor], c.robot.body_quat_w[c.anchor]) ** 2


def motion_body_pos_error(c: RewardContext):
    t = jnp.asarray(c.tracked)
    return jnp.mean(jnp.sum((c.rel.body_pos_w[t] - c.robot.body_pos_w[t]) ** 2, axis=-1))


def motion_body_ori_error(c: RewardContext):
    t = jnp.asarray(c.tracked)
    return jnp.mean(R.quat_error_angle(c.rel.body_quat_w[t], c.robot.body_quat_w[t]) ** 2)


def motion_body_lin_vel_error(c: RewardContext):
    t = jnp.asarray(c.tracked)
    return jnp.mean(jnp.sum((c.ref.body_lin_vel_w[t] - c.robot.body_lin_vel_w[t]) ** 2, axis=-1))


def motion_body_ang_vel_error(c: RewardContext):
    t = jnp.asarray(c.tracked)
    return jnp.mean(jnp.sum((c.ref.body_ang_vel_w[t] - c.robot.body_ang_vel_w[t]) ** 2, axis=-1))


def motion_feet_pos_error(c: RewardContext):
    """PBHC's feet term: world positions of the two ankle-roll bodies (not re-anchored)."""
    f = jnp.asarray(c.feet)
    return jnp.mean(jnp.sum((c.ref.body_pos_w[f] - c.robot.body_pos_w[f]) ** 2, axis=-1))


def motion_joint_pos_error(c: RewardContext):
    """PBHC's DoF-position term: mean over the 29 joints of the squared angle error."""
    return jnp.mean((c.ref.joint_pos - c.robot.joint_pos) ** 2)


def motion_joint_vel_error(c: RewardContext):
    return jnp.mean((c.ref.joint_vel - c.robot.joint_vel) ** 2)


TRACKING_ERRORS = {
    "motion_global_anchor_pos": motion_global_anchor_pos_error,
    "motion_global_anchor_ori": motion_global_anchor_ori_error,
    "motion_body_pos": motion_body_pos_error,
    "motion_body_ori": motion_body_ori_error,
    "motion_body_lin_vel": motion_body_lin_vel_error,
    "motion_body_ang_vel": motion_body_ang_vel_error,
    "motion_feet_pos": motion_feet_pos_error,
    "motion_joint_pos": motion_joint_pos_error,
    "motion_joint_vel": motion_joint_vel_error,
}


def tracking_kernel(c: RewardContext, cfg: RewardConfig, name: str):
    """exp(-x / sigma) of term ``name``: sigma from ``c.tracking_sigma`` (the trainer's adaptive
    factors, PBHC) when it holds the term, else the fixed std**2 (BeyondMimic)."""
    err = TRACKING_ERRORS[name](c)
    if c.tracking_sigma and name in c.tracking_sigma:
        return jnp.exp(-err / c.tracking_sigma[name])
    return _exp(err, cfg.stds[name])


def initial_tracking_sigma(cfg: RewardConfig, terms) -> dict:
    """The tracking factors sigma = std**2 of ``terms`` (float32 scalars): PBHC's initial values."""
    return {name: jnp.asarray(cfg.stds[name] ** 2, jnp.float32) for name in terms}


def adaptive_terms(cfg, tracking) -> tuple:
    """Names of the terms whose factor adapts (``AdaptiveTrackingConfig.terms``, or every active
    term with an error function); () when adaptation is off."""
    if not tracking.enabled:
        return ()
    names = tracking.terms or tuple(n for n in TRACKING_ERRORS if cfg.weights.get(n, 0.0) != 0.0)
    bad = [n for n in names if n not in TRACKING_ERRORS or cfg.weights.get(n, 0.0) == 0.0]
    if bad:
        raise KeyError(f"adaptive tracking names {bad}, which are not active exponential tracking terms "
                       f"(active: {[n for n in TRACKING_ERRORS if cfg.weights.get(n, 0.0) != 0.0]})")
    return tuple(names)


# ----------------------------------------------------------------------------- reward terms

def feet_contact_mask(c: RewardContext, cfg: RewardConfig):
    """PBHC's contact-mask reward: 1 - mean over the feet of |reference contact - robot contact|."""
    ref = jnp.asarray(c.ref.foot_contact, jnp.float32)
    return 1.0 - jnp.mean(jnp.abs(ref - jnp.asarray(c.foot_contact, jnp.float32)))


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


def termination(c: RewardContext, cfg: RewardConfig):
    """PBHC's termination term: 1 on a step that terminates the episode (a fall), 0 on a time-out and
    elsewhere (its weight is the penalty, -200 in PBHC's config)."""
    return jnp.asarray(c.terminated, jnp.float32)


REWARD_FNS = {
    # every exponential tracking term: its error function through the one kernel
    **{name: functools.partial(tracking_kernel, name=name) for name in TRACKING_ERRORS},
    "action_rate_l2": action_rate_l2,
    "joint_limit": joint_limit,
    "undesired_contacts": undesired_contacts,
    "foot_pressure_offset": foot_pressure_offset,
    "feet_contact_mask": feet_contact_mask,
    "termination": termination,
}


def active_terms(cfg: RewardConfig) -> tuple:
    """The terms ``compute_rewards`` computes (weight != 0), in ``cfg.weights`` order: the reward's
    components (``reward/<name>``), one value head each under PBHC's reward vectorisation."""
    return tuple(name for name, w in cfg.weights.items() if w != 0.0)


def compute_rewards(c: RewardContext, cfg: RewardConfig, dt: float) -> tuple[jax.Array, dict]:
    """Weighted sum of the active terms (weight != 0) and the per-term values ``reward/<name>``
    (weighted, dt-scaled, the ``penalty_terms`` times ``penalty_scale``: the contribution of each
    term to the total)."""
    unknown = set(cfg.weights) - set(REWARD_FNS)
    if unknown:
        raise KeyError(f"reward weights name unknown terms {sorted(unknown)}; known: {sorted(REWARD_FNS)}")
    scale = dt if cfg.scale_by_dt else 1.0
    terms = {name: w * REWARD_FNS[name](c, cfg) * scale for name, w in cfg.weights.items() if w != 0.0}
    if c.penalty_scale is not None:
        terms = {k: v * c.penalty_scale if k in c.penalty_terms else v for k, v in terms.items()}
    total = sum(terms.values()) if terms else jnp.zeros(())
    return total, {f"reward/{k}": v for k, v in terms.items()}


def tracking_errors(c: RewardContext, names) -> dict:
    """``error/<name>``: the squared error x of each named tracking term (what PBHC's factors follow)."""
    return {f"error/{n}": TRACKING_ERRORS[n](c) for n in names}
