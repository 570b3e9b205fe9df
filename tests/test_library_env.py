"""Motion libraries in the MJX environment and its sampler: two short clips of different lengths.
Every world's frame stays inside its own clip over a rollout that crosses clip ends and its
reference lookups are its clip's own frames; the clip, bin and frame draws follow their weights.
One reset and one step are compiled (few worlds, XLA's heavy optimisations off)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pmx.motion import default_motion
from pmx.motion.library import MotionLibrary, clip_sha256
from pmx.sim import commands, config
from pmx.sim.tracking_env import TrackingEnv, VecTrackingEnv

pytestmark = pytest.mark.usefixtures("fast_compile")


def _marked(motion, offset: float):
    """The clip with every frame's joint angles shifted by offset + 1e-3 t: frames of the two
    clips, and frames within a clip, are told apart by their reference joint angles."""
    t = np.arange(motion.num_frames, dtype=np.float32)[:, None]
    return motion.replace(joint_pos=motion.joint_pos + offset + 1e-3 * t)


@pytest.fixture(scope="module")
def library():
    a, b = _marked(default_motion(duration=0.5), 0.0), _marked(default_motion(duration=0.9), 0.05)
    return MotionLibrary(names=("short", "long"), motions=(a, b), sources=("", ""),
                         hashes=(clip_sha256(a), clip_sha256(b)))


def test_library_record_and_layout(library):
    env = TrackingEnv(library, config.deterministic(config.psp()))
    assert env.num_clips == 2 and list(env.clip_frames) == [26, 46] and env.num_frames == 46
    ref = env.ref
    assert ref.joint_pos.shape == (2, 46, 29) and list(np.asarray(ref.clip_frames)) == [26, 46]
    # padding repeats the short clip's last frame
    np.testing.assert_array_equal(np.asarray(ref.body_pos_w[0, 26:]),
                                  np.repeat(library.motions[0].body_pos_w[-1:], 20, 0))
    np.testing.assert_array_equal(env.o_human[0, 26:], library.motions[0].pressure_offset[-1])
    assert commands.reference_bytes(ref) == sum(x.nbytes for x in jax.tree_util.tree_leaves(jax.device_get(ref)))
    rec = library.record()
    assert [c["frames"] for c in rec["clips"]] == [26, 46] and rec["clips"][1]["name"] == "long"
    assert library.index("long") == 1 and library.index(library.hashes[0]) == 0
    with pytest.raises(KeyError, match="'nope' is neither a clip name nor a clip sha256"):
        library.index("nope")


@pytest.mark.slow   # its own MJX compile of a two-clip env (~45 s on 2 cores): the full suite runs it
def test_every_world_stays_inside_its_own_clip(library):
    """Six worlds, 40 steps of zero actions: the 26-frame clip ends (time-out) within the rollout.
    Every step, each world's frame is inside its clip, its observed reference command is its clip's
    own frame, and the o_ref it read is the one of its (clip, frame) (o_ref encodes both)."""
    env = TrackingEnv(library, config.deterministic(config.psp()))
    n = 6
    venv = VecTrackingEnv(env, n)
    frames = env.clip_frames
    code = np.zeros((2, env.num_frames), np.float32)     # o_ref[c, t] = 100 c + t on the clip's frames
    for c in range(2):
        code[c] = 100 * c + np.minimum(np.arange(env.num_frames), frames[c] - 1)
    params = env.initial_params().replace(o_ref=jnp.asarray(code))
    reset, step = jax.jit(venv.reset), jax.jit(venv.step)
    s = reset(jax.random.PRNGKey(0), params)
    ends = {0: 0, 1: 0}
    seen_clips = set()
    for k in range(40):
        info = jax.device_get(s.info)
        clip, frame = info["clip"], info["frame"]
        seen_clips |= set(clip.tolist())
        assert (frame >= 0).all() and (frame < frames[clip]).all(), (k, clip, frame)
        np.testing.assert_array_equal(info["o_ref"], 100 * clip + frame)
        want = np.stack([library.motions[c].joint_pos[f] for c, f in zip(clip, frame)])
        np.testing.assert_allclose(np.asarray(s.obs["state"])[:, :29], want, atol=1e-6)
        s = step(s, jnp.zeros((n, 29)), params)
        info, done = jax.device_get(s.info), np.asarray(s.done) > 0.5
        dclip, dframe = info["done_clip"], info["done_frame"]
        assert (dframe < frames[dclip]).all()
        np.testing.assert_array_equal(np.asarray(s.metrics["pressure/o_ref"]), 100 * dclip + dframe)
        timed_out = done & ~info["failed"]
        # a time-out happens at the last frame of the world's own clip (or at the episode cap)
        assert (dframe[timed_out] == frames[dclip[timed_out]] - 1).all()
        for c in (0, 1):
            ends[c] += int((timed_out & (dclip == c)).sum())
    assert seen_clips == {0, 1} and ends[0] > 0


def test_clip_bin_and_frame_draws_follow_their_weights():
    """20 000 draws of sample_start over three clips (101, 201 and 51 frames at 50 fps): the clip
    frequencies match p_c = duration_c (clip_uniform + clip_failed_c) / sum within 4 binomial
    standard deviations; within a clip, a bin with a large failure count draws its share by that
    clip's own probabilities; padded bins have probability exactly 0 and no draw leaves its clip."""
    cfg = config.SamplingConfig(clip_uniform=0.1)
    table = commands.clip_table([101, 201, 51], 50.0, cfg)
    assert list(table.n_bins) == [3, 5, 2] and table.max_bins == 5
    bins = np.zeros((3, 5), np.float32)
    bins[1, 3] = 2.0                                    # clip 1: failures in its bin 3
    clip_failed = np.array([0.0, 0.5, 0.2], np.float32)
    params = commands.TaskParams(o_ref=jnp.zeros((3, 201)), bin_failed=jnp.asarray(bins),
                                 clip_failed=jnp.asarray(clip_failed))
    m = 20000
    keys = jax.random.split(jax.random.PRNGKey(0), m)
    clips, frames = (np.asarray(x) for x in jax.jit(jax.vmap(
        lambda k: commands.sample_start(k, params, table, cfg)))(keys))
    dur = np.array([100, 200, 50]) / 50.0
    p = dur * (0.1 + clip_failed) / np.sum(dur * (0.1 + clip_failed))
    freq = np.bincount(clips, minlength=3) / m
    assert np.all(np.abs(freq - p) < 4 * np.sqrt(p * (1 - p) / m)), (freq, p)
    assert np.all(frames < np.array([100, 200, 50])[clips] ) and frames.min() >= 0
    # clip 1's bin probabilities: (2 + 0.1/5) / (2 + 0.1) for bin 3 (frames [120, 160))
    q = np.asarray(commands.sampling_probabilities(jnp.asarray(bins[1]), 5, table.floor[1], cfg))
    np.testing.assert_allclose(q, np.array([0.02, 0.02, 0.02, 2.02, 0.02]) / 2.1, rtol=1e-6)
    in1 = frames[clips == 1]
    share = np.mean((in1 >= 120) & (in1 < 160))
    assert abs(share - q[3]) < 4 * np.sqrt(q[3] * (1 - q[3]) / in1.size)
    # clip 2 has 2 bins: bins 2..4 are padding, never drawn (probability exactly 0), kernel or not
    for kernel in (1, 3):
        kc = dataclasses.replace(cfg, kernel_size=kernel)
        q2 = np.asarray(commands.sampling_probabilities(jnp.asarray([0.0, 5.0, 0.0, 0.0, 0.0]), 2, table.floor[2], kc))
        assert (q2[2:] == 0.0).all() and q2.sum() == pytest.approx(1.0)
    # sampling off: clips by duration alone
    off = dataclasses.replace(cfg, enabled=False)
    np.testing.assert_allclose(np.asarray(commands.clip_probabilities(jnp.asarray(clip_failed), table, off)),
                               dur / dur.sum(), rtol=1e-6)


