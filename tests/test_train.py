"""PSP / BeyondMimic PPO trainer on a few CPU worlds: one iteration learns, a resumed run equals an
uninterrupted one bit for bit, the curriculum's stage 2 moves o_ref, rsl_rl's update (the default)
and Brax's both learn on the module's own rollouts, the policy bundle reproduces the trained policy,
checkpoints fail loudly. One training iteration is compiled for the module (with rsl_rl's update;
Brax's epochs are compiled alone on its rollout: the rollout is the same program for both)."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
import pytest

from pmx.motion import default_motion
from pmx.rl import curriculum as cur
from pmx.rl.bundle import load_bundle, save_bundle
from pmx.rl.ppo_config import PPOConfig
from pmx.rl.train import Trainer, restore, task_params
from pmx.run.checkpoint import Checkpointer, CheckpointError
from pmx.sim import config
from pmx.sim.tracking_env import TrackingEnv
from pmx.train_policy import bundle_metadata

# The module env's episode-length cap, in control steps: past the 8 steps of the first rollout, so
# iteration 1 is what main computed before the cap was set here (MAIN_EPISODE_RETURN), and inside the
# second, so the worlds standing since the start time out there (rsl_rl's time-out rule on real
# transitions).
EPISODE_STEPS = 10


@pytest.fixture(scope="module")
def trainer():
    cfg = config.psp()
    cfg = dataclasses.replace(cfg, terminations=dataclasses.replace(
        cfg.terminations, episode_length_s=EPISODE_STEPS * cfg.ctrl_dt))
    env = TrackingEnv(default_motion(duration=3.0), cfg)
    assert env.max_episode_steps == EPISODE_STEPS
    # rsl_rl's update, the default (Brax's: test_brax_update_learns_on_the_same_rollout)
    ppo = PPOConfig(num_envs=8, unroll_length=8, num_minibatches=2, num_epochs=2,
                    policy_hidden=(32, 32), value_hidden=(32, 32))
    assert ppo.advantage == "gae"
    # a threshold every policy passes: stage 2 starts after the first iteration
    trainer = Trainer(env, ppo, cur.CurriculumConfig(switch_threshold=-1e9, kappa=0.2))
    _record_rollouts(trainer)
    return trainer


def _record_rollouts(trainer):
    """Let ``trainer.iteration`` keep the rollout its update used (``trainer.last_rollout``: the
    transitions [T, N], the per-step o_R and the o_ref each world read), so tests can check the
    update against its own data.
    Still one compilation: the trainer's ``_iteration`` jitted with the rollout as extra outputs."""
    rollout, seen = trainer._rollout, {}

    def spy(ts, key):
        seen["rollout"] = rollout(ts, key)
        return seen["rollout"]

    def iteration_and_rollout(ts):
        new, metrics = trainer._iteration(ts)
        _, data, step_metrics = seen.pop("rollout")
        return new, metrics, (data, step_metrics["pressure/o_robot"], step_metrics["pressure/o_ref"])

    trainer._rollout = spy
    trainer._jit_iteration = jax.jit(iteration_and_rollout)

    def iteration(ts):
        new, metrics, trainer.last_rollout = trainer._jit_iteration(ts)
        return new, metrics
    trainer.iteration = iteration


@pytest.fixture(scope="module")
def history(trainer):
    """Three iterations from the initial state: states [ts0..ts3], metrics [m1..m3] and the
    rollouts [r1..r3] (r_k: the transitions of iteration k, their o_R and the o_ref read)."""
    states, metrics, rollouts = [trainer.init()], [], []
    for _ in range(3):
        ts, m = trainer.iteration(states[-1])
        states.append(ts)
        metrics.append(m)
        rollouts.append(jax.device_get(trainer.last_rollout))
    return states, metrics, rollouts


def _leaves_equal(a, b):
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    assert len(la) == len(lb)
    return all(np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True) for x, y in zip(la, lb))


@pytest.mark.slow   # the module's trainer: one MJX training iteration compiled (~90 s on 2 cores)
def test_iteration_changes_parameters_and_logs_finite_metrics(trainer, history):
    """Every iteration moves the parameters and logs finite metrics; episodes end (falls in the first
    rollout, the 10-step cap in the second) and their completion is a fraction of what they could run."""
    states, metrics, _ = history
    for k in range(3):
        diffs = [float(jnp.max(jnp.abs(a - b))) for a, b in zip(jax.tree_util.tree_leaves(states[k].params),
                                                                 jax.tree_util.tree_leaves(states[k + 1].params))]
        assert max(diffs) > 0, k
    for m in metrics:
        for k, v in m.items():
            if k != "curriculum/switch_metric":   # per-clip metrics (clip/...) are (C,) arrays
                assert np.all(np.isfinite(np.asarray(v))), k
        assert 1e-5 <= float(m["ppo/learning_rate"]) <= 1e-2 and float(m["ppo/approx_kl"]) > 0
    assert int(states[-1].iteration) == 3
    assert float(metrics[1]["episode/count"]) > 0
    assert "reward/foot_pressure_offset" in metrics[0]
    for m in metrics:
        c = float(m["episode/completion"])
        assert (0.0 < c <= 1.0) if float(m["episode/count"]) > 0 else c == 0.0


def test_episode_completion_by_hand():
    from pmx.rl.train import episode_completion
    # a 10-frame clip (last frame 9), cap 100 steps. Ended: a fall after 3 steps from frame 2 (could
    # have run 7), a time-out after 4 steps from frame 5 (could run 4); a running world is ignored.
    done = jnp.array([True, True, False])
    length = jnp.array([3, 4, 2])
    done_frame = jnp.array([5, 9, 4])
    assert float(episode_completion(done, length, done_frame, 10, 100)) == pytest.approx(7 / 11)
    # the episode-length cap bounds what an episode could run: with a cap of 4 steps, 3 of 4 and 4 of 4
    assert float(episode_completion(done, length, done_frame, 10, 4)) == pytest.approx(7 / 8)
    assert float(episode_completion(jnp.zeros(3, bool), length, done_frame, 10, 100)) == 0.0


