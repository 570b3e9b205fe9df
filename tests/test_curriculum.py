"""PSP two-stage pressure curriculum (pmx.rl.curriculum) against a plain-loop numpy reference."""

from __future__ import annotations

import math
from fractions import Fraction
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pmx.rl import curriculum as C

N, T = 8, 12
CFG = C.CurriculumConfig(top_percentile=20.0, kappa=0.1, min_episodes=1)

# ------------------------------------------------------------------ jitted entry points (shared)
TRACES = {"finish": 0, "step": 0}


def _finish(state, done, ret, cfg):
    TRACES["finish"] += 1
    return C.finish_episodes(state, done, ret, cfg)


def _step(state, frame, o, done, ret, valid, cfg):
    TRACES["step"] += 1
    return C.step_update(state, frame, o, done, ret, cfg, valid=valid)


finish_jit = jax.jit(_finish, static_argnames="cfg")
step_jit = jax.jit(_step, static_argnames="cfg")
switch_jit = jax.jit(C.maybe_switch, static_argnames="cfg")


def _scan_rollout(state, frames, o, done, ret, valid, cfg):
    def body(s, x):
        frame, o, done, ret, valid = x
        s = C.step_update(s, frame, o, done, ret, cfg, valid=valid)
        return s, (s.o_ref, s.record_sum, s.record_count)
    return jax.lax.scan(body, state, (frames, o, done, ret, valid))


scan_jit = jax.jit(_scan_rollout, static_argnames="cfg")


# ------------------------------------------------------------------ numpy reference (plain loops)
def ref_keep(done, ret, pct):
    cand = [i for i in range(len(done)) if done[i] and np.isfinite(ret[i])]
    if not cand:
        return []
    d = len(cand)
    k = min(d, max(1, math.ceil(Fraction(d) * Fraction(pct) / 100)))
    cut = sorted((ret[i] for i in cand), reverse=True)[k - 1]
    return [i for i in cand if ret[i] >= cut]


def ref_finish(o_ref, rsum, rcnt, stage, done, ret, cfg):
    o_ref, rsum, rcnt = o_ref.copy(), rsum.copy(), rcnt.copy()
    keep = ref_keep(done, ret, cfg.top_percentile)
    updated = False
    if stage == 2 and len(keep) >= cfg.min_episodes and cfg.enabled:
        updated = True
        for t in range(o_ref.shape[0]):
            s = sum(float(rsum[i, t]) for i in keep)
            c = sum(int(rcnt[i, t]) for i in keep)
            if c > 0:
                o_ref[t] = (1 - cfg.kappa) * o_ref[t] + cfg.kappa * (s / c)
    for i in range(len(done)):
        if done[i]:
            rsum[i, :] = 0.0
            rcnt[i, :] = 0
    return o_ref, rsum, rcnt, keep, updated


def ref_record(rsum, rcnt, frame, o, active):
    rsum, rcnt = rsum.copy(), rcnt.copy()
    for i in range(len(frame)):
        if active[i] and np.isfinite(o[i]):
            t = min(max(int(frame[i]), 0), rsum.shape[1] - 1)
            rsum[i, t] += o[i]
            rcnt[i, t] += 1
    return rsum, rcnt


def o1(state):
    """The (T,) o_ref of a one-clip curriculum state (o_ref is (C, T))."""
    return np.asarray(state.o_ref)[0]


def stage2(state):
    return state.replace(stage=jnp.asarray(2, jnp.int32))


def random_records(rng, n=N, t=T, p_cover=0.5, uncovered=(0, 5, T - 1)):
    cnt = (rng.random((n, t)) < p_cover).astype(np.int32) * rng.integers(1, 3, (n, t)).astype(np.int32)
    cnt[:, list(uncovered)] = 0                       # frames no episode covered at all
    rsum = (rng.uniform(0, 2, (n, t)) * cnt).astype(np.float32)
    return rsum, cnt


def with_records(state, rsum, cnt):
    return state.replace(record_sum=jnp.asarray(rsum, jnp.float32), record_count=jnp.asarray(cnt, jnp.int32))


