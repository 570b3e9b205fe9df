"""PSP's two-stage pressure curriculum (PressMimic, "two-stage pressure curriculum").

Stage 1: the reward compares the robot's pressure offset o_R(t) against the fixed human reference
o_human(t). Once a training metric passes a threshold (``maybe_switch``), stage 2 starts: at the end
of each episode the finished environments are ranked by episode return, the best ``top_percentile``
per cent are kept, their recorded o_R is averaged per motion frame (o*), and the reference moves
toward it by EMA, o_ref <- (1 - kappa) o_ref + kappa o*, on the frames that some kept episode
covered (other frames keep their value exactly). The finished environments' records are cleared.

Motion libraries: o_ref and o_human are (C, T_max), one row per clip; an environment's record row
(T_max,) is indexed by its frame within its own clip, and the clip of each finished episode
(``info["done_clip"]``) is passed to ``finish_episodes``. Episodes are ranked against the finished
episodes of the same clip only (returns of different clips are not comparable: clips differ in
difficulty and length), o* of a clip comes from that clip's kept episodes, and each clip whose kept
count reaches ``min_episodes`` moves on its covered frames. All of it is one jitted reduction over
the environments (a sort by (clip, return) and a (C, N) x (N, T) product), no loop over clips. The
stage switch is library-wide. With one clip every step equals the single-clip rule exactly.

Everything is a pure, jit-able function over ``CurriculumState`` (a flax struct pytree) with arrays
of shape (N,) per call, so a trainer can run ``step_update`` inside ``jax.lax.scan`` over rollout
steps. ``CurriculumConfig`` is a frozen (hashable) dataclass: close over it or pass it as a static
argument. ``CurriculumState.o_ref`` is the one owner of the reference while training: it starts as
the motion file's o_ref (``init``), and the trainer hands this array itself to the environment as
``TaskParams.o_ref`` at the start of every rollout (``pmx.rl.train.task_params``); nothing copies it
back.

Ordering convention for a step (what ``step_update`` does, and what ``step_inputs`` extracts from
the environment's ``brax`` State after ``VecTrackingEnv.step``):

1. ``record`` the o_R of this step's transition at the motion frame it was measured at, in every
   world, including the worlds whose episode ended at this step (their terminal transition belongs
   to the finished episode). Because the environment auto-resets finished worlds, on a done step
   ``info["frame"]`` and ``info["o_robot"]`` already belong to the fresh episode (frame = new start
   frame, o_robot = o_ref placeholder). The transition's own values are ``info["done_frame"]`` (the
   stepped frame; it equals ``info["frame"]`` in worlds that did not finish) and
   ``metrics["pressure/o_robot"]`` (o_R of the stepped physics in every world, 0 where the physics
   went non-finite; such worlds are excluded through ``valid = nan_reset == 0``).
2. ``finish_episodes`` for the worlds with ``done``: rank by ``info["completed_return"]``, keep the
   best, update o_ref (stage 2 only), and zero their rows, so that the next step records into the
   fresh episode's empty row. The reset state of the fresh episode itself carries no measured o_R
   and is never recorded; the new episode's record starts with its first stepped frame.

Percentile selection (per clip): among the D finished episodes of a clip in a call, k = clip(ceil(D *
top_percentile / 100), 1, D) (so a single finished episode keeps itself). Ties are inclusive: every finished episode
whose return is >= the k-th largest return is kept (the kept set can exceed k when returns tie at the
cut, and the result does not depend on the order of the environments). The update happens only when
the number kept is >= ``min_episodes``.

The EMA runs once per call of ``finish_episodes`` that keeps enough episodes, i.e. up to once per
environment step, as in the paper ("at the end of each episode"). With many environments several
episodes end in most steps, so kappa is the rate per step with finished episodes, not per iteration.

Switch metric (``maybe_switch``): the paper switches when "the mean episode reward exceeds a preset
threshold". Episode returns scale with episode length (which grows as the policy improves and is
capped by the motion length), so the default metric is the mean *per-step* reward of completed
episodes ("step_reward" = sum of completed returns / sum of their lengths, pooled), which is
independent of motion and episode length. BeyondMimic's rewards are scaled by the control dt, so a
perfect tracker earns about 0.1 per step (weights sum ~ 5 x dt 0.02); the default threshold 0.06 is
about 60 % of that. ``switch_metric="episode_return"`` uses the mean completed return instead (set
``switch_threshold`` accordingly). The state accumulates both statistics (``stats_*``) from the
finished episodes it sees; ``mean_metric`` reads them and ``reset_stats`` clears them (e.g. once per
iteration). The switch is strict (metric > threshold) and sticky.
"""

