"""PBHC's curricula on the running mean episode length (HumanoidVerse's episode manager, its
``MotionfarCurrculum`` and reward-penalty curriculum; ``pmx.sim.config.LengthCurriculumConfig``).

At every control step in which episodes end (n of them, their mean length l in control steps):

    L           <- L (1 - n / average_over) + l n / average_over                (from L = 0)
    motion_far  <- clip(motion_far (1 + d_far) if L < level_down, (1 - d_far) if L > level_up, range)
    penalty     <- clip(penalty (1 - d_pen) if L < level_down, (1 + d_pen) if L > level_up, range)

Short episodes relax the motion_far termination and soften the penalties; long ones tighten and
harden them. As for PBHC's adaptive tracking factors (``pmx.rl.adaptive_tracking``), the trainer
applies the rule after each rollout to its steps, in order, inside the jitted iteration, and the
worlds of a rollout read the values of the iteration's start (``TaskParams.motion_far``,
``TaskParams.penalty_scale``): the same sequence of values as PBHC's per-step updates, read at most
one rollout late. ``LengthCurriculumState.values`` is their one owner; it is empty (no leaves)
when the curriculum is off, so other runs' training states and checkpoints are unchanged.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from pmx.sim.config import LengthCurriculumConfig, TerminationConfig

KEYS = ("average_length", "motion_far", "penalty_scale")


@struct.dataclass
class LengthCurriculumState:
    values: dict   # KEYS -> () float32; {} when the curriculum is off


def init(cfg: LengthCurriculumConfig, terminations: TerminationConfig) -> LengthCurriculumState:
    if not cfg.enabled:
        return LengthCurriculumState(values={})
    return LengthCurriculumState(values={"average_length": jnp.float32(0.0),
                                         "motion_far": jnp.float32(terminations.motion_far),
                                         "penalty_scale": jnp.float32(cfg.penalty_start)})


def step_rule(values: dict, n_ended, mean_length, cfg: LengthCurriculumConfig) -> dict:
    """One control step of the rule (module docstring); nothing moves when ``n_ended`` is 0."""
    any_ended = n_ended > 0
    w = jnp.asarray(n_ended, jnp.float32) / cfg.average_over
    avg = jnp.where(any_ended, values["average_length"] * (1.0 - w) + mean_length * w, values["average_length"])
    short, long = avg < cfg.level_down, avg > cfg.level_up

    def move(x, factor_short, factor_long, bounds):
        x_new = jnp.clip(x * jnp.where(short, factor_short, jnp.where(long, factor_long, 1.0)), *bounds)
        return jnp.where(any_ended, x_new, x)

    far = move(values["motion_far"], 1.0 + cfg.motion_far_degree, 1.0 - cfg.motion_far_degree, cfg.motion_far_range)
    pen = move(values["penalty_scale"], 1.0 - cfg.penalty_degree, 1.0 + cfg.penalty_degree, cfg.penalty_range)
    return {"average_length": avg, "motion_far": far, "penalty_scale": pen}


def update(state: LengthCurriculumState, done, length, valid, cfg: LengthCurriculumConfig) -> LengthCurriculumState:
    """The rule over a rollout's steps: ``done`` [T, N] (episodes that ended), ``length`` [T, N]
    (their lengths in control steps), ``valid`` [T, N] (no NaN reset: such a world's episode is
    left out)."""
    if not state.values:
        return state
    ended = done & valid
    n = jnp.sum(ended, axis=-1)
    mean = jnp.sum(jnp.where(ended, length, 0), axis=-1) / jnp.maximum(n, 1)

    def body(values, x):
        return step_rule(values, x[0], x[1].astype(jnp.float32), cfg), None

    values, _ = jax.lax.scan(body, state.values, (n, mean))
    return state.replace(values=values)


def metrics(state: LengthCurriculumState) -> dict:
    """``length_curriculum/<key>`` for metrics.jsonl."""
    return {f"length_curriculum/{k}": v for k, v in state.values.items()}