# ------------------------------------------------------------------------------------ tests
@pytest.mark.parametrize("seed", range(6))
def test_finish_matches_reference(seed):
    rng = np.random.default_rng(seed)
    o_h = rng.uniform(0, 2, T).astype(np.float32)
    rsum, cnt = random_records(rng)
    done = rng.random(N) < 0.6
    done[seed % N] = True
    ret = np.round(rng.normal(size=N), 1).astype(np.float32)   # rounding gives ties
    cfg = C.CurriculumConfig(top_percentile=[20.0, 50.0, 100.0, 12.5, 33.0, 1.0][seed], kappa=0.25)
    s0 = with_records(stage2(C.init(o_h, N)), rsum, cnt)
    s1 = finish_jit(s0, jnp.asarray(done), jnp.asarray(ret), cfg)
    o_ref, r2, c2, keep, updated = ref_finish(o_h, rsum, cnt, 2, done, ret, cfg)
    np.testing.assert_allclose(o1(s1), o_ref, rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(s1.record_count), c2)
    np.testing.assert_array_equal(np.asarray(s1.record_sum), r2)     # exact: zeroed or untouched
    # running episodes' rows survive bit-for-bit; finished ones are cleared
    np.testing.assert_array_equal(np.asarray(s1.record_sum)[~done], rsum[~done])
    assert np.all(np.asarray(s1.record_sum)[done] == 0) and np.all(np.asarray(s1.record_count)[done] == 0)
    # frames that no kept episode covered keep their value exactly
    kept_cover = cnt[keep].sum(0) > 0 if keep else np.zeros(T, bool)
    np.testing.assert_array_equal(o1(s1)[~kept_cover], o_h[~kept_cover])
    assert not kept_cover[[0, 5, T - 1]].any()
    assert int(s1.updates) == int(updated) and int(s1.kept_episodes) == len(keep)
    np.testing.assert_array_equal(np.asarray(C.select_top(done, ret, cfg.top_percentile)),
                                  np.isin(np.arange(N), keep))
    np.testing.assert_array_equal(np.asarray(s1.o_human)[0], o_h)


def ref_finish_clips(o_ref, rsum, rcnt, done, ret, clip, cfg):
    """The per-clip rule in plain loops: each clip ranks its own finished episodes (ref_keep), o* of
    a clip from its kept episodes, EMA on the clip's covered frames when its kept count reaches
    min_episodes (stage 2)."""
    o_ref = o_ref.copy()
    kept_all, clips_updated = [], []
    for c in range(o_ref.shape[0]):
        mine = [i for i in range(len(done)) if clip[i] == c]
        keep = [mine[j] for j in ref_keep(done[mine], ret[mine], cfg.top_percentile)]
        kept_all += keep
        if len(keep) >= cfg.min_episodes:
            clips_updated.append(c)
            for t in range(o_ref.shape[1]):
                s_ = sum(float(rsum[i, t]) for i in keep)
                n_ = sum(int(rcnt[i, t]) for i in keep)
                if n_ > 0:
                    o_ref[c, t] = (1 - cfg.kappa) * o_ref[c, t] + cfg.kappa * (s_ / n_)
    return o_ref, sorted(kept_all), clips_updated