from __future__ import annotations

import dataclasses
from fractions import Fraction
from typing import Literal, get_args

import jax
import jax.numpy as jnp
import tyro
from flax import struct

SwitchMetric = Literal["step_reward", "episode_return"]
SWITCH_METRICS = get_args(SwitchMetric)


@dataclasses.dataclass(frozen=True)
class CurriculumConfig:
    """Static settings of the pressure curriculum (hashable; safe as a jit static argument). Each field's
    docstring is its help text: ``python -m pmx.train_policy`` exposes the fields as flags
    (``--switch-threshold``, ``--top-percentile``, ``--kappa``, ...; tyro); ``enabled`` is not a flag,
    ``--policy`` sets it."""
    enabled: tyro.conf.Suppress[bool] = True
    """run the curriculum (False for --policy beyondmimic: o_ref stays human, no work done)"""
    switch_metric: SwitchMetric = "step_reward"
    """metric of the stage switch (see the module docstring)"""
    switch_threshold: float = 0.06
    """stage 2 starts once the switch metric (by default the mean per-step reward of completed episodes) is
    strictly above this"""
    top_percentile: float = 20.0
    """n: keep the best n % of the episodes finished in a call"""
    kappa: float = 0.01
    """EMA factor toward o* per step with finished episodes"""
    min_episodes: int = 1
    """fewer kept episodes than this: no o_ref update in that call"""

    def __post_init__(self):
        if self.switch_metric not in SWITCH_METRICS:
            raise ValueError(f"switch_metric must be one of {SWITCH_METRICS}, got {self.switch_metric!r}")
        if not 0.0 < self.top_percentile <= 100.0:
            raise ValueError(f"top_percentile must be in (0, 100], got {self.top_percentile}")
        if not 0.0 <= self.kappa <= 1.0:
            raise ValueError(f"kappa must be in [0, 1], got {self.kappa}")
        if self.min_episodes < 1:
            raise ValueError(f"min_episodes must be >= 1, got {self.min_episodes}")


@struct.dataclass
class CurriculumState:
    """Curriculum pytree. N environments, C clips of at most T motion frames."""
    stage: jax.Array          # () int32, 1 or 2
    o_ref: jax.Array          # (C, T) float32 current reference per clip and frame
    o_human: jax.Array        # (C, T) float32 the human reference (never changes)
    record_sum: jax.Array     # (N, T) float32 sum of o_R per frame (of the world's clip) in the current episode
    record_count: jax.Array   # (N, T) int32 number of recorded o_R per motion frame
    ep_length: jax.Array      # (N,) int32 steps of the current episode seen by ``step_update``
    updates: jax.Array        # () int32 number of EMA updates applied
    kept_episodes: jax.Array  # () int32 number of episodes that went into EMA updates
    switched_at: jax.Array    # () int32 iteration of the stage-1 -> 2 switch, -1 before
    stats_return: jax.Array   # () float32 sum of completed returns since ``reset_stats``
    stats_steps: jax.Array    # () float32 sum of their lengths (from ``ep_length``)
    stats_episodes: jax.Array  # () float32 number of completed episodes

    @property
    def num_envs(self) -> int:
        return self.record_sum.shape[0]

    @property
    def num_frames(self) -> int:
        return self.record_sum.shape[1]

    @property
    def num_clips(self) -> int:
        return self.o_ref.shape[0]


def init(o_human, num_envs: int) -> CurriculumState:
    """Stage 1, o_ref = o_human ((C, T), or (T,) for one clip), empty records."""
    o_human = jnp.asarray(o_human, jnp.float32)
    if o_human.ndim == 1:
        o_human = o_human[None]
    if o_human.ndim != 2:
        raise ValueError(f"o_human must be (C, T) or (T,), got shape {o_human.shape}")
    t = o_human.shape[1]
    i32 = lambda v: jnp.asarray(v, jnp.int32)  # noqa: E731
    f32 = lambda v: jnp.asarray(v, jnp.float32)  # noqa: E731
    return CurriculumState(
        stage=i32(1), o_ref=o_human, o_human=o_human,
        record_sum=jnp.zeros((num_envs, t), jnp.float32),
        record_count=jnp.zeros((num_envs, t), jnp.int32),
        ep_length=jnp.zeros((num_envs,), jnp.int32),
        updates=i32(0), kept_episodes=i32(0), switched_at=i32(-1),
        stats_return=f32(0.0), stats_steps=f32(0.0), stats_episodes=f32(0.0))


