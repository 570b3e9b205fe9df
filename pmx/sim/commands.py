"""The motion command: the reference motions as device arrays, their per-frame lookup, and
BeyondMimic's adaptive start sampling (failure statistics per 1-s bin of each clip), with the clip of
a motion library drawn by duration and failure rate.

A motion library of C clips lives on device as one ``MotionRef`` whose leaves are (C, T_max, ...),
each clip padded to the longest by repeating its last frame, with ``clip_frames`` (C,) the clip
lengths; ``frame_at(ref, t, clip)`` clips ``t`` into the clip's own frames, so a world never reads
past its clip's end. A single motion is a C = 1 library. (``motion_ref_from_motion`` still gives the
one-clip (T, ...) layout without ``clip_frames`` that the CPU evaluation reads.)

Everything here is a pure function over small pytrees. ``MotionRef`` holds what the robot tracks
(kinematics and contact labels); a ``Frame`` is that pytree at one time index, so a new reference
field is declared once. The task parameters that change while training (the pressure reference
o_ref, the sampling statistics, PBHC's tracking factors) are not part of the motion: the
environment reads them from ``TaskParams``, passed to ``reset``/``step`` from outside. ``TaskParams``
owns nothing while training: the trainer builds it each iteration from the states that own the
values (``pmx.rl.train.task_params``: o_ref from the curriculum state, the factors from the
adaptive tracking state). The motion file's o_ref (``Motion.pressure_offset``) is only the starting
value (``initial_task_params``).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from pmx.sim.config import SamplingConfig


@struct.dataclass
class MotionRef:
    """Motions at the control rate, on device. Shapes: C clips of at most T frames (a library, with
    ``clip_frames``) or one clip of T frames (``clip_frames`` None, the leading C axis absent);
    J=29 joints, B bodies."""
    joint_pos: jax.Array        # (C, T, J)
    joint_vel: jax.Array        # (C, T, J)
    body_pos_w: jax.Array       # (C, T, B, 3)
    body_quat_w: jax.Array      # (C, T, B, 4) w x y z
    body_lin_vel_w: jax.Array   # (C, T, B, 3)
    body_ang_vel_w: jax.Array   # (C, T, B, 3)
    root_pos_w: jax.Array       # (C, T, 3)   free-joint position (pelvis)
    root_quat_w: jax.Array      # (C, T, 4)
    root_lin_vel_w: jax.Array   # (C, T, 3)
    root_ang_vel_w: jax.Array   # (C, T, 3)
    foot_contact: jax.Array     # (C, T, 2) human contact labels [left, right]
    clip_frames: jax.Array | None = None   # (C,) int32 frames of each clip; None: one (T, ...) clip

    @property
    def num_frames(self) -> int:
        """T (of the whole reference, the longest clip of a library; not meaningful on a ``Frame``)."""
        return self.joint_pos.shape[0 if self.clip_frames is None else 1]

    @property
    def num_clips(self) -> int:
        return 1 if self.clip_frames is None else self.clip_frames.shape[0]


# One reference frame: a MotionRef whose leaves have lost the clip and time axes (``frame_at``).
Frame = MotionRef


def reference_bytes(ref: MotionRef) -> int:
    """Device memory of a reference: the bytes of its leaves."""
    return int(sum(x.size * x.dtype.itemsize for x in jax.tree_util.tree_leaves(ref)))


@struct.dataclass
class TaskParams:
    """What the environment reads besides the motion, shared by all worlds. A view handed in by the
    caller: the trainer builds it each iteration from the states that own these values
    (``pmx.rl.train.task_params``), the evaluator from the policy bundle."""
    o_ref: jax.Array            # (C, T) pressure reference the reward compares against, per clip and frame
    bin_failed: jax.Array       # (C, n_bins) smoothed failure statistics per clip for adaptive sampling
    # name -> tracking factor sigma of an exponential reward term, adapted by the trainer (PBHC,
    # pmx.rl.adaptive_tracking); empty for fixed factors (the reward then uses std**2)
    tracking_sigma: dict = struct.field(default_factory=dict)
    clip_failed: jax.Array | None = None   # (C,) EMA of each clip's failure rate (clip sampling); None: zeros
    # PBHC's length curriculum (pmx.rl.length_curriculum): the motion_far threshold and the penalty
    # scale; None: TerminationConfig.motion_far and no scaling
    motion_far: jax.Array | None = None
    penalty_scale: jax.Array | None = None


def frame_at(ref: MotionRef, t, clip=None) -> Frame:
    """Frame ``t`` of every field of ``ref``: of clip ``clip`` of a library (t clipped into
    [0, clip_frames[clip] - 1]), or of a one-clip reference (t clipped into [0, T-1], no ``clip``).
    One gather per field."""
    if ref.clip_frames is None:
        if clip is not None:
            raise ValueError("frame_at: a clip index for a one-clip reference (motion_ref_from_motion)")
        t = jnp.clip(t, 0, ref.num_frames - 1)
        return jax.tree_util.tree_map(lambda x: x[t], ref)
    if clip is None:
        raise ValueError("frame_at: a library reference needs the clip index")
    t = jnp.clip(t, 0, ref.clip_frames[clip] - 1)
    return jax.tree_util.tree_map(lambda x: x[clip, t], ref.replace(clip_frames=None))


def num_bins(num_frames: int, fps: float, cfg: SamplingConfig) -> int:
    """BeyondMimic's bin count, floor(T / frames per bin_seconds) + 1: bins of about bin_seconds. The
    floor is BeyondMimic's; the tolerance keeps a product that lands a rounding error above a whole
    number of frames (1.1 s x 50 fps = 55.00000000000001) from losing a bin."""
    return math.floor(num_frames / (cfg.bin_seconds * fps) + 1e-9) + 1


def bin_width(num_frames: int, fps: float, cfg: SamplingConfig) -> float:
    """Frames per bin: the num_frames - 1 possible start frames split evenly over the bins (as
    BeyondMimic's sampler spreads its bins over the clip), so that no bin is a short remainder."""
    return (num_frames - 1) / num_bins(num_frames, fps, cfg)


@dataclasses.dataclass(frozen=True)
class ClipTable:
    """Static (host) per-clip constants of the sampler, from the clip frame counts: numpy arrays
    that enter jitted code as constants. ``floor`` is BeyondMimic's uniform floor uniform_ratio / n
    and ``width`` the bin width, both rounded once to float32 (as a Python float entering float32
    arithmetic is), so a one-clip library computes exactly what a single clip did."""
    frames: np.ndarray      # (C,) int32
    n_bins: np.ndarray      # (C,) int32
    width: np.ndarray       # (C,) float32 frames per bin
    floor: np.ndarray       # (C,) float32 uniform_ratio / n_bins
    duration: np.ndarray    # (C,) float32 seconds, (frames - 1) / fps

    @property
    def num_clips(self) -> int:
        return int(self.frames.shape[0])

    @property
    def max_bins(self) -> int:
        return int(self.n_bins.max())


def clip_table(frame_counts, fps: float, cfg: SamplingConfig) -> ClipTable:
    frames = [int(f) for f in np.asarray(frame_counts).reshape(-1)]
    if not frames or min(frames) < 2:
        raise ValueError(f"every clip needs at least 2 frames, got frame counts {frames}")
    n = [num_bins(f, fps, cfg) for f in frames]
    return ClipTable(frames=np.asarray(frames, np.int32), n_bins=np.asarray(n, np.int32),
                     width=np.asarray([bin_width(f, fps, cfg) for f in frames], np.float32),
                     floor=np.asarray([cfg.uniform_ratio / k for k in n], np.float32),
                     duration=np.asarray([(f - 1) / fps for f in frames], np.float32))


def initial_task_params(o_human, table: ClipTable, cfg: SamplingConfig) -> TaskParams:
    """o_ref = ``o_human`` (C, T), the clips' ``pressure_offset`` (padded), and empty sampling
    statistics: (C, max bins) bin failures, (C,) clip failure rates."""
    o_human = jnp.asarray(np.asarray(o_human), jnp.float32)
    if o_human.ndim != 2 or o_human.shape[0] != table.num_clips:
        raise ValueError(f"o_human must be ({table.num_clips}, T), got shape {o_human.shape}")
    return TaskParams(o_ref=o_human, bin_failed=jnp.zeros((table.num_clips, table.max_bins), jnp.float32),
                      clip_failed=jnp.zeros((table.num_clips,), jnp.float32))


def sampling_probabilities(bin_failed: jax.Array, n_bins, floor, cfg: SamplingConfig) -> jax.Array:
    """One clip's bin probabilities: failure statistics ``bin_failed`` (n_max,) plus the uniform
    floor, smoothed towards earlier bins within the clip's ``n_bins`` bins, normalised; the padded
    bins (index >= n_bins) get probability exactly 0."""
    n = bin_failed.shape[0]
    p = bin_failed + floor
    idx = jnp.arange(n)
    if cfg.kernel_size > 1:
        # bin i also gets weight from the bins after it (a failure at i makes earlier starts likely),
        # the clip's last bin standing in for those past its end
        w = cfg.kernel_lambda ** jnp.arange(cfg.kernel_size)
        p = sum(w[k] * p[jnp.minimum(idx + k, n_bins - 1)] for k in range(cfg.kernel_size)) / jnp.sum(w)
    if not cfg.enabled:
        p = jnp.ones_like(p)
    p = jnp.where(idx < n_bins, p, 0.0)
    return p / jnp.sum(p)


def clip_probabilities(clip_failed: jax.Array, table: ClipTable, cfg: SamplingConfig) -> jax.Array:
    """p_c proportional to duration_c x (clip_uniform + clip_failed_c); by duration alone when
    adaptive sampling is off."""
    d = jnp.asarray(table.duration)
    w = d * (cfg.clip_uniform + clip_failed) if cfg.enabled else d
    return w / jnp.sum(w)


def bin_start_frames(b, num_frames, width):
    """The start frames [lo, hi) of bin ``b`` of a clip of ``num_frames`` frames and bin ``width``:
    the frames f with b <= f / width < b + 1 (the rule ``update_bin_failures`` files a failure by),
    so the bins partition the start frames 0 .. num_frames - 2 (the last frame cannot start an
    episode: nothing is left to track). Only a bin narrower than one frame (bin_seconds * fps < 1)
    is widened to one frame."""
    lo = jnp.minimum(jnp.ceil(b * width).astype(jnp.int32), num_frames - 2)
    hi = jnp.minimum(jnp.ceil((b + 1) * width).astype(jnp.int32), num_frames - 1)
    return lo, jnp.maximum(hi, lo + 1)


CLIP_KEY = 0x636C6970   # fold_in data of the clip draw ("clip"): the bin and frame keys stay a single clip's


def sample_start(rng: jax.Array, params: TaskParams, table: ClipTable, cfg: SamplingConfig):
    """``(clip, frame)``: a clip by ``clip_probabilities``, a bin of that clip by its adaptive
    probabilities, then uniform over the bin's start frames. The clip's key is
    ``fold_in(rng, CLIP_KEY)``, the bin's and frame's ``split(rng)`` as for a single clip."""
    k_bin, k_in = jax.random.split(rng)
    if params.bin_failed.shape != (table.num_clips, table.max_bins):
        raise ValueError(f"bin_failed has shape {params.bin_failed.shape}, the library's "
                         f"{table.num_clips} clips need ({table.num_clips}, {table.max_bins})")
    if table.num_clips == 1:
        clip = jnp.zeros((), jnp.int32)
    else:
        clip_failed = jnp.zeros((table.num_clips,)) if params.clip_failed is None else params.clip_failed
        clip = jax.random.choice(jax.random.fold_in(rng, CLIP_KEY), table.num_clips,
                                 p=clip_probabilities(clip_failed, table, cfg)).astype(jnp.int32)
    n_bins, floor = jnp.asarray(table.n_bins)[clip], jnp.asarray(table.floor)[clip]
    probs = sampling_probabilities(params.bin_failed[clip], n_bins, floor, cfg)
    b = jax.random.choice(k_bin, probs.shape[0], p=probs)
    lo, hi = bin_start_frames(b, jnp.asarray(table.frames)[clip], jnp.asarray(table.width)[clip])
    return clip, jax.random.randint(k_in, (), lo, hi)


def update_bin_failures(bin_failed: jax.Array, failed: jax.Array, clip: jax.Array, frame: jax.Array,
                        table: ClipTable, cfg: SamplingConfig) -> jax.Array:
    """EMA of the failure counts per clip and bin, ``bin_failed`` (C, n_max). ``failed`` (N,) bool,
    ``clip`` / ``frame`` (N,) int: the clip and frame at which each environment's episode terminated
    (only failures count; time-outs do not), filed into bin floor(frame / width_clip) of its clip
    (the last frame into the clip's last bin). One reduction over the flattened (clip, bin) ids."""
    c, n = bin_failed.shape
    if (c, n) != (table.num_clips, table.max_bins):
        raise ValueError(f"bin_failed has shape {bin_failed.shape}, the library's {table.num_clips} clips "
                         f"need ({table.num_clips}, {table.max_bins})")
    clip = jnp.asarray(clip, jnp.int32)
    nb = jnp.asarray(table.n_bins)[clip]
    b = jnp.clip(jnp.floor(frame / jnp.asarray(table.width)[clip]).astype(jnp.int32), 0, nb - 1)
    counts = jax.ops.segment_sum(failed.astype(jnp.float32), clip * n + b, num_segments=c * n).reshape(c, n)
    return cfg.ema_alpha * counts + (1.0 - cfg.ema_alpha) * bin_failed


def clip_counts(flag: jax.Array, ended: jax.Array, clip: jax.Array, num_clips: int):
    """(C,) counts of the ended episodes with ``flag`` and (C,) counts of all ended episodes, per
    clip: two segment sums over the flattened transitions."""
    clip = jnp.asarray(clip, jnp.int32).reshape(-1)
    ended = jnp.asarray(ended, bool).reshape(-1)
    hit = jax.ops.segment_sum((ended & jnp.asarray(flag, bool).reshape(-1)).astype(jnp.float32), clip, num_clips)
    return hit, jax.ops.segment_sum(ended.astype(jnp.float32), clip, num_clips)


def update_clip_failures(clip_failed: jax.Array, failed: jax.Array, ended: jax.Array, clip: jax.Array,
                         cfg: SamplingConfig) -> jax.Array:
    """EMA of each clip's failure rate: failures / episodes ended of that clip (``failed``, ``ended``,
    ``clip`` over all transitions of an iteration); clips with no ended episode keep their value."""
    fails, eps = clip_counts(failed, ended, clip, clip_failed.shape[0])
    rate = fails / jnp.maximum(eps, 1.0)
    moved = cfg.clip_ema_alpha * rate + (1.0 - cfg.clip_ema_alpha) * clip_failed
    return jnp.where(eps > 0, moved, clip_failed)


def _ref_arrays(motion, root_body_index: int = 0) -> dict[str, np.ndarray]:
    f32 = lambda a: np.asarray(a, np.float32)  # noqa: E731
    return dict(
        joint_pos=f32(motion.joint_pos), joint_vel=f32(motion.joint_vel),
        body_pos_w=f32(motion.body_pos_w), body_quat_w=f32(motion.body_quat_w),
        body_lin_vel_w=f32(motion.body_lin_vel_w), body_ang_vel_w=f32(motion.body_ang_vel_w),
        root_pos_w=f32(motion.body_pos_w[:, root_body_index]),
        root_quat_w=f32(motion.body_quat_w[:, root_body_index]),
        root_lin_vel_w=f32(motion.body_lin_vel_w[:, root_body_index]),
        root_ang_vel_w=f32(motion.body_ang_vel_w[:, root_body_index]),
        foot_contact=np.asarray(motion.foot_contact, bool))


def motion_ref_from_motion(motion, root_body_index: int = 0) -> MotionRef:
    """Device arrays of one ``pmx.motion.Motion`` (already at the control rate, bodies in model
    order), in the one-clip (T, ...) layout."""
    return MotionRef(**{k: jnp.asarray(v) for k, v in _ref_arrays(motion, root_body_index).items()})


def pad_frames(a: np.ndarray, length: int) -> np.ndarray:
    """``a`` (T, ...) padded along its first axis to ``length`` by repeating its last frame."""
    a = np.asarray(a)
    return np.concatenate([a, np.repeat(a[-1:], length - a.shape[0], axis=0)]) if a.shape[0] < length else a


def library_ref(motions, root_body_index: int = 0) -> MotionRef:
    """Device arrays of several motions (a ``MotionLibrary``'s ``motions``): leaves (C, T_max, ...),
    each clip padded by repeating its last frame, and ``clip_frames`` (C,)."""
    per_clip = [_ref_arrays(m, root_body_index) for m in motions]
    t_max = max(a["joint_pos"].shape[0] for a in per_clip)
    stacked = {k: jnp.asarray(np.stack([pad_frames(a[k], t_max) for a in per_clip])) for k in per_clip[0]}
    frames = jnp.asarray([a["joint_pos"].shape[0] for a in per_clip], jnp.int32)
    return MotionRef(**stacked, clip_frames=frames)
