"""Observation builders: each returns a flat vector; ``POLICY_TERMS`` / ``CRITIC_TERMS`` give the
declared order in which they are concatenated (documented in docs/environment.md, "Observations").

The terms are pure functions of an ``ObsContext`` (the robot's ``RobotView``, one reference frame
and the step's scalars) and take numpy or jax arrays alike (``pmx.xp``): the MJX training env and
the CPU evaluation of a bundle (``pmx.eval.rollout``) build their observations with them. The ONNX
controller check (``pmx.eval.onnx_rollout``) deliberately does not: it has its own implementation of
BeyondMimic's terms, so that the two can disagree when an exported layout is wrong. ``context`` makes the context from a ``SceneIndex``; ``build``
concatenates terms and adds the configured noise.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from pmx import rotations as R
from pmx.sim.commands import Frame
from pmx.sim.config import NoiseConfig
from pmx.g1 import constants as g1
from pmx.sim.quantities import RobotView, SceneIndex
from pmx.xp import xp_of


@struct.dataclass
class ObsContext:
    """What the terms read. ``ref`` is a ``Frame`` or any record with its ``joint_pos``,
    ``joint_vel``, ``body_pos_w`` and ``body_quat_w``, whose bodies are indexed like the robot's
    unless ``ref_anchor`` gives the reference's own index of the anchor body."""
    robot: RobotView
    ref: Frame
    anchor: int = struct.field(pytree_node=False)
    tracked: tuple = struct.field(pytree_node=False)
    default_joint_pos: jax.Array = None   # (29,) incl. the per-env randomised offset
    last_action: jax.Array = None
    o_ref: jax.Array = None
    o_robot: jax.Array = None
    ref_anchor: int | None = struct.field(pytree_node=False, default=None)


def context(view: RobotView, ref: Frame, idx: SceneIndex, default_joint_pos, last_action,
            o_ref=None, o_robot=None) -> ObsContext:
    """The context of one step: the anchor and tracked bodies of the scene ``idx``."""
    return ObsContext(robot=view, ref=ref, anchor=idx.anchor, tracked=tuple(int(i) for i in idx.tracked),
                      default_joint_pos=default_joint_pos, last_action=last_action, o_ref=o_ref, o_robot=o_robot)


def _ref_anchor(c: ObsContext) -> int:
    return c.anchor if c.ref_anchor is None else c.ref_anchor


def command(c: ObsContext):
    xp = xp_of(c.ref.joint_pos)
    return xp.concatenate([c.ref.joint_pos, c.ref.joint_vel])


def anchor_rel_quat(c: ObsContext):
    """The reference anchor's orientation in the robot anchor's frame (a quaternion)."""
    return R.quat_mul(R.quat_conj(c.robot.body_quat_w[c.anchor]), c.ref.body_quat_w[_ref_anchor(c)])


def motion_anchor_pos_b(c: ObsContext):
    a = c.anchor
    return R.quat_rotate_inv(c.robot.body_quat_w[a], c.ref.body_pos_w[_ref_anchor(c)] - c.robot.body_pos_w[a])


def motion_anchor_ori_b(c: ObsContext):
    return R.quat_to_6d(anchor_rel_quat(c))


def base_lin_vel(c: ObsContext):
    return c.robot.base_lin_vel_b


def base_ang_vel(c: ObsContext):
    return c.robot.base_ang_vel_b


def joint_pos_rel(c: ObsContext):
    return c.robot.joint_pos - c.default_joint_pos


def joint_vel_rel(c: ObsContext):
    return c.robot.joint_vel


def actions(c: ObsContext):
    return c.last_action


def body_pos_b(c: ObsContext):
    xp = xp_of(c.robot.body_pos_w)
    a, t = c.anchor, np.asarray(c.tracked)
    q = xp.broadcast_to(c.robot.body_quat_w[a], (t.shape[0], 4))
    return R.quat_rotate_inv(q, c.robot.body_pos_w[t] - c.robot.body_pos_w[a]).reshape(-1)


def body_ori_b(c: ObsContext):
    xp = xp_of(c.robot.body_quat_w)
    a, t = c.anchor, np.asarray(c.tracked)
    q = xp.broadcast_to(R.quat_conj(c.robot.body_quat_w[a]), (t.shape[0], 4))
    return R.quat_to_6d(R.quat_mul(q, c.robot.body_quat_w[t])).reshape(-1)