def record(state: CurriculumState, frame, o_robot, active) -> CurriculumState:
    """Add o_R (N,) at each environment's motion frame (N,) where ``active`` (N,) bool (and o_R is
    finite). Frames are clipped into [0, T-1]. One scatter-add over the (N, T) table."""
    n, t = state.record_sum.shape
    frame = jnp.clip(jnp.asarray(frame, jnp.int32), 0, t - 1)
    o_robot = jnp.asarray(o_robot, jnp.float32)
    ok = jnp.asarray(active, bool) & jnp.isfinite(o_robot)
    rows = jnp.arange(n)
    return state.replace(
        record_sum=state.record_sum.at[rows, frame].add(jnp.where(ok, o_robot, 0.0)),
        record_count=state.record_count.at[rows, frame].add(ok.astype(jnp.int32)))


def keep_count(d, top_percentile: float, num_envs: int):
    """ceil(d * top_percentile / 100) for an int32 count d <= num_envs, exact (integer arithmetic on
    the percentile as a fraction a/b, b <= 1000) while it fits int32, else in float32."""
    fr = Fraction(top_percentile).limit_denominator(1000)
    a, b = fr.numerator, 100 * fr.denominator
    if num_envs * a + b < 2 ** 31:
        return (d * a + b - 1) // b
    return jnp.ceil(d.astype(jnp.float32) * (top_percentile / 100.0)).astype(jnp.int32)


def select_top(done, episode_return, top_percentile: float, clip=None, num_clips: int = 1):
    """(N,) bool: the finished episodes kept by the percentile rule within each clip (``clip`` (N,)
    int, default all 0; ties inclusive; see module docstring). Non-finished entries never take part;
    non-finite returns are never kept. One sort of the environments by (clip, -return): each clip's
    candidates are then a contiguous run, largest return first, and its cut is the k_c-th of them."""
    done = jnp.asarray(done, bool)
    ret = jnp.asarray(episode_return, jnp.float32)
    n = done.shape[0]
    clip = jnp.zeros((n,), jnp.int32) if clip is None else jnp.asarray(clip, jnp.int32)
    cand = done & jnp.isfinite(ret)
    d = jax.ops.segment_sum(cand.astype(jnp.int32), clip, num_segments=num_clips)   # (C,)
    k = jnp.clip(keep_count(d, top_percentile, n), 1, jnp.maximum(d, 1))
    group = jnp.where(cand, clip, num_clips)             # non-candidates sort after every clip
    _, neg = jax.lax.sort((group, jnp.where(cand, -ret, jnp.inf)), num_keys=2)
    first = jnp.cumsum(d) - d                           # where each clip's run starts
    cut = -neg[jnp.clip(first + k - 1, 0, n - 1)]       # (C,) the k_c-th largest return of clip c
    return cand & (ret >= cut[clip]) & (d[clip] > 0)


def clip_sums(weight, clip, num_clips: int, table):
    """(C, T): sum over environments of ``weight`` (N,) x ``table`` (N, T) per clip, one product of
    the (C, N) clip-weight matrix with the table. For one clip it is ``weight @ table`` itself."""
    if num_clips == 1:
        return (weight @ table)[None]
    w = jax.nn.one_hot(clip, num_clips, dtype=jnp.float32) * weight[:, None]   # (N, C)
    return w.T @ table


def finish_episodes(state: CurriculumState, done, episode_return, cfg: CurriculumConfig,
                    clip=None) -> CurriculumState:
    """End the episodes with ``done`` (N,) bool, whose returns are ``episode_return`` (N,)
    (``info["completed_return"]``) and clips ``clip`` (N,) (``info["done_clip"]``, default all 0):
    in stage 2 move each clip's o_ref toward the per-frame mean o_R of the best of its episodes, in
    both stages clear their records (rows of running episodes are kept) and add them to the switch
    statistics."""
    done = jnp.asarray(done, bool)
    ret = jnp.asarray(episode_return, jnp.float32)
    n_clips = state.num_clips
    clip = jnp.zeros(done.shape, jnp.int32) if clip is None else jnp.asarray(clip, jnp.int32)
    def update(_):
        keep = select_top(done, ret, cfg.top_percentile, clip, n_clips)
        n_keep = jax.ops.segment_sum(keep.astype(jnp.int32), clip, num_segments=n_clips)   # (C,)
        kf = keep.astype(jnp.float32)
        s = clip_sums(kf, clip, n_clips, state.record_sum)                        # (C, T) sums over kept envs
        c = clip_sums(kf, clip, n_clips, state.record_count.astype(jnp.float32))  # (C, T) their counts
        covered = c > 0
        o_star = s / jnp.where(covered, c, 1.0)
        do_clip = (n_keep >= cfg.min_episodes) & cfg.enabled                      # (C,)
        moved = (1.0 - cfg.kappa) * state.o_ref + cfg.kappa * o_star
        o_ref = jnp.where(do_clip[:, None] & covered, moved, state.o_ref)
        return o_ref, jnp.any(do_clip).astype(jnp.int32), jnp.sum(jnp.where(do_clip, n_keep, 0)).astype(jnp.int32)

    def no_update(_):   # stage 1: o_ref stays; the ranking and the (C, N) x (N, T) products are skipped
        return state.o_ref, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32)

    o_ref, n_updates, n_kept = jax.lax.cond(state.stage == 2, update, no_update, None)

    fin = done & jnp.isfinite(ret)
    clear = done[:, None]
    return state.replace(
        o_ref=o_ref,
        record_sum=jnp.where(clear, 0.0, state.record_sum),
        record_count=jnp.where(clear, 0, state.record_count),
        ep_length=jnp.where(done, 0, state.ep_length),
        updates=state.updates + n_updates,
        kept_episodes=state.kept_episodes + n_kept,
        stats_return=state.stats_return + jnp.sum(jnp.where(fin, ret, 0.0)),
        stats_steps=state.stats_steps + jnp.sum(jnp.where(fin, state.ep_length, 0).astype(jnp.float32)),
        stats_episodes=state.stats_episodes + jnp.sum(fin.astype(jnp.float32)))