@pytest.mark.slow   # the module's trainer: one MJX training iteration compiled (~90 s on 2 cores)
def test_iteration_compiles_once(trainer, history):
    """The state leaves the iteration with the abstract types it came in with (no weak types), so
    three iterations are one compilation (a mismatch cost a second 55-s compile on the GPU)."""
    assert trainer._jit_iteration._cache_size() == 1


def _replay_curriculum(c, rollout, kappa: float, top_percentile: float):
    """The curriculum rule written out in NumPy, step by step over an iteration's rollout: record
    each transition's o_R at its frame; where episodes end, keep the best ``top_percentile`` % by
    return (ties inclusive) and, in stage 2, move o_ref by EMA toward their per-frame mean o_R on
    the frames they covered; clear the ended rows. One clip (the module's trainer tracks one motion:
    o_ref (1, T)). Returns (o_ref (1, T), record_sum, record_count, EMA updates)."""
    data, o_robot = rollout[:2]
    ex = data.extras["state_extras"]
    assert np.asarray(c.o_ref).shape[0] == 1, "the replay is written for a one-clip library"
    o_ref = np.asarray(c.o_ref, np.float64)[0].copy()
    rec_sum = np.asarray(c.record_sum, np.float64).copy()
    rec_cnt = np.asarray(c.record_count).copy()
    n, t_frames = rec_sum.shape
    updates = 0
    for t in range(o_robot.shape[0]):
        frame = np.clip(np.asarray(ex["done_frame"][t]), 0, t_frames - 1)
        ok = (np.asarray(ex["nan_reset"][t]) < 0.5) & np.isfinite(o_robot[t])
        rec_sum[np.arange(n)[ok], frame[ok]] += o_robot[t][ok]
        rec_cnt[np.arange(n)[ok], frame[ok]] += 1
        done = np.asarray(data.discount[t]) < 0.5
        ret = np.asarray(ex["completed_return"][t])
        cand = done & np.isfinite(ret)
        if cand.any():
            k = min(max(int(np.ceil(cand.sum() * top_percentile / 100.0)), 1), int(cand.sum()))
            keep = cand & (ret >= np.sort(ret[cand])[::-1][k - 1])
            if int(c.stage) == 2:
                s, cnt = rec_sum[keep].sum(0), rec_cnt[keep].sum(0)
                covered = cnt > 0
                o_ref[covered] = (1 - kappa) * o_ref[covered] + kappa * s[covered] / cnt[covered]
                updates += 1
        rec_sum[done], rec_cnt[done] = 0.0, 0
    return o_ref[None], rec_sum, rec_cnt, updates


@pytest.mark.slow   # the module's trainer: one MJX training iteration compiled (~90 s on 2 cores)
def test_curriculum_switches_and_stage_two_moves_o_ref(trainer, history):
    """Stage 2 from iteration 2; in every iteration o_ref ends where the rule puts it, replayed by
    hand over the iteration's own transitions: toward the recorded o_R of the kept episodes by the
    EMA factor kappa, on the frames they covered, the rest unchanged."""
    states, metrics, rollouts = history
    assert float(metrics[0]["curriculum/switched"]) == 1.0
    assert int(states[1].curriculum.stage) == 2 and int(states[1].curriculum.switched_at) == 1
    np.testing.assert_array_equal(np.asarray(states[1].curriculum.o_ref), np.asarray(states[0].curriculum.o_human))
    ccfg = trainer.curriculum_cfg
    total = 0
    for k in range(3):
        before, after = states[k].curriculum, states[k + 1].curriculum
        o_ref, rec_sum, rec_cnt, updates = _replay_curriculum(jax.device_get(before), rollouts[k], ccfg.kappa,
                                                              ccfg.top_percentile)
        np.testing.assert_allclose(np.asarray(after.o_ref), o_ref, rtol=0, atol=2e-6, err_msg=f"iteration {k + 1}")
        np.testing.assert_array_equal(np.asarray(after.record_count), rec_cnt)
        np.testing.assert_allclose(np.asarray(after.record_sum), rec_sum, rtol=1e-5, atol=1e-5)
        assert int(after.updates) - int(before.updates) == updates
        moved = np.asarray(after.o_ref) != np.asarray(before.o_ref)
        assert (updates > 0) == moved.any() and (k > 0 or updates == 0)   # stage 1 never moves it
        total += updates
    assert total > 0   # episodes ended in iterations 2-3: the replay above compared real EMA moves


@pytest.mark.slow   # the module's trainer: one MJX training iteration compiled (~90 s on 2 cores)
def test_resume_equals_uninterrupted(trainer, history, tmp_path):
    states, *_ = history
    ck = Checkpointer(tmp_path / "ck")
    ck.save(1, states[1])
    restored, step = Checkpointer(tmp_path / "ck").restore(states[0])
    assert step == 1 and _leaves_equal(restored, states[1])
    again, _ = trainer.iteration(restored)
    again, _ = trainer.iteration(again)
    assert _leaves_equal(again, states[3])