def ref_body_pos_b(c: ObsContext):
    """The reference's tracked-body positions in its own anchor frame (PBHC's critic input)."""
    xp = xp_of(c.ref.body_pos_w)
    a, t = _ref_anchor(c), np.asarray(c.tracked)
    q = xp.broadcast_to(c.ref.body_quat_w[a], (t.shape[0], 4))
    return R.quat_rotate_inv(q, c.ref.body_pos_w[t] - c.ref.body_pos_w[a]).reshape(-1)


def pressure_reference(c: ObsContext):
    xp = xp_of(c.o_ref, c.o_robot)
    return xp.stack([xp.asarray(c.o_ref), xp.asarray(c.o_robot)])


OBS_FNS = {
    "command": command, "motion_anchor_pos_b": motion_anchor_pos_b,
    "motion_anchor_ori_b": motion_anchor_ori_b, "base_lin_vel": base_lin_vel,
    "base_ang_vel": base_ang_vel, "joint_pos_rel": joint_pos_rel, "joint_vel_rel": joint_vel_rel,
    "actions": actions, "body_pos_b": body_pos_b, "body_ori_b": body_ori_b,
    "pressure_reference": pressure_reference, "ref_body_pos_b": ref_body_pos_b,
}

POLICY_TERMS = ("command", "motion_anchor_pos_b", "motion_anchor_ori_b", "base_lin_vel",
                "base_ang_vel", "joint_pos_rel", "joint_vel_rel", "actions")
POLICY_TERMS_NO_STATE_ESTIMATION = ("command", "motion_anchor_ori_b", "base_ang_vel",
                                    "joint_pos_rel", "joint_vel_rel", "actions")


def policy_terms(state_estimation: bool = True) -> tuple:
    """The policy's terms; without state estimation no anchor position and base linear velocity."""
    return POLICY_TERMS if state_estimation else POLICY_TERMS_NO_STATE_ESTIMATION


CRITIC_TERMS = ("command", "motion_anchor_pos_b", "motion_anchor_ori_b", "body_pos_b", "body_ori_b",
                "base_lin_vel", "base_ang_vel", "joint_pos_rel", "joint_vel_rel", "actions",
                "pressure_reference")


_J, _B = g1.NUM_JOINTS, len(g1.TRACKED_BODIES)
TERM_SIZES = {"command": 2 * _J, "motion_anchor_pos_b": 3, "motion_anchor_ori_b": 6, "base_lin_vel": 3,
              "base_ang_vel": 3, "joint_pos_rel": _J, "joint_vel_rel": _J, "actions": _J,
              "body_pos_b": 3 * _B, "body_ori_b": 6 * _B, "pressure_reference": 2,
              "ref_body_pos_b": 3 * _B}


def noise_draws(rng: jax.Array, terms, noise: NoiseConfig) -> list:
    """The additive noise of each term (None where it has none): one key per term from
    ``jax.random.split(rng, len(terms))``, uniform with the term's half-width."""
    keys = jax.random.split(rng, len(terms))
    out = []
    for name, key in zip(terms, keys):
        width = getattr(noise, name, 0.0) if noise.enabled else 0.0
        out.append(jax.random.uniform(key, (TERM_SIZES[name],), minval=-width, maxval=width) if width else None)
    return out


def noise_vector(rng: jax.Array, terms, noise: NoiseConfig) -> jax.Array:
    """The noise ``build`` adds with ``rng`` to the concatenated ``terms`` (zeros where a term has none)."""
    draws = noise_draws(rng, terms, noise)
    return jnp.concatenate([jnp.zeros(TERM_SIZES[n], jnp.float32) if d is None else d
                            for n, d in zip(terms, draws)])


def build(c: ObsContext, terms, noise: NoiseConfig | None = None, rng: jax.Array | None = None):
    """Concatenate ``terms`` in order; with ``noise`` enabled and a key ``rng`` add uniform noise
    per term (``noise_draws``)."""
    parts = [OBS_FNS[name](c) for name in terms]
    if noise is not None and noise.enabled and rng is not None:
        parts = [v if n is None else v + n for v, n in zip(parts, noise_draws(rng, terms, noise))]
    return xp_of(*parts).concatenate(parts)


def layout(terms, sizes: dict = TERM_SIZES) -> list[tuple[str, int, int]]:
    """(name, start, stop) of each term in the concatenated vector."""
    out, i = [], 0
    for name in terms:
        out.append((name, i, i + sizes[name]))
        i += sizes[name]
    return out