def test_per_clip_failure_statistics():
    """update_bin_failures files each failure into its clip's bin (one segment sum over (clip, bin));
    update_clip_failures moves a clip's rate toward failures / ended episodes of that clip, and
    leaves a clip with no ended episode unchanged."""
    cfg = config.SamplingConfig(ema_alpha=1.0, clip_ema_alpha=0.5)
    table = commands.clip_table([101, 201], 50.0, cfg)   # 3 bins of 100/3 frames, 5 bins of 40
    failed = jnp.array([True, True, False, True])
    clip = jnp.array([0, 1, 1, 1])
    frame = jnp.array([50, 50, 10, 200])
    got = np.asarray(commands.update_bin_failures(jnp.zeros((2, 5)), failed, clip, frame, table, cfg))
    want = np.zeros((2, 5))
    want[0, 1] = 1          # 50 / 33.3 -> bin 1 of clip 0
    want[1, 1] = 1          # 50 / 40 -> bin 1 of clip 1
    want[1, 4] = 1          # the last frame -> the clip's last bin
    np.testing.assert_array_equal(got, want)
    ended = jnp.array([True, True, True, False])
    rate = np.asarray(commands.update_clip_failures(jnp.array([0.2, 0.4, 0.7]), failed, ended,
                                                    jnp.array([0, 1, 1, 1]), cfg))
    # clip 0: 1 of 1 failed -> 0.5 * 1 + 0.5 * 0.2; clip 1: 1 of 2 -> 0.5 * 0.5 + 0.5 * 0.4; clip 2: none ended
    np.testing.assert_allclose(rate, [0.6, 0.45, 0.7], rtol=1e-6)