@pytest.mark.slow   # the module's trainer: one MJX training iteration compiled (~90 s on 2 cores)
def test_o_ref_has_one_owner_that_the_env_reads(history):
    """The training state holds o_ref once, as the curriculum's; the env's TaskParams is that array;
    the worlds of each rollout read the o_ref of the iteration's start, at every step at the clip
    and frame they were at: in iteration 3, where the curriculum (stage 2 from iteration 2) has moved
    it away from the human's at some of those frames."""
    states, _, rollouts = history
    paths = [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(states[3])[0]]
    # (the worlds' state records the value each read at its last step: info / metrics["o_ref"])
    assert [p for p in paths if "o_ref" in p and not p.startswith(".env_state")] == [".curriculum.o_ref"]
    assert task_params(states[3]).o_ref is states[3].curriculum.o_ref
    assert not [p for p in paths if p.startswith(".task")]
    info = jax.device_get(states[3].env_state.info)
    o_ref = np.asarray(states[2].curriculum.o_ref)          # (C, T), one clip here
    assert o_ref.shape[0] == 1 and (info["clip"] == 0).all()
    frame = np.clip(info["frame"], 0, o_ref.shape[1] - 1)
    np.testing.assert_array_equal(info["o_ref"], o_ref[info["clip"], frame])
    data, _, read = rollouts[2]                             # iteration 3: every step [T, N]
    ex = data.extras["state_extras"]
    np.testing.assert_array_equal(read, o_ref[ex["done_clip"], ex["done_frame"]])
    o_human = np.asarray(states[2].curriculum.o_human)
    assert np.any(read != o_human[ex["done_clip"], ex["done_frame"]])


# ------------------------------------------------- the two updates: rsl_rl's (advantage="gae", the default), Brax's
@pytest.mark.slow   # the module's trainer
def test_gae_update_uses_the_acting_values_once_over_the_batch(trainer, history):
    """On iteration 2's own rollout (the worlds standing since the start reach the 10-step cap in it): the
    values it stored are the critic's at acting time (the state before the update); the update's
    returns and advantages are rsl_rl's recursion over them (numpy, ``test_advantages``), time-outs
    bootstrapped from V(s_t); the advantages are normalised over the whole batch; the update lowers
    rsl_rl's loss on those samples through its policy term."""
    from test_advantages import GAMMA, LAM, _numpy_rsl_rl
    tr = trainer
    assert (tr.cfg.discounting, tr.cfg.gae_lambda) == (GAMMA, LAM)
    states, _, rollouts = history
    ts, data = states[1], rollouts[1][0]
    pe, trunc = data.extras["policy_extras"], np.asarray(data.extras["state_extras"]["truncation"])
    dones = 1.0 - np.asarray(data.discount)
    assert trunc.any() and (dones >= trunc).all()   # time-outs inside the rollout (and they are dones)
    value_fn = jax.jit(lambda p, o: tr.networks.value_network.apply(ts.normalizer, p, o))
    np.testing.assert_allclose(np.asarray(pe["value"]), np.asarray(value_fn(ts.params.value, data.observation)),
                               rtol=1e-5, atol=1e-5)
    samples = jax.jit(tr.gae_samples)(ts.params, ts.normalizer, data)
    boot = np.asarray(value_fn(ts.params.value, jax.tree_util.tree_map(lambda x: x[-1], data.next_observation)))
    want_ret, want_adv = _numpy_rsl_rl(np.asarray(data.reward), np.asarray(pe["value"]), boot, dones, trunc, GAMMA, LAM)
    np.testing.assert_allclose(np.asarray(samples.returns), want_ret, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(np.asarray(samples.advantage),
                               (want_adv - want_adv.mean()) / (want_adv.std(ddof=1) + 1e-8), rtol=1e-3, atol=1e-4)
    t, w = np.argwhere(trunc > 0)[0]
    assert float(samples.returns[t, w]) == pytest.approx(float(data.reward[t, w] + GAMMA * pe["value"][t, w]), rel=1e-5)
    # the update learns on its own samples: rsl_rl's surrogate goes from ~0 to below 0
    flat = jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), samples)
    loss = jax.jit(lambda p: tr._rsl_rl_loss(p, ts.normalizer, flat, jax.random.PRNGKey(3)))
    (before, m_before), (after, m_after) = loss(ts.params), loss(states[2].params)
    assert abs(float(m_before["policy_loss"])) < 1e-3 and float(m_after["policy_loss"]) < -1e-2
    assert float(after) < float(before)


@pytest.mark.slow   # the module's trainer; Brax's epochs compiled alone (small networks, no env)
def test_brax_update_learns_on_the_same_rollout(trainer, history):
    """``advantage="brax"`` (pmx's update before issue 36) on iteration 1's rollout, which is the same
    program under either update: its epochs (``Trainer._sgd`` of a brax-configured trainer of the same
    env) move the parameters and lower Brax's PPO loss on that fixed batch (with the observation
    statistics the rollout acted with) through its policy term; at the rollout's own parameters the
    clipped surrogate is -mean(normalised advantage) = 0, after the update below 0 (a flipped
    gradient would make it positive); the KL it adapts the rate by is positive."""
    states, _, rollouts = history
    brax = Trainer(trainer.env, dataclasses.replace(trainer.cfg, advantage="brax"), trainer.curriculum_cfg)
    ts0, data = states[0], rollouts[0][0]
    params, _, lr, m = jax.jit(brax._sgd)(ts0, data, jax.random.PRNGKey(5))
    assert max(float(jnp.max(jnp.abs(a - b))) for a, b in zip(jax.tree_util.tree_leaves(ts0.params),
                                                             jax.tree_util.tree_leaves(params))) > 0
    assert float(m["approx_kl"]) > 0 and 1e-5 <= float(lr) <= 1e-2
    batch = jax.tree_util.tree_map(lambda x: jnp.swapaxes(jnp.asarray(x), 0, 1), data)   # [N, T]
    loss = jax.jit(lambda p: brax._loss(p, ts0.normalizer, batch, jax.random.PRNGKey(7)))
    (before, m_before), (after, m_after) = loss(ts0.params), loss(params)
    assert float(after) < float(before), (float(before), float(after))
    assert abs(float(m_before["policy_loss"])) < 1e-3   # float differences from the rollout's log-probs
    assert float(m_after["policy_loss"]) < -1e-2, float(m_after["policy_loss"])