def step_update(state: CurriculumState, frame, o_robot, done, completed_return, cfg: CurriculumConfig,
                valid=None, clip=None) -> CurriculumState:
    """One environment step: count it, ``record`` o_R (N,) at ``frame`` (N,) in every world (the
    finished episodes' terminal transitions included), then ``finish_episodes`` for ``done`` (N,).
    ``frame`` must be the transition's frame (``info["done_frame"]``), ``o_robot`` the transition's
    o_R (``metrics["pressure/o_robot"]``); ``valid`` (N,) bool (default all) masks worlds whose
    physics went non-finite; ``clip`` (N,) the transition's clip (``info["done_clip"]``, default 0).
    Use ``step_inputs`` to pull these out of the env State. Scan-safe.
    A no-op when ``cfg.enabled`` is False."""
    if not cfg.enabled:
        return state
    n = state.num_envs
    valid = jnp.ones((n,), bool) if valid is None else jnp.asarray(valid, bool)
    state = state.replace(ep_length=state.ep_length + 1)
    state = record(state, frame, o_robot, valid)
    return finish_episodes(state, done, completed_return, cfg, clip)


def step_inputs(env_state):
    """(frame, o_robot, done, completed_return, valid, clip) of a batched ``VecTrackingEnv`` State
    after ``step``, per the ordering convention in the module docstring."""
    info, metrics = env_state.info, env_state.metrics
    return (info["done_frame"], metrics["pressure/o_robot"], env_state.done > 0.5,
            info["completed_return"], info["nan_reset"] < 0.5, info["done_clip"])


def mean_metric(state: CurriculumState, cfg: CurriculumConfig) -> jax.Array:
    """The switch metric over the episodes finished since ``reset_stats`` (NaN if none)."""
    if cfg.switch_metric == "step_reward":
        return jnp.where(state.stats_steps > 0, state.stats_return / jnp.maximum(state.stats_steps, 1.0), jnp.nan)
    return jnp.where(state.stats_episodes > 0,
                     state.stats_return / jnp.maximum(state.stats_episodes, 1.0), jnp.nan)


def reset_stats(state: CurriculumState) -> CurriculumState:
    z = jnp.zeros((), jnp.float32)
    return state.replace(stats_return=z, stats_steps=z, stats_episodes=z)


def maybe_switch(state: CurriculumState, mean_metric, iteration, cfg: CurriculumConfig):
    """Stage 1 -> 2 when ``mean_metric`` (scalar, the metric named by ``cfg.switch_metric``) is
    strictly above ``cfg.switch_threshold`` (a NaN metric never switches). Sticky. Returns
    ``(new_state, switched_now)``; the caller logs the switch."""
    m = jnp.asarray(mean_metric, jnp.float32)
    now = (state.stage == 1) & (m > cfg.switch_threshold) & cfg.enabled
    return state.replace(stage=jnp.where(now, 2, state.stage).astype(jnp.int32),
                         switched_at=jnp.where(now, jnp.asarray(iteration, jnp.int32), state.switched_at)), now


__all__ = ["CurriculumConfig", "CurriculumState", "SWITCH_METRICS", "init", "record", "keep_count", "select_top",
           "clip_sums", "finish_episodes", "step_update", "step_inputs", "mean_metric", "reset_stats", "maybe_switch"]
