"""Termination terms (booleans). Fall detection in pmx IS this set: a fall is any of the configured
terms (``TerminationConfig.terms``: BeyondMimic's ``anchor_height``, ``anchor_orientation``,
``end_effector_height``, or PBHC's ``gravity``, ``motion_far``) or a non-finite physics state;
the CPU evaluation (``pmx.eval.rollout``) uses the same functions, on numpy
arrays (the fall terms take numpy or jax arrays, ``pmx.xp``). ``time_out`` is a truncation, not a failure."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from pmx import rotations as R
from pmx.sim.commands import Frame
from pmx.sim.config import TerminationConfig
from pmx.sim.quantities import Relative, RobotView
from pmx.xp import xp_of


def anchor_height(robot: RobotView, ref: Frame, rel: Relative, anchor: int, ee, cfg: TerminationConfig):
    xp = xp_of(robot.body_pos_w, ref.body_pos_w)
    return xp.abs(ref.body_pos_w[anchor, 2] - robot.body_pos_w[anchor, 2]) > cfg.anchor_height


def anchor_orientation(robot: RobotView, ref: Frame, rel: Relative, anchor: int, ee, cfg: TerminationConfig):
    g_ref = R.gravity_in_frame(ref.body_quat_w[anchor])
    g_rob = R.gravity_in_frame(robot.body_quat_w[anchor])
    return xp_of(g_ref, g_rob).abs(g_ref[2] - g_rob[2]) > cfg.anchor_gravity_z


def end_effector_height(robot: RobotView, ref: Frame, rel: Relative, anchor: int, ee, cfg: TerminationConfig):
    xp, ee = xp_of(rel.body_pos_w, robot.body_pos_w), np.asarray(ee)
    return xp.any(xp.abs(rel.body_pos_w[ee, 2] - robot.body_pos_w[ee, 2]) > cfg.end_effector_height)


def gravity(robot: RobotView, ref: Frame, rel: Relative, anchor: int, ee, cfg: TerminationConfig):
    """PBHC's: the gravity in the pelvis frame tilted, ||(g_x, g_y)|| > ``cfg.gravity_xy``."""
    g = R.gravity_in_frame(robot.body_quat_w[0])
    return xp_of(g).sqrt(g[0] ** 2 + g[1] ** 2) > cfg.gravity_xy


def motion_far(robot: RobotView, ref: Frame, rel: Relative, anchor: int, ee, cfg: TerminationConfig,
               threshold=None):
    """PBHC's: any body (hands and head among them) farther than ``threshold`` (default
    ``cfg.motion_far``) from its reference position, in the world frame."""
    xp = xp_of(robot.body_pos_w, ref.body_pos_w)
    dist = xp.sqrt(xp.sum((ref.body_pos_w - robot.body_pos_w) ** 2, axis=-1))
    return xp.any(dist > (cfg.motion_far if threshold is None else threshold))


FALL_FNS = {
    "anchor_height": anchor_height,
    "anchor_orientation": anchor_orientation,
    "end_effector_height": end_effector_height,
    "gravity": gravity,
    "motion_far": motion_far,
}


def compute_falls(robot, ref, rel, anchor, ee, cfg: TerminationConfig, motion_far_threshold=None
                  ) -> tuple[jax.Array, dict]:
    """``(fell, {"termination/<term>": 0/1})`` of the configured falls (``cfg.terms``);
    ``motion_far_threshold`` replaces ``cfg.motion_far`` (the length curriculum's current value)."""
    def one(name):
        if name == "motion_far":
            return motion_far(robot, ref, rel, anchor, ee, cfg, motion_far_threshold)
        return FALL_FNS[name](robot, ref, rel, anchor, ee, cfg)
    terms = {name: one(name) for name in cfg.terms}
    xp = xp_of(*terms.values())
    fell = xp.zeros((), bool)
    for v in terms.values():
        fell = fell | v
    return fell, {f"termination/{k}": v.astype(xp.float32) for k, v in terms.items()}


MAX_ABS_QVEL = 200.0   # rad/s or m/s: far beyond anything the G1 reaches; above it the step diverged


def physics_ok(data) -> jax.Array:
    """False when the physics state went non-finite or diverged (the NaN guard)."""
    finite = jnp.isfinite(data.qpos).all() & jnp.isfinite(data.qvel).all()
    return finite & (jnp.max(jnp.abs(data.qvel)) < MAX_ABS_QVEL)