def _old_layout(ts) -> dict:
    """The flat arrays of ``ts`` as a checkpoint written before o_ref had one owner stored them: the
    env's TaskParams in the state too (o_ref a copy of the curriculum's), bin_failed under it."""
    flat = Checkpointer._flat(ts)
    old = {k: v for k, v in flat.items() if k != ".bin_failed"}
    old.update({".task.o_ref": flat[".curriculum.o_ref"], ".task.bin_failed": flat[".bin_failed"]})
    return old


@pytest.mark.slow   # the module's trainer: one MJX training iteration compiled (~90 s on 2 cores)
def test_old_layout_checkpoint_resumes_or_fails_by_name(trainer, history, tmp_path):
    states, *_ = history
    ck = Checkpointer(tmp_path / "ck")
    ck.manager.save(1, args=ocp.args.StandardSave(_old_layout(states[1])), force=True)
    restored, step = restore(Checkpointer(tmp_path / "ck"), states[0])
    assert step == 1 and _leaves_equal(restored, states[1])
    again, _ = trainer.iteration(restored)
    again, _ = trainer.iteration(again)
    assert _leaves_equal(again, states[3])
    # without the migration, the layout change is named (the missing and the extra arrays)
    with pytest.raises(CheckpointError, match=r"ck/1: .*lacks \['\.bin_failed'\].*holds \['\.task\.bin_failed', "
                                              r"'\.task\.o_ref'\]"):
        Checkpointer(tmp_path / "ck").restore(states[0])
    # an old checkpoint whose TaskParams o_ref is not the curriculum's cannot be resumed in one owner
    bad = _old_layout(states[1])
    bad[".task.o_ref"] = bad[".task.o_ref"] + 0.1
    ck.manager.save(2, args=ocp.args.StandardSave(bad), force=True)
    with pytest.raises(CheckpointError, match=r"ck/2: .*\.task\.o_ref is not a copy of \.curriculum\.o_ref"):
        restore(Checkpointer(tmp_path / "ck"), states[0], step=2)


# The episode return of iteration 1 of ``history`` as main's single-motion code computed it before motion
# libraries existed (2-core CPU dev box, jax 0.9.2, 2026-12-16; then with Brax's update and no episode cap
# within reach, which leave the first rollout as it is: it acts with the initial parameters, and no world
# reaches the 10-step cap in its 8 steps; the later iterations' returns, recorded then, depend on both).
# Compared with a tolerance, never bit for bit: XLA's CPU code differs between processors, and on an AMD
# EPYC box the same run's return differs in its 7th significant digit (-0x1.a0acd0p-5 against
# -0x1.a0accc p-5: 2.4e-7 relative). A change of what the run computes (the sampler's start frames, a
# reward term, the initial parameters) moves it by percents.
MAIN_EPISODE_RETURN = [float.fromhex("-0x1.a0accc0000000p-5")]   # iteration 1
MAIN_RETURN_RTOL = 1e-3


@pytest.mark.slow   # the module's trainer
def test_single_clip_library_reproduces_main(trainer, history):
    """A single motion is a one-clip library: the clip axis, the per-clip sampler, the per-clip
    curriculum and the per-clip metrics leave the numbers of a fixed-seed run as they were: in this
    process, the same three iterations from the initial state again give the same bits (metrics and
    state); against main's recorded episode return of iteration 1, agreement within ``MAIN_RETURN_RTOL``."""
    states, metrics, _ = history
    ts = trainer.init()
    for i in range(3):
        ts, m = trainer.iteration(ts)
        assert _leaves_equal(ts, states[i + 1]), i
        got = {k: np.asarray(v) for k, v in jax.device_get(m).items()}
        want = {k: np.asarray(v) for k, v in jax.device_get(metrics[i]).items()}
        assert got.keys() == want.keys()
        assert all(np.array_equal(got[k], want[k], equal_nan=True) for k in got), i
    assert float(metrics[0]["episode/count"]) > 0   # falls in the first rollout: a return to compare
    for i, ret in enumerate(MAIN_EPISODE_RETURN):
        got = float(metrics[i]["episode/return"])
        assert got == pytest.approx(ret, rel=MAIN_RETURN_RTOL), (i, got.hex(), float(ret).hex())


def _pre_library_layout(ts) -> dict:
    """The flat arrays of ``ts`` as a checkpoint written before motion libraries stored them: o_ref,
    o_human (T,), bin_failed (n_bins,), no clip_failed, no clip index in the worlds' info."""
    from pmx.rl.train import CLIP_INFO_KEYS
    flat = Checkpointer._flat(ts)
    old = {k: v for k, v in flat.items() if k not in CLIP_INFO_KEYS and k != ".clip_failed"}
    for k in (".curriculum.o_ref", ".curriculum.o_human", ".bin_failed"):
        old[k] = flat[k][0]
    return old


@pytest.mark.slow   # the module's trainer
def test_pre_library_checkpoint_migrates_to_a_one_clip_library(history, tmp_path):
    states, *_ = history
    old = _pre_library_layout(states[2])
    assert old[".curriculum.o_ref"].ndim == 1 and old[".bin_failed"].ndim == 1
    ck = Checkpointer(tmp_path / "ck")
    ck.manager.save(2, args=ocp.args.StandardSave(old), force=True)
    restored, step = restore(Checkpointer(tmp_path / "ck"), states[0])
    assert step == 2 and _leaves_equal(restored, states[2])
    # and the layout before o_ref had one owner, also single-clip, migrates through both steps
    both = {k: v for k, v in old.items() if k != ".bin_failed"}
    both.update({".task.o_ref": old[".curriculum.o_ref"], ".task.bin_failed": old[".bin_failed"]})
    ck.manager.save(3, args=ocp.args.StandardSave(both), force=True)
    restored, step = restore(Checkpointer(tmp_path / "ck"), states[0], step=3)
    assert step == 3 and _leaves_equal(restored, states[2])