@pytest.mark.parametrize("min_episodes", [1, 2])
def test_per_clip_finish_matches_reference(min_episodes):
    """A hand-made batch of 12 worlds in 3 clips: clip 0 with ties at its cut, clip 1 with a single
    finished episode, clip 2 with none (it keeps its o_ref exactly); frames no kept episode of a
    clip covered keep their value; records of finished worlds are cleared whatever their clip."""
    n, c, t = 12, 3, 7
    rng = np.random.default_rng(5)
    clip = np.array([0, 0, 0, 0, 0, 0, 1, 1, 1, 2, 2, 0])
    done = np.array([1, 1, 1, 1, 1, 0, 1, 0, 0, 0, 0, 1], bool)
    # clip 0: finished returns 5, 5, 5, 1, 0, 3 (6 finished, 40 % -> k = 3: the three 5s, exactly);
    # with 50 % k = 3 as well, at 34 % k = 3 -> ties inclusive. World 5 runs (return ignored: 9).
    ret = np.array([5, 5, 1, 5, 0, 9, 2, 7, 8, 4, 4, 3], np.float32)
    o_h = rng.uniform(0, 2, (c, t)).astype(np.float32)
    rsum, cnt = random_records(rng, n, t, p_cover=0.6, uncovered=(2,))
    cnt[[0, 1, 3], 4] = 0                                   # frame 4 of clip 0: no kept episode there
    rsum[[0, 1, 3], 4] = 0.0
    cnt[6, :] = np.maximum(cnt[6, :], 1)
    rsum[6, :] = np.where(cnt[6] > 0, rsum[6], 0.7)
    cnt[6, 2], rsum[6, 2] = 0, 0.0                          # frame 2: covered by no world at all
    for pct in (40.0, 34.0, 100.0):
        cfg = C.CurriculumConfig(top_percentile=pct, kappa=0.3, min_episodes=min_episodes)
        s0 = with_records(stage2(C.init(o_h, n)), rsum, cnt)
        s1 = jax.jit(C.finish_episodes, static_argnames="cfg")(s0, jnp.asarray(done), jnp.asarray(ret), cfg,
                                                               jnp.asarray(clip))
        want, kept, clips_updated = ref_finish_clips(o_h, rsum, cnt, done, ret, clip, cfg)
        keep = np.asarray(C.select_top(done, ret, pct, jnp.asarray(clip), c))
        np.testing.assert_array_equal(np.flatnonzero(keep), kept)
        if pct == 40.0:
            assert kept == [0, 1, 3, 6]   # the three tied 5s of clip 0 and clip 1's one
        np.testing.assert_allclose(np.asarray(s1.o_ref), want, rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(np.asarray(s1.o_ref)[2], o_h[2])          # no finished episode
        if pct == 40.0:
            assert np.asarray(s1.o_ref)[0, 4] == o_h[0, 4] and (np.asarray(s1.o_ref)[:, 2] == o_h[:, 2]).all()
            assert clips_updated == ([0, 1] if min_episodes == 1 else [0])
            if min_episodes == 2:                                            # clip 1 kept only one
                np.testing.assert_array_equal(np.asarray(s1.o_ref)[1], o_h[1])
        assert int(s1.updates) == int(bool(clips_updated))
        assert int(s1.kept_episodes) == sum(int(keep[clip == k].sum()) for k in clips_updated)
        assert np.all(np.asarray(s1.record_count)[done] == 0)
        np.testing.assert_array_equal(np.asarray(s1.record_sum)[~done], rsum[~done])


def test_one_clip_with_clip_ids_equals_the_single_clip_rule():
    """finish_episodes with an explicit all-zero clip vector and without one are the same function
    of a one-clip state, bit for bit."""
    rng = np.random.default_rng(11)
    rsum, cnt = random_records(rng)
    s0 = with_records(stage2(C.init(rng.uniform(0, 2, T).astype(np.float32), N)), rsum, cnt)
    done, ret = jnp.asarray(rng.random(N) < 0.6), jnp.asarray(np.round(rng.normal(size=N), 1), jnp.float32)
    a = C.finish_episodes(s0, done, ret, CFG)
    b = C.finish_episodes(s0, done, ret, CFG, jnp.zeros(N, jnp.int32))
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_stage1_never_moves_o_ref_but_clears():
    rng = np.random.default_rng(1)
    o_h = rng.uniform(0, 2, T).astype(np.float32)
    s = C.init(o_h, N)
    for _ in range(5):
        rsum, cnt = random_records(rng, uncovered=())
        done = rng.random(N) < 0.7
        s = finish_jit(with_records(s, rsum, cnt), jnp.asarray(done), jnp.asarray(rng.normal(size=N), jnp.float32), CFG)
        np.testing.assert_array_equal(o1(s), o_h)
        assert np.all(np.asarray(s.record_count)[done] == 0)
        np.testing.assert_array_equal(np.asarray(s.record_count)[~done], cnt[~done])
    assert int(s.stage) == 1 and int(s.updates) == 0


def test_moves_toward_best_environments_only():
    n, t = 10, 6
    o_h = np.full(t, 1.0, np.float32)
    good = np.array([1, 7])                                  # top 20 % of 10 finished episodes
    rsum = np.full((n, t), 2.0, np.float32)                  # bad: airborne-like o_R = 2
    rsum[good] = 0.3
    cnt = np.ones((n, t), np.int32)
    ret = np.full(n, 1.0, np.float32)
    ret[good] = [9.0, 8.0]
    s = finish_jit(with_records(stage2(C.init(o_h, n)), rsum, cnt), jnp.ones(n, bool), jnp.asarray(ret), CFG)
    o = o1(s)
    np.testing.assert_allclose(o, 0.9 * 1.0 + 0.1 * 0.3, rtol=1e-6)
    assert np.all(np.abs(o - 0.3) < np.abs(o_h - 0.3)) and np.all(np.abs(o - 2.0) > np.abs(o_h - 2.0))
    # repeated updates converge to the good curve
    for _ in range(200):
        s = finish_jit(with_records(s, rsum, cnt), jnp.ones(n, bool), jnp.asarray(ret), CFG)
    np.testing.assert_allclose(o1(s), 0.3, atol=1e-4)


def test_ties_and_single_episode():
    ret = np.array([5, 5, 5, 1, 0, 0, -1, 3], np.float32)
    all_done = np.ones(N, bool)
    # 8 finished, 20 % -> k = 2; the cut value 5 is shared by three: all three kept (inclusive ties)
    np.testing.assert_array_equal(np.asarray(C.select_top(all_done, ret, 20.0)), ret == 5)
    # all tied: everyone kept
    np.testing.assert_array_equal(np.asarray(C.select_top(all_done, np.zeros(N), 20.0)), all_done)
    # a single finished episode keeps itself even at 20 %, whatever the running ones' returns are
    done = np.zeros(N, bool)
    done[3] = True
    ret2 = np.arange(N, dtype=np.float32) * 10
    np.testing.assert_array_equal(np.asarray(C.select_top(done, ret2, 20.0)), done)
    # no finished episode: nothing kept, no update, nothing cleared
    rng = np.random.default_rng(0)
    rsum, cnt = random_records(rng)
    s0 = with_records(stage2(C.init(np.ones(T), N)), rsum, cnt)
    s = finish_jit(s0, jnp.zeros(N, bool), jnp.asarray(ret2), CFG)
    assert int(s.updates) == 0
    np.testing.assert_array_equal(np.asarray(s.record_sum), rsum)
    # single finished episode in stage 2 -> o_ref moves toward its own record on its covered frames
    s = finish_jit(s0, jnp.asarray(done), jnp.asarray(ret2), CFG)
    o_ref, *_ = ref_finish(np.ones(T, np.float32), rsum, cnt, 2, done, ret2, CFG)
    np.testing.assert_allclose(o1(s), o_ref, rtol=1e-6)
    assert int(s.updates) == 1 and int(s.kept_episodes) == 1
    # min_episodes not reached: records cleared, o_ref unchanged
    cfg3 = C.CurriculumConfig(min_episodes=3)
    s = finish_jit(s0, jnp.asarray(done), jnp.asarray(ret2), cfg3)
    np.testing.assert_array_equal(o1(s), np.ones(T))
    assert int(s.updates) == 0 and np.all(np.asarray(s.record_count)[3] == 0)
    # k is exact at integer boundaries (5 * 20 % = 1, 10 * 30 % = 3)
    assert int(C.keep_count(jnp.int32(5), 20.0, 8)) == 1 and int(C.keep_count(jnp.int32(10), 30.0, 16)) == 3
    assert int(C.keep_count(jnp.int32(11), 30.0, 16)) == 4


def test_switch_exactly_at_threshold_and_sticky():
    cfg = C.CurriculumConfig(switch_threshold=0.06)
    s = C.init(np.ones(T), N)
    seen = []
    for it, m in enumerate([0.01, 0.05, 0.06, float("nan"), 0.0601, 0.0, 0.2, 0.0]):
        s, now = switch_jit(s, jnp.float32(m), it, cfg)
        seen.append((int(s.stage), bool(now)))
    assert seen == [(1, False)] * 4 + [(2, True)] + [(2, False)] * 3
    assert int(s.switched_at) == 4
    off = C.CurriculumConfig(enabled=False)
    s2, now = switch_jit(C.init(np.ones(T), N), jnp.float32(10.0), 0, off)
    assert int(s2.stage) == 1 and not bool(now) and int(s2.switched_at) == -1


@pytest.mark.parametrize("seed", range(3))
def test_step_update_scan_matches_reference(seed):
    """A rollout of S steps under lax.scan (record, then finish) against the numpy loop."""
    rng = np.random.default_rng(100 + seed)
    S = 40
    o_h = rng.uniform(0, 2, T).astype(np.float32)
    frame = rng.integers(0, T - 4, N)
    frames, os_, dones, rets, valids = [], [], [], [], []
    ep_ret = np.zeros(N)
    for _ in range(S):
        frame = frame + 1                       # the transition's frame (= info["done_frame"])
        o = rng.uniform(0, 2, N).astype(np.float32)
        valid = rng.random(N) > 0.05
        ep_ret = ep_ret + np.round(rng.random(N), 1)
        done = (frame >= T - 1) | (rng.random(N) < 0.1)
        frames.append(frame.copy()); os_.append(o); dones.append(done); valids.append(valid)
        rets.append(np.where(done, ep_ret, 0.0).astype(np.float32))
        ep_ret = np.where(done, 0.0, ep_ret)
        frame = np.where(done, rng.integers(0, T - 4, N), frame)  # auto-reset start frames
    arr = lambda xs: jnp.asarray(np.stack(xs))  # noqa: E731
    s0 = stage2(C.init(o_h, N))
    sT, (o_traj, sum_traj, cnt_traj) = scan_jit(s0, arr(frames), arr(os_), arr(dones), arr(rets), arr(valids), CFG)

    o_ref, rsum, rcnt = o_h.copy(), np.zeros((N, T), np.float32), np.zeros((N, T), np.int32)
    n_upd = 0
    for k in range(S):
        rsum, rcnt = ref_record(rsum, rcnt, frames[k], os_[k], valids[k])
        o_ref, rsum, rcnt, _, upd = ref_finish(o_ref, rsum, rcnt, 2, dones[k], rets[k], CFG)
        n_upd += upd
        np.testing.assert_allclose(np.asarray(o_traj[k])[0], o_ref, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(np.asarray(sum_traj[k]), rsum, rtol=1e-5, atol=1e-6)
        np.testing.assert_array_equal(np.asarray(cnt_traj[k]), rcnt)
    assert int(sT.updates) == n_upd > 0
    # the scan's step_update equals the standalone jitted one
    s = s0
    for k in range(S):
        s = step_jit(s, jnp.asarray(frames[k]), jnp.asarray(os_[k]), jnp.asarray(dones[k]),
                     jnp.asarray(rets[k]), jnp.asarray(valids[k]), CFG)
    np.testing.assert_allclose(o1(s), o1(sT), rtol=1e-6)
    # switch statistics: per-step reward over the completed episodes
    done_all = np.stack(dones)
    steps = 0
    length = np.zeros(N, int)
    for k in range(S):
        length += 1
        steps += length[dones[k]].sum()
        length[dones[k]] = 0
    total = np.stack(rets)[done_all].sum()
    np.testing.assert_allclose(float(C.mean_metric(sT, CFG)), total / steps, rtol=1e-5)
    cfg_ep = C.CurriculumConfig(switch_metric="episode_return")
    np.testing.assert_allclose(float(C.mean_metric(sT, cfg_ep)), total / done_all.sum(), rtol=1e-5)
    assert np.isnan(float(C.mean_metric(C.reset_stats(sT), CFG)))


def test_terminal_transition_recorded_into_finished_episode():
    """On a done step the o_R at done_frame goes into the finished episode's record (and so into o*),
    and the fresh episode starts with an empty row."""
    o_h = np.ones(T, np.float32)
    s = stage2(C.init(o_h, 2))
    cfg = C.CurriculumConfig(top_percentile=100.0, kappa=1.0)
    # env 0 runs frames 3, 4 (done at 4); env 1 keeps running
    s = step_jit(s, jnp.array([3, 3]), jnp.array([0.2, 0.5]), jnp.array([False, False]), jnp.zeros(2), None, cfg)
    s = step_jit(s, jnp.array([4, 4]), jnp.array([0.4, 0.5]), jnp.array([True, False]), jnp.array([2.0, 0.0]),
                 None, cfg)
    o = o1(s)
    np.testing.assert_allclose(o[[3, 4]], [0.2, 0.4], rtol=1e-6)
    assert np.all(o[[0, 1, 2, 5, 6]] == 1.0)
    assert np.all(np.asarray(s.record_count)[0] == 0) and int(s.ep_length[0]) == 0
    np.testing.assert_array_equal(np.asarray(s.record_count)[1, [3, 4]], [1, 1])
    # step_inputs reads done_frame and the metrics' o_R, not the reset world's info values
    env_state = SimpleNamespace(
        info={"frame": jnp.array([0, 5]), "done_frame": jnp.array([4, 5]), "o_robot": jnp.array([1.0, 0.5]),
              "completed_return": jnp.array([2.0, 0.0]), "nan_reset": jnp.array([0.0, 1.0]),
              "done_clip": jnp.array([1, 0])},
        metrics={"pressure/o_robot": jnp.array([0.4, 0.0])}, done=jnp.array([1.0, 0.0]))
    f, o_r, d, r, v, clip = C.step_inputs(env_state)
    np.testing.assert_array_equal(np.asarray(f), [4, 5])
    np.testing.assert_array_equal(np.asarray(clip), [1, 0])
    np.testing.assert_allclose(np.asarray(o_r), [0.4, 0.0])
    np.testing.assert_array_equal(np.asarray(d), [True, False])
    np.testing.assert_array_equal(np.asarray(v), [True, False])


def test_disabled_is_noop():
    off = C.CurriculumConfig(enabled=False)
    s0 = stage2(C.init(np.ones(T), N))
    s = C.step_update(s0, jnp.zeros(N, jnp.int32), jnp.full(N, 2.0), jnp.ones(N, bool), jnp.ones(N), off)
    assert s is s0
    # finish_episodes with enabled=False never updates even in stage 2
    s = finish_jit(with_records(s0, *random_records(np.random.default_rng(0), uncovered=())),
                   jnp.ones(N, bool), jnp.ones(N), off)
    np.testing.assert_array_equal(o1(s), np.ones(T))


def test_config_validation():
    with pytest.raises(ValueError):
        C.CurriculumConfig(switch_metric="mean")
    with pytest.raises(ValueError):
        C.CurriculumConfig(top_percentile=0.0)
    with pytest.raises(ValueError):
        C.CurriculumConfig(min_episodes=0)


def test_compiles_once_per_shape():
    """Run last: every call above with (N, T) and CFG reused one compilation per static config."""
    before = dict(TRACES)
    rng = np.random.default_rng(7)
    s = stage2(C.init(np.ones(T), N))
    for _ in range(3):
        s = finish_jit(with_records(s, *random_records(rng)), jnp.asarray(rng.random(N) < 0.5),
                       jnp.asarray(rng.normal(size=N), jnp.float32), CFG)
        s = step_jit(s, jnp.asarray(rng.integers(0, T, N)), jnp.asarray(rng.random(N), jnp.float32),
                     jnp.asarray(rng.random(N) < 0.5), jnp.asarray(rng.normal(size=N), jnp.float32),
                     jnp.ones(N, bool), CFG)
    # at most one new trace each (zero if an earlier test already compiled this shape and config)
    assert TRACES["finish"] - before["finish"] <= 1 and TRACES["step"] - before["step"] <= 1
    after = dict(TRACES)
    for _ in range(3):
        s = finish_jit(s, jnp.asarray(rng.random(N) < 0.5), jnp.asarray(rng.normal(size=N), jnp.float32), CFG)
    assert TRACES == after
