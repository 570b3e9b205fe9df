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
from pmx.sim.config import PBHC_HISTORY_NAME, PBHC_OBS_NAMES, NoiseConfig, ProprioObsConfig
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
    phase: jax.Array = None          # t / T of the clip (PBHC's ref_motion_phase)


def context(view: RobotView, ref: Frame, idx: SceneIndex, default_joint_pos, last_action,
            o_ref=None, o_robot=None, phase=None) -> ObsContext:
    """The context of one step: the anchor and tracked bodies of the scene ``idx``."""
    return ObsContext(robot=view, ref=ref, anchor=idx.anchor, tracked=tuple(int(i) for i in idx.tracked),
                      default_joint_pos=default_joint_pos, last_action=last_action, o_ref=o_ref, o_robot=o_robot,
                      phase=phase)


def motion_phase(frame, num_frames):
    """t / T: frame ``frame`` of a clip of ``num_frames`` frames, 0 at its first frame and 1 at its last."""
    xp = xp_of(frame, num_frames)
    return xp.asarray(frame, xp.float32) / xp.maximum(xp.asarray(num_frames, xp.float32) - 1.0, 1.0)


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


def projected_gravity(c: ObsContext):
    """Gravity's direction in the root (pelvis) frame."""
    return R.gravity_in_frame(c.robot.body_quat_w[0])


def phase(c: ObsContext):
    xp = xp_of(c.phase)
    return xp.reshape(xp.asarray(c.phase, xp.float32), (1,))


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
    "projected_gravity": projected_gravity, "motion_phase": phase,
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
              "ref_body_pos_b": 3 * _B, "projected_gravity": 3, "motion_phase": 1}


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


# ------------------------------------------------------------------------ PBHC's actor observation
# One frame of ``ProprioObsConfig.terms`` (scaled, noisy) per control step; the env state carries the
# ``history`` frames before it as an (H, D) array, row 0 the newest (``push_history``), zeros after a
# reset. The actor sees the current frame and the history in PBHC's order (``proprio_order``).

def frame_size(cfg: ProprioObsConfig) -> int:
    return sum(TERM_SIZES[n] for n in cfg.terms)


def term_scale(terms, scales: dict) -> np.ndarray:
    """float32 of the concatenated ``terms``: each entry's scale (``scales[term]``, 1 where a term has none)."""
    return np.concatenate([np.full(TERM_SIZES[n], scales.get(n, 1.0), np.float32) for n in terms])


def frame_scale(cfg: ProprioObsConfig) -> np.ndarray:
    """(D,) float32: each frame entry's scale (``cfg.scales``, 1 where a term has none)."""
    return term_scale(cfg.terms, cfg.scales)


def frame_noise(rng: jax.Array, cfg: ProprioObsConfig) -> jax.Array:
    """(D,) the frame's additive noise before scaling: per term U(-w, w), w = ``cfg.noise`` (0: none),
    one key per term from ``jax.random.split(rng, len(cfg.terms))``."""
    keys = jax.random.split(rng, len(cfg.terms))
    return jnp.concatenate([jax.random.uniform(k, (TERM_SIZES[n],), minval=-cfg.noise.get(n, 0.0),
                                               maxval=cfg.noise.get(n, 0.0)) for n, k in zip(cfg.terms, keys)])


def proprio_frame(c: ObsContext, cfg: ProprioObsConfig, noise=None):
    """(D,) one frame: (terms + ``noise``) * scale, PBHC's (value + noise) * obs_scale."""
    x = build(c, cfg.terms)
    if noise is not None:
        x = x + noise
    return (x * frame_scale(cfg)).astype(np.float32)


def push_history(history, frame):
    """The history after ``frame``: (H, D) with ``frame`` as row 0 and the oldest row dropped."""
    xp = xp_of(history, frame)
    return xp.concatenate([frame[None], history[:-1]], axis=0)


def proprio_order(cfg: ProprioObsConfig) -> np.ndarray:
    """Indices into ``concatenate([frame, history.reshape(-1)])`` that give PBHC's actor layout:
    its terms and the history block sorted by PBHC's names (``PBHC_OBS_NAMES``, the block as
    ``history_actor``); inside the block term by term (sorted the same way), each term's H frames
    newest first."""
    d, h = frame_size(cfg), cfg.history
    spans = {n: (a, b) for n, a, b in layout(cfg.terms)}
    hist = d + np.arange(h * d).reshape(h, d)
    by_name = sorted(cfg.terms, key=lambda n: PBHC_OBS_NAMES[n])
    pieces = []
    for key in sorted([PBHC_OBS_NAMES[n] for n in cfg.terms] + [PBHC_HISTORY_NAME]):
        if key == PBHC_HISTORY_NAME:
            pieces += [hist[:, spans[n][0]:spans[n][1]].reshape(-1) for n in by_name]
        else:
            n = next(t for t in cfg.terms if PBHC_OBS_NAMES[t] == key)
            pieces.append(np.arange(*spans[n]))
    return np.concatenate(pieces)


def proprio_layout(cfg: ProprioObsConfig, num_clips: int = 1) -> list[tuple[str, int, int]]:
    """(name, start, stop) of each piece of the actor vector (``proprio_obs``): the current frame's
    terms by their pmx names, ``history/<term>`` blocks, and ``clip_one_hot`` for a library."""
    spans = layout(cfg.terms)
    d = frame_size(cfg)
    owner = {}
    for n, a, b in spans:
        owner.update({i: n for i in range(a, b)})
        owner.update({d + k * d + i: f"history/{n}" for k in range(cfg.history) for i in range(a, b)})
    out, order = [], proprio_order(cfg)
    for pos, i in enumerate(order):
        name = owner[int(i)]
        if out and out[-1][0] == name:
            out[-1] = (name, out[-1][1], pos + 1)
        else:
            out.append((name, pos, pos + 1))
    if clip_one_hot_size(cfg, num_clips):
        out.append(("clip_one_hot", len(order), len(order) + num_clips))
    return out


def clip_one_hot_size(cfg: ProprioObsConfig, num_clips: int) -> int:
    return num_clips if cfg.clip_one_hot and num_clips > 1 else 0


def proprio_obs(frame, history, cfg: ProprioObsConfig, clip_one_hot=None):
    """PBHC's actor vector: the frame and its history in ``proprio_order``, then the clip's one-hot
    (a motion library) when given."""
    xp = xp_of(frame, history)
    x = xp.concatenate([frame, history.reshape(-1)])[proprio_order(cfg)]
    return x if clip_one_hot is None else xp.concatenate([x, xp.asarray(clip_one_hot, x.dtype)])


def proprio_size(cfg: ProprioObsConfig, num_clips: int = 1) -> int:
    return (cfg.history + 1) * frame_size(cfg) + clip_one_hot_size(cfg, num_clips)