def test_library_mismatch_names_the_clips():
    from pmx.rl.train import LibraryMismatchError, check_library
    a = {"clips": [{"name": "dance/a", "frames": 100, "sha256": "1" * 64, "source": "x"},
                   {"name": "b", "frames": 50, "sha256": "2" * 64, "source": "y"},
                   {"name": "c", "frames": 70, "sha256": "3" * 64, "source": "z"}]}
    check_library(a, json.loads(json.dumps(a)), "run")   # the same library passes
    b = {"clips": [dict(a["clips"][0], frames=101), dict(a["clips"][1], sha256="9" * 64),
                   {"name": "d", "frames": 10, "sha256": "4" * 64, "source": "w"}]}
    with pytest.raises(LibraryMismatchError, match=r"run: --resume with another motion library than the run's "
                                                   r"\(3 clips\): clip 'c' only in the run's library; clip 'd' is new; "
                                                   r"clip 'dance/a' has 101 frames, the run's 100; clip 'b' has other "
                                                   r"content"):
        check_library(a, b, "run")
    with pytest.raises(LibraryMismatchError, match="another order"):
        check_library(a, {"clips": a["clips"][::-1]}, "run")
    # a run recorded before clip_sha256 (its sha256 is the older float32 hash) matches today's record
    # of the same clips, which holds that hash as sha256_float32 beside the new one
    today = {"clips": [dict(c, sha256="a" * 64, sha256_float32=c["sha256"]) for c in a["clips"]]}
    check_library(a, today, "run")
    check_library(today, json.loads(json.dumps(today)), "run")
    other = {"clips": [dict(today["clips"][0], sha256_float32="5" * 64), *today["clips"][1:]]}
    check_library(today, other, "run")   # the new hashes agree: the float32 bytes differed in a last bit
    with pytest.raises(LibraryMismatchError, match="clip 'dance/a' has other content"):
        check_library(a, other, "run")


def test_cli_resume_with_another_library_is_a_named_error(tmp_path):
    """The library is checked before anything compiles: the run's config.json records a library
    whose clip differs from the one given now (here the default motion)."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"motion": "pmx.motion.default_motion()", "library": {"clips": [
        {"name": "default_motion", "frames": 12, "sha256": "0" * 64, "source": "pmx.motion.default_motion()"}]}}))
    proc = subprocess.run([sys.executable, "-m", "pmx.train_policy", "--out", str(run), "--resume",
                           "--num-envs", "8", "--iterations", "1"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert f"{run / 'config.json'}: --resume with another motion library" in proc.stderr
    assert "clip 'default_motion' has 301 frames, the run's 12" in proc.stderr


@pytest.mark.slow   # the module's trainer: one MJX training iteration compiled (~90 s on 2 cores)
def test_corrupt_checkpoint_is_a_clear_error(history, tmp_path):
    states, *_ = history
    ck = Checkpointer(tmp_path / "ck")
    ck.save(2, states[2])
    for f in (tmp_path / "ck" / "2").rglob("*"):
        if f.is_file() and f.stat().st_size > 0 and "metadata" not in f.name:
            f.write_bytes(b"\0garbage")
    with pytest.raises(CheckpointError, match=str(tmp_path / "ck")):
        Checkpointer(tmp_path / "ck").restore(states[0])
    with pytest.raises(CheckpointError, match="no checkpoint"):
        Checkpointer(tmp_path / "empty").restore(states[0])


@pytest.mark.slow   # the module's trainer: one MJX training iteration compiled (~90 s on 2 cores)
def test_bundle_reproduces_the_trained_policy(trainer, history, tmp_path):
    states, *_ = history
    ts = states[-1]
    save_bundle(tmp_path / "policy", jax.device_get(ts.params.policy), jax.device_get(ts.normalizer),
                bundle_metadata(trainer.env, trainer.cfg, "psp", "default"), ts.curriculum.o_human, ts.curriculum.o_ref)
    bundle = load_bundle(tmp_path)
    obs = ts.env_state.obs
    policy_action, _ = trainer.make_policy((ts.normalizer, ts.params.policy, ts.params.value), deterministic=True)(
        obs, jax.random.PRNGKey(0))
    np.testing.assert_allclose(bundle.act(np.asarray(obs["state"])), np.asarray(policy_action), rtol=1e-4, atol=1e-4)
    # the ONNX export runs the same policy in onnxruntime and carries the deployment metadata
    import onnxruntime as ort

    from pmx.rl.onnx_export import export_onnx
    path = export_onnx(tmp_path)
    assert path == tmp_path / "policy" / "policy.onnx"
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    onnx_action = sess.run(["actions"], {"obs": np.asarray(obs["state"], np.float32)})[0]
    np.testing.assert_allclose(onnx_action, np.asarray(policy_action), rtol=1e-4, atol=1e-4)
    props = sess.get_modelmeta().custom_metadata_map
    assert props["joint_names"].split(",") == bundle.meta["joint_names"]
    np.testing.assert_allclose([float(v) for v in props["joint_stiffness"].split(",")], bundle.meta["kp"], rtol=1e-6)
    assert float(props["ctrl_dt"]) == bundle.meta["ctrl_dt"]
    (tmp_path / "policy" / "policy.npz").write_bytes(b"not an npz")
    with pytest.raises(ValueError, match="policy bundle"):
        load_bundle(tmp_path)


def test_cli_refuses_resume_without_a_run(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "pmx.train_policy", "--out", str(tmp_path / "none"), "--resume",
                           "--num-envs", "8", "--iterations", "1"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "no run to resume" in proc.stderr
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "config.json").write_text(json.dumps({"motion": "elsewhere.npz"}))
    proc = subprocess.run([sys.executable, "-m", "pmx.train_policy", "--out", str(tmp_path / "run"), "--resume",
                           "--num-envs", "8", "--iterations", "1"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "different 'motion'" in proc.stderr


def test_run_logger_says_why_tensorboard_is_off(tmp_path, monkeypatch, capsys):
    import tensorboardX
    from pmx.rl.logging import PolicyLogger

    def refuse(*a, **k):
        raise PermissionError("tb/ is read-only")
    monkeypatch.setattr(tensorboardX, "SummaryWriter", refuse)
    logger = PolicyLogger(tmp_path, append=False)
    logger.log(1, 10, 10, {"episode/return": 1.5})
    logger.close()
    err = capsys.readouterr().err
    assert err.count("no TensorBoard events") == 1 and "PermissionError: tb/ is read-only" in err
    assert json.loads((tmp_path / "metrics.jsonl").read_text())["episode/return"] == 1.5


@pytest.mark.parametrize("kind, var_times_fan_in", [("torch", 1.0 / 3.0), ("lecun", 1.0)])
def test_kernel_init_matches_its_definition(kind, var_times_fan_in):
    """"torch" is PyTorch's nn.Linear default (rsl_rl, hence BeyondMimic): U(+-1/sqrt(fan_in)),
    variance 1/(3 fan_in); "lecun" is Brax's default, variance 1/fan_in."""
    from pmx.rl.networks import make_networks
    cfg = PPOConfig(num_envs=4, num_minibatches=1, kernel_init=kind)
    nets = make_networks({"state": 200, "privileged_state": 300}, 29, cfg)
    for net, key in ((nets.policy_network, 0), (nets.value_network, 1)):
        params = net.init(jax.random.PRNGKey(key))
        kernels = [x for p, x in jax.tree_util.tree_leaves_with_path(params)
                   if jax.tree_util.keystr(p).endswith("['kernel']")]
        assert len(kernels) == 4
        for k in kernels[:3]:   # hidden layers (the output layer has too few weights for a tight check)
            fan_in = k.shape[0]
            bound = np.sqrt(3.0 * var_times_fan_in / fan_in)
            assert float(jnp.max(jnp.abs(k))) <= bound * (1 + 1e-6)
            np.testing.assert_allclose(float(jnp.var(k)) * fan_in, var_times_fan_in, rtol=0.05)


def test_unknown_kernel_init_is_refused():
    with pytest.raises(ValueError, match="kernel_init"):
        PPOConfig(kernel_init="xavier")


def test_checkpoint_of_another_shape_names_the_leaf_and_the_hint(tmp_path):
    state = {"w": jnp.ones((4, 3)), "step": jnp.zeros((), jnp.int32)}
    ck = Checkpointer(tmp_path / "ck")
    ck.save(1, state)
    ck.close()
    with pytest.raises(CheckpointError, match=r"\['w'\] has shape \(4, 3\), the run expects \(8, 3\) \(the run's settings"):
        Checkpointer(tmp_path / "ck").restore({"w": jnp.ones((8, 3)), "step": jnp.zeros((), jnp.int32)})
    with pytest.raises(CheckpointError, match="different --num-envs"):
        Checkpointer(tmp_path / "ck", mismatch_hint="different --num-envs or motion?").restore(
            {"w": jnp.ones((8, 3)), "step": jnp.zeros((), jnp.int32)})


def test_onnx_export_of_a_missing_bundle_is_a_clear_error(tmp_path, capsys):
    from pmx.rl import onnx_export
    assert onnx_export.main([str(tmp_path / "nothing")]) == 2
    assert "policy bundle file missing" in capsys.readouterr().err


def test_clips_jsonl_pools_each_window_and_names_the_worst_clips(tmp_path):
    """The per-clip (C,) metrics go to clips.jsonl, not the scalar row: every clip_every iterations
    the falls / episodes pooled over the window (NaN for a clip without episodes), the partial
    window at close; a resume drops the rows after its checkpoint; worst_clips ranks by fall rate."""
    from pmx.rl.logging import PolicyLogger, read_clip_rows, worst_clips
    falls = [np.array([1.0, 0, 2]), np.array([0.0, 0, 1]), np.array([1.0, 0, 0])]
    eps = [np.array([2.0, 0, 2]), np.array([2.0, 0, 2]), np.array([1.0, 0, 4])]
    log = PolicyLogger(tmp_path, append=False, clip_names=("a", "b", "c"), clip_every=2)
    for it in range(3):
        log.log(it + 1, 10 * (it + 1), 10, {"episode/return": 1.0, "clip/falls": falls[it], "clip/episodes": eps[it],
                                            "clip/failure_rate_ema": np.array([0.1, 0.2, 0.3]) * it})
    log.close()
    rows = read_clip_rows(tmp_path)
    assert [r["iteration"] for r in rows] == [2, 3] and rows[0]["names"] == ["a", "b", "c"]
    assert rows[0]["fall_fraction"][0] == 0.25 and np.isnan(rows[0]["fall_fraction"][1])
    assert rows[0]["fall_fraction"][2] == 0.75 and rows[0]["episodes"] == [4, 0, 4]
    assert rows[1]["fall_fraction"] == [1.0, rows[1]["fall_fraction"][1], 0.0] and rows[1]["failure_rate_ema"][2] == 0.6
    assert "clip/falls" not in json.loads((tmp_path / "metrics.jsonl").read_text().splitlines()[0])
    assert worst_clips(rows[:1], 3) == [2, 0, 1]
    PolicyLogger(tmp_path, append=True, resume_from=2, clip_names=("a", "b", "c")).close()
    assert [r["iteration"] for r in read_clip_rows(tmp_path)] == [2]


# ----------------------------------------------------------------- portable training state (pmx.rl.portable)
def _portable_keys_ok(keys):
    assert not [k for k in keys if k.startswith(".env_state") or k.startswith(".curriculum.record")
                or k == ".curriculum.ep_length"], keys
    for k in (".curriculum.o_ref", ".curriculum.o_human", ".curriculum.stage", ".curriculum.updates", ".bin_failed",
              ".clip_failed", ".rng", ".iteration", ".learning_rate"):
        assert k in keys, k
    for prefix in (".params.policy", ".params.value", ".opt_state", ".normalizer"):
        assert any(k.startswith(prefix) for k in keys), prefix


@pytest.mark.slow   # the module's trainer: one MJX training iteration compiled (~90 s on 2 cores)
def test_portable_state_restores_every_portable_leaf_resets_the_worlds_and_trains(trainer, history, tmp_path):
    """Export after iteration 2, restore: every leaf but the per-world ones equals iteration 2's
    state (values and dtypes); the worlds are a fresh reset from fold_in(rng, RESET_SALT) with the
    restored task parameters and the curriculum records are zero (the one difference from a
    checkpoint); one iteration then runs with the module's compiled iteration (no second compile)."""
    from pmx.rl import portable
    states, *_ = history
    ts = states[2]
    assert int(np.asarray(ts.curriculum.record_count).sum()) > 0   # episodes in flight: something to lose
    record = trainer.env.library.record()
    path = portable.save(tmp_path / "state.npz", ts, {"library": record, "policy": "psp"})
    arrays, meta = portable.load(path)
    _portable_keys_ok(set(arrays))
    assert meta["iteration"] == 2 and meta["library"] == record and meta["config"]["policy"] == "psp"
    assert not (tmp_path / "state.npz.tmp").exists()

    restored = portable.restore(trainer, arrays, path)
    fresh = trainer.reset_worlds(jax.random.fold_in(ts.rng, portable.RESET_SALT), task_params(ts))
    assert _leaves_equal(restored.env_state, fresh)
    assert not _leaves_equal(restored.env_state, ts.env_state)
    got = dict(jax.tree_util.tree_flatten_with_path(restored)[0])
    n_portable = 0
    for p, leaf in jax.tree_util.tree_flatten_with_path(ts)[0]:
        key = jax.tree_util.keystr(p)
        mine = np.asarray(got[p])
        assert mine.dtype == np.asarray(leaf).dtype, key
        if portable.is_portable(key):
            np.testing.assert_array_equal(mine, np.asarray(leaf), err_msg=key)
            n_portable += 1
        elif key.startswith(".curriculum."):
            assert not mine.any(), key   # records and episode lengths start empty
    assert n_portable == len(arrays)

    nxt, metrics = trainer.iteration(restored)
    assert int(nxt.iteration) == 3
    assert trainer._jit_iteration._cache_size() == 1
    assert all(np.all(np.isfinite(np.asarray(v))) for k, v in metrics.items() if k != "curriculum/switch_metric")
    assert not _leaves_equal(nxt.params, restored.params)

    # a state of other shapes (another library: o_ref of other frames) is named by leaf
    bad = dict(arrays, **{".curriculum.o_ref": arrays[".curriculum.o_ref"][:, :10]})
    with pytest.raises(portable.PortableError, match=r"state\.npz: \.curriculum\.o_ref is float32\[1, 10\], "
                                                     r"this run's state has float32\[1, 151\]"):
        portable.restore(trainer, bad, path)
    with pytest.raises(portable.PortableError, match=r"state\.npz: .*lacks \['\.bin_failed'\]"):
        portable.restore(trainer, {k: v for k, v in arrays.items() if k != ".bin_failed"}, path)


def _tiny_state(iteration=3):
    """A ``TrainingState`` of a few small leaves (no env), for the file-format tests."""
    from pmx.rl.train import TrainingState
    return TrainingState(params={"w": jnp.arange(6.0).reshape(2, 3)}, opt_state=(jnp.ones(3),), normalizer={},
                         env_state={"qpos": jnp.ones((8, 4))}, bin_failed=jnp.zeros((1, 4)),
                         curriculum={"o_ref": jnp.ones((1, 5))}, rng=jax.random.PRNGKey(1),
                         iteration=jnp.asarray(iteration, jnp.int32), learning_rate=jnp.asarray(1e-3),
                         clip_failed=jnp.zeros(1))


def test_portable_file_round_trip_and_bad_files_name_the_file(tmp_path):
    from pmx.rl import portable
    path = portable.save(tmp_path / "s.npz", _tiny_state(), {"library": {"clips": []}, "policy": "psp"})
    arrays, meta = portable.load(path)
    assert sorted(arrays) == [".bin_failed", ".clip_failed", ".curriculum['o_ref']", ".iteration", ".learning_rate",
                              ".opt_state[0]", ".params['w']", ".rng"]   # the env state is left out
    np.testing.assert_array_equal(arrays[".params['w']"], np.arange(6.0).reshape(2, 3))
    assert meta["iteration"] == 3 and meta["version"] == portable.VERSION
    data = path.read_bytes()
    at = data.index(b"__portable__.npy") + 60   # inside the metadata's compressed bytes
    for name, content in (("truncated.npz", data[: len(data) // 2]), ("garbage.npz", b"\0garbage" * 40),
                          ("flipped.npz", data[:at] + bytes([data[at] ^ 0xFF]) + data[at + 1:])):
        (tmp_path / name).write_bytes(content)
        with pytest.raises(portable.PortableError, match=f"{tmp_path / name}: not a readable portable training "
                                                         f"state, the file is truncated or corrupt"):
            portable.load(tmp_path / name)
    with pytest.raises(portable.PortableError, match=f"{tmp_path / 'none.npz'}: no such portable"):
        portable.load(tmp_path / "none.npz")
    np.savez(tmp_path / "plain.npz", w=np.ones(3))
    with pytest.raises(portable.PortableError, match=r"plain\.npz: an \.npz without '__portable__' metadata"):
        portable.load(tmp_path / "plain.npz")


def test_portable_state_carries_the_run_logs_and_the_continued_run_extends_them(tmp_path):
    """The exported run's metrics.jsonl and clips.jsonl ride in the file; the new run directory gets
    their rows up to the state's iteration, its logger appends after them, and the learning curve's
    time axis (pmx.rl.compare.elapsed) counts the training's own seconds, not the gap between the
    two machines. A version-1 file (no logs) is still read."""
    import json as _json
    from pmx.rl import compare, portable
    from pmx.rl.logging import PolicyLogger
    old = tmp_path / "old"
    old.mkdir()
    rows = [{"iteration": i, "env_steps": 100 * i, "env_steps_per_s": 50.0, "wall_time": 1000.0 + 2 * i}
            for i in range(1, 6)]
    (old / "metrics.jsonl").write_text("".join(_json.dumps(r) + "\n" for r in rows))
    (old / "clips.jsonl").write_text(_json.dumps({"iteration": 5, "env_steps": 500, "falls": [0, 1]}) + "\n")
    path = portable.save(tmp_path / "s.npz", _tiny_state(iteration=3), {"library": {"clips": []}}, run_dir=old)
    arrays, meta = portable.load(path)
    assert not any(k.startswith(portable.LOG_PREFIX) for k in arrays) and meta["logs"] == ["clips.jsonl",
                                                                                             "metrics.jsonl"]
    new = tmp_path / "new"
    new.mkdir()
    assert portable.restore_logs(meta, new, 3) == ["clips.jsonl", "metrics.jsonl"]
    kept = [_json.loads(x) for x in (new / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in kept] == [1, 2, 3] and kept == rows[:3]
    assert (new / "clips.jsonl").read_text() == ""   # its one row is after iteration 3
    logger = PolicyLogger(new, append=True, resume_from=3)
    logger.log(4, 400, 100, {"episode/length": 7.0})
    logger.close()
    got = [_json.loads(x) for x in (new / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in got] == [1, 2, 3, 4] and got[3]["episode/length"] == 7.0
    # elapsed: 2 s per iteration (100 steps at 50/s), whatever the wall clock between the machines
    got[3]["env_steps_per_s"] = 25.0   # the continued run's first iteration: 4 s (its compile)
    np.testing.assert_allclose(compare.elapsed(got), [0, 2, 4, 8])
    assert got[3]["wall_time"] - got[2]["wall_time"] > 1e6   # the real gap, left out
    # a version-1 file: no logs, still loaded
    meta1 = {k: v for k, v in meta.items() if k not in ("log_texts", "logs")}
    meta1["version"] = 1
    np.savez_compressed(tmp_path / "v1.npz", **arrays, __portable__=np.frombuffer(_json.dumps(meta1).encode(),
                                                                                  np.uint8))
    a1, m1 = portable.load(tmp_path / "v1.npz")
    assert sorted(a1) == sorted(arrays) and m1["log_texts"] == {} and portable.restore_logs(m1, new, 3) == []


def test_cli_resume_portable_with_another_library_or_policy_is_a_named_error(tmp_path, capsys):
    """Checked before anything compiles: a portable state of another library names the clips, one of
    another policy kind names the config entry; --resume with --resume-portable is refused."""
    from pmx.rl import portable
    from pmx.rl.train import LibraryMismatchError
    from pmx.train_policy import build, check_portable, main, parse_args, run_config
    argv = ["--num-envs", "8", "--iterations", "1"]
    args = parse_args(["--out", str(tmp_path / "x"), *argv])
    config = run_config(args, *build(args)[1:])
    other_clip = {"clips": [{"name": "default_motion", "frames": 12, "sha256": "0" * 64, "source": "x"}]}
    portable.save(tmp_path / "lib.npz", _tiny_state(), dict(config, library=other_clip))
    portable.save(tmp_path / "kind.npz", _tiny_state(), dict(config, policy="beyondmimic"))
    assert main(["--out", str(tmp_path / "a"), "--resume-portable", str(tmp_path / "lib.npz"), *argv]) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path / 'lib.npz'}: --resume with another motion library" in err
    assert "clip 'default_motion' has 301 frames, the run's 12" in err
    assert main(["--out", str(tmp_path / "b"), "--resume-portable", str(tmp_path / "kind.npz"), *argv]) == 2
    assert f"{tmp_path / 'kind.npz'}: --resume-portable with a different 'policy' than the exported run's" \
        in capsys.readouterr().err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    # the motion's paths may differ (another machine): the library's content hashes decide
    check_portable({"library": config["library"], "config": dict(config, motion="/elsewhere/**/*.csv")}, config, "f")
    with pytest.raises(LibraryMismatchError, match="^f: --resume with another motion library"):
        check_portable({"library": other_clip, "config": config}, config, "f")
    with pytest.raises(SystemExit):
        parse_args(["--out", "r", "--resume", "--resume-portable", "f.npz"])
