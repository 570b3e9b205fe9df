"""The MJX G1 tracking environment: shapes, determinism, rewards, terminations, pressure, NaN guard,
adaptive sampling and MJX-vs-MuJoCo agreement. One vmapped reset and one vmapped step are compiled
for the whole module (a handful of worlds on the CPU)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from pmx import rotations as R
from pmx.motion import default_motion
from pmx.sim import commands, config, observations, rewards, terminations
from pmx.g1 import constants as g1
from pmx.sim.quantities import RobotView, relative_reference, robot_pressure
from pmx.sim.tracking_env import TrackingEnv, VecTrackingEnv

N = 4


@pytest.fixture(scope="module")
def motion():
    return default_motion(duration=4.0)


@pytest.fixture(scope="module")
def env(motion):
    return TrackingEnv(motion, config.psp())


@pytest.fixture(scope="module")
def venv(env):
    return VecTrackingEnv(env, N, jax.random.PRNGKey(7))


@pytest.fixture(scope="module")
def fns(venv):
    return jax.jit(venv.reset), jax.jit(venv.step)


def _standing_params(env):
    """Task params whose sampling puts every start in the first bin (both feet planted there)."""
    p = env.initial_params()
    return p.replace(bin_failed=p.bin_failed.at[0].set(1e6))


# explicit start frames in the standing phase of the 4-s default motion (its weight shift starts at
# frame 16; 10 steps from frame 6 end before it has moved the CoM by a millimetre)
STANDING_FRAMES = jnp.asarray([0, 2, 4, 6], jnp.int32)   # one per world (N = 4)


def _clip0(env):
    """The one clip of the env's (one-clip library) reference, in the (T, ...) layout."""
    return jax.tree_util.tree_map(lambda x: x[0], env.ref.replace(clip_frames=None))


def _ref_action(env, frames):
    f = jnp.clip(frames + 1, 0, env.num_frames - 1)
    return (_clip0(env).joint_pos[f] - env.default_joint_pos) / env.action_scale


def _exact_start(env, s):
    """The reset state with the reference-state noise removed (root pose, joints and velocities
    exactly those of the reference at each world's start frame)."""
    f = s.info["frame"]
    ref = _clip0(env)
    qpos = jnp.concatenate([ref.root_pos_w[f], ref.root_quat_w[f], ref.joint_pos[f]], axis=-1)
    ang_b = R.quat_rotate_inv(ref.root_quat_w[f], ref.root_ang_vel_w[f])
    qvel = jnp.concatenate([ref.root_lin_vel_w[f], ang_b, ref.joint_vel[f]], axis=-1)
    return s.replace(pipeline_state=s.pipeline_state.replace(qpos=qpos, qvel=qvel))


@pytest.fixture(scope="module")
def rollout(env, fns):
    """10 control steps of every world following the reference joint targets from an exact
    reference start in the standing phase of the default motion."""
    reset, step = fns
    params = _standing_params(env)
    s0 = _exact_start(env, reset(jax.random.PRNGKey(0), params, STANDING_FRAMES))
    states = [s0]
    s = s0
    for _ in range(10):
        s = step(s, _ref_action(env, s.info["frame"]), params)
        states.append(s)
    return params, states


# ------------------------------------------------------------------------------ shapes, determinism
def test_reset_and_step_shapes(env, rollout):
    _, states = rollout
    s0, s1 = states[0], states[1]
    n_policy = 29 * 2 + 3 + 6 + 3 + 3 + 29 * 3
    n_critic = 29 * 2 + 3 + 6 + 14 * 3 + 14 * 6 + 3 + 3 + 29 * 3 + 2
    assert s0.obs["state"].shape == (N, n_policy)
    assert s0.obs["privileged_state"].shape == (N, n_critic)
    assert s1.reward.shape == (N,) and s1.done.shape == (N,)
    assert s1.pipeline_state.qpos.shape == (N, env.mj_model.nq)
    for s in states:
        for leaf in jax.tree_util.tree_leaves((s.obs, s.reward, s.metrics)):
            assert np.isfinite(np.asarray(leaf)).all()
    assert np.all(np.asarray(states[-1].info["step"]) >= 1)


def test_determinism_under_seed(env, fns, rollout):
    reset, step = fns
    params, states = rollout
    again = _exact_start(env, reset(jax.random.PRNGKey(0), params, STANDING_FRAMES))
    np.testing.assert_array_equal(np.asarray(again.obs["state"]), np.asarray(states[0].obs["state"]))
    s = step(again, _ref_action(env, again.info["frame"]), params)
    np.testing.assert_array_equal(np.asarray(s.pipeline_state.qpos), np.asarray(states[1].pipeline_state.qpos))
    noisy_a = reset(jax.random.PRNGKey(0), params, STANDING_FRAMES)
    noisy_b = reset(jax.random.PRNGKey(0), params, STANDING_FRAMES)
    np.testing.assert_array_equal(np.asarray(noisy_a.pipeline_state.qpos), np.asarray(noisy_b.pipeline_state.qpos))
    other = reset(jax.random.PRNGKey(1), params, STANDING_FRAMES)
    assert not np.allclose(np.asarray(other.pipeline_state.qpos), np.asarray(noisy_a.pipeline_state.qpos))


def test_frames_advance_and_reference_tracked(env, rollout):
    _, states = rollout
    start = np.asarray(states[0].info["frame"])
    end = np.asarray(states[-1].info["frame"])
    done_any = np.stack([np.asarray(s.done) for s in states[1:]]).any(0)
    np.testing.assert_array_equal(end[~done_any], start[~done_any] + 10)
    # following the reference joint targets from a reference start keeps the robot upright
    assert not done_any.any()
    assert np.all(np.asarray(states[-1].metrics["reward/motion_body_pos"]) > 0.5 * 1.0 * env.cfg.ctrl_dt)


def test_symmetric_stance_pressure_offset_is_one_half(rollout):
    """Standing on both feet in the left-right symmetric default pose, each foot carries half the
    weight: o_R = phi_r / (phi_l + phi_r) = 0.5. The contact solver and the unfed-back PD droop make
    it drift by at most 0.0074 over these 8 steps x 4 worlds (measured, MJX on the CPU); 0.02 leaves
    room for float differences across backends. A formula with the other foot's load, a missing
    normalisation or the airborne constant on a loaded step lands far outside."""
    _, states = rollout
    o = np.stack([np.asarray(s.info["o_robot"]) for s in states[3:]])
    contact = np.stack([np.asarray(s.info["foot_contact"]) for s in states[3:]])
    assert contact.all(), "both feet should be loaded in the standing phase of the default motion"
    assert np.abs(o - 0.5).max() < 0.02, o


def test_nan_guard_terminates_and_resets(env, fns, rollout):
    _, step = fns
    params, states = rollout
    s = states[-1]
    bad = s.pipeline_state.replace(qvel=s.pipeline_state.qvel.at[1, 0].set(jnp.nan))
    s = step(s.replace(pipeline_state=bad), jnp.zeros((N, 29)), params)
    assert float(s.done[1]) == 1.0 and bool(s.info["failed"][1])
    assert float(s.info["nan_reset"][1]) == 1.0 and float(s.info["nan_reset"][0]) == 0.0
    assert float(s.metrics["termination/nan"][1]) == 1.0
    assert np.isfinite(np.asarray(s.pipeline_state.qpos)).all()
    assert np.isfinite(np.asarray(s.reward)).all()
    assert int(s.info["step"][1]) == 0


# ------------------------------------------------------------------------------------ rewards
def _view_from_ref(env, t):
    f = commands.frame_at(env.ref, t, 0)
    return f, RobotView(
        body_pos_w=f.body_pos_w, body_quat_w=f.body_quat_w, body_lin_vel_w=f.body_lin_vel_w,
        body_ang_vel_w=f.body_ang_vel_w, joint_pos=f.joint_pos, joint_vel=f.joint_vel,
        base_lin_vel_b=R.quat_rotate_inv(f.root_quat_w, f.root_lin_vel_w),
        base_ang_vel_b=R.quat_rotate_inv(f.root_quat_w, f.root_ang_vel_w),
        foot_force=jnp.array([160.0, 160.0]), undesired_force=jnp.zeros(()), undesired_count=jnp.zeros(()))


def _ctx(env, view, f, o_ref, action=None):
    rel = relative_reference(view, f, env.idx.anchor)
    o_robot, _ = robot_pressure(view.foot_force, env.cfg.pressure.contact_force, env.cfg.pressure.k)
    a = jnp.zeros(29) if action is None else action
    return rewards.RewardContext(robot=view, ref=f, rel=rel, anchor=env.idx.anchor,
                                 tracked=tuple(int(i) for i in env.idx.tracked), action=a,
                                 last_action=jnp.zeros(29), jnt_soft_range=env.jnt_soft_range,
                                 o_robot=o_robot, o_ref=o_ref)


def test_reward_is_maximal_on_the_reference(env):
    cfg = env.cfg.rewards
    f, view = _view_from_ref(env, 40)
    total, terms = rewards.compute_rewards(_ctx(env, view, f, o_ref=jnp.asarray(0.5)), cfg, env.cfg.ctrl_dt)
    positive = sum(w for w in cfg.weights.values() if w > 0) * env.cfg.ctrl_dt
    np.testing.assert_allclose(float(total), positive, rtol=1e-5)
    for name, w in cfg.weights.items():
        if w > 0:
            np.testing.assert_allclose(float(terms[f"reward/{name}"]), w * env.cfg.ctrl_dt, rtol=1e-5)
    # any deviation lowers it: shift the robot, rotate it, or unbalance its feet
    shifted = view.replace(body_pos_w=view.body_pos_w + jnp.array([0.1, 0.0, 0.05]))
    lower, _ = rewards.compute_rewards(_ctx(env, shifted, f, jnp.asarray(0.5)), cfg, env.cfg.ctrl_dt)
    assert float(lower) < float(total)
    q = R.axis_angle_to_quat(jnp.array([0.0, 0.3, 0.0]))
    tilted = view.replace(body_quat_w=R.quat_mul(jnp.broadcast_to(q, view.body_quat_w.shape), view.body_quat_w))
    lower, _ = rewards.compute_rewards(_ctx(env, tilted, f, jnp.asarray(0.5)), cfg, env.cfg.ctrl_dt)
    assert float(lower) < float(total)
    one_foot = view.replace(foot_force=jnp.array([320.0, 0.0]))
    _, t2 = rewards.compute_rewards(_ctx(env, one_foot, f, jnp.asarray(0.5)), cfg, env.cfg.ctrl_dt)
    std = cfg.stds["foot_pressure_offset"]
    expected = cfg.weights["foot_pressure_offset"] * np.exp(-0.25 / std**2) * env.cfg.ctrl_dt
    np.testing.assert_allclose(float(t2["reward/foot_pressure_offset"]), expected, rtol=1e-4)


def test_relative_reference_reanchors_to_robot_xy_and_yaw(env):
    f, view = _view_from_ref(env, 10)
    yaw = R.axis_angle_to_quat(jnp.array([0.0, 0.0, 0.7]))
    moved = view.replace(
        body_pos_w=R.quat_rotate(jnp.broadcast_to(yaw, view.body_pos_w.shape[:-1] + (4,)), view.body_pos_w)
        + jnp.array([1.0, -2.0, 0.0]),
        body_quat_w=R.quat_mul(jnp.broadcast_to(yaw, view.body_quat_w.shape), view.body_quat_w))
    rel = relative_reference(moved, f, env.idx.anchor)
    # the moved robot IS the re-anchored reference: body-relative errors vanish
    np.testing.assert_allclose(np.asarray(rel.body_pos_w), np.asarray(moved.body_pos_w), atol=1e-5)
    ang = R.quat_error_angle(rel.body_quat_w, moved.body_quat_w)
    assert float(jnp.max(ang)) < 1e-3


def test_beyondmimic_has_no_pressure_term(env):
    cfg = config.beyondmimic().rewards
    f, view = _view_from_ref(env, 5)
    _, terms = rewards.compute_rewards(_ctx(env, view, f, jnp.asarray(0.5)), cfg, 0.02)
    assert "reward/foot_pressure_offset" not in terms
    bad = dataclasses.replace(cfg, weights=dict(cfg.weights, nonsense=1.0))
    with pytest.raises(KeyError, match="nonsense"):
        rewards.compute_rewards(_ctx(env, view, f, jnp.asarray(0.5)), bad, 0.02)


def test_costs(env):
    f, view = _view_from_ref(env, 5)
    c = _ctx(env, view, f, jnp.asarray(0.5), action=jnp.ones(29))
    assert float(rewards.action_rate_l2(c, env.cfg.rewards)) == pytest.approx(29.0)
    hi = env.jnt_soft_range[:, 1]
    over = view.replace(joint_pos=view.joint_pos.at[3].set(hi[3] + 0.2))
    c = _ctx(env, over, f, jnp.asarray(0.5))
    assert float(rewards.joint_limit(c, env.cfg.rewards)) == pytest.approx(0.2, abs=1e-5)


# ------------------------------------------------------------------------------- terminations
def test_each_termination_fires_when_forced(env):
    cfg = env.cfg.terminations
    f, view = _view_from_ref(env, 20)
    a, ee = env.idx.anchor, tuple(int(i) for i in env.idx.end_effectors)
    rel = relative_reference(view, f, a)
    fell, flags = terminations.compute_falls(view, f, rel, a, ee, cfg)
    assert not bool(fell) and all(float(v) == 0.0 for v in flags.values())

    low = view.replace(body_pos_w=view.body_pos_w.at[:, 2].add(-0.3))
    rel_low = relative_reference(low, f, a)
    assert bool(terminations.anchor_height(low, f, rel_low, a, ee, cfg))

    q = R.axis_angle_to_quat(jnp.array([1.4, 0.0, 0.0]))
    tipped = view.replace(body_quat_w=view.body_quat_w.at[a].set(R.quat_mul(q, view.body_quat_w[a])))
    assert bool(terminations.anchor_orientation(tipped, f, relative_reference(tipped, f, a), a, ee, cfg))
    assert not bool(terminations.anchor_height(tipped, f, relative_reference(tipped, f, a), a, ee, cfg))

    foot = ee[0]
    raised = view.replace(body_pos_w=view.body_pos_w.at[foot, 2].add(0.3))
    rr = relative_reference(raised, f, a)
    assert bool(terminations.end_effector_height(raised, f, rr, a, ee, cfg))
    assert not bool(terminations.anchor_height(raised, f, rr, a, ee, cfg))


# ---------------------------------------------------------------------- reference and task
def test_frame_is_the_reference_at_one_index(env, motion):
    """``frame_at`` indexes every ``MotionRef`` field (the one field list), clipped into [0, T-1],
    of a one-clip reference and of clip 0 of the env's one-clip library alike; the pressure
    reference is no reference field: the env starts TaskParams.o_ref from the motion file's
    ``pressure_offset`` and reads it only from TaskParams."""
    single = commands.motion_ref_from_motion(motion)
    ref, last = env.ref, env.ref.num_frames - 1
    assert ref.num_clips == 1 and ref.num_frames == single.num_frames == motion.num_frames
    fields = [f.name for f in dataclasses.fields(commands.MotionRef) if f.name != "clip_frames"]
    for t, want in ((7, 7), (-3, 0), (last + 5, last)):
        f = commands.frame_at(ref, jnp.asarray(t), 0)
        g = commands.frame_at(single, jnp.asarray(t))
        assert isinstance(f, commands.Frame) and f.clip_frames is None
        for name in fields:
            got, full = np.asarray(getattr(f, name)), np.asarray(getattr(single, name))
            np.testing.assert_array_equal(got, full[want])
            np.testing.assert_array_equal(np.asarray(getattr(g, name)), full[want])
    with pytest.raises(ValueError, match="clip index"):
        commands.frame_at(ref, 0)
    assert "pressure_offset" not in {field.name for field in dataclasses.fields(commands.MotionRef)}
    params = env.initial_params()
    np.testing.assert_array_equal(np.asarray(params.o_ref), np.asarray(motion.pressure_offset, np.float32)[None])
    assert params.bin_failed.shape == (1, commands.num_bins(ref.num_frames, env.fps, env.cfg.sampling))


# ------------------------------------------------------------------------------- sampling
def test_adaptive_sampling_matches_numpy():
    cfg = config.SamplingConfig(ema_alpha=0.1, kernel_size=3)
    rng = np.random.default_rng(0)
    prev = rng.random(6).astype(np.float32)
    failed = rng.random(50) < 0.3
    # 251 frames at 50 fps: floor(251 / 50) + 1 = 6 bins of 250 / 6 frames
    frame = rng.integers(0, 251, 50)
    table = commands.clip_table([251], 50.0, cfg)
    got = commands.update_bin_failures(jnp.asarray(prev)[None], jnp.asarray(failed), jnp.zeros(50, jnp.int32),
                                       jnp.asarray(frame), table, cfg)
    counts = np.zeros(6)
    for f_, fr in zip(failed, frame):
        counts[min(int(fr * 6 // 250), 5)] += f_
    np.testing.assert_allclose(np.asarray(got)[0], 0.1 * counts + 0.9 * prev, rtol=1e-6)

    probs = np.asarray(commands.sampling_probabilities(jnp.asarray([0.0, 0.0, 1.0, 0.0]), 4,
                                                       np.float32(cfg.uniform_ratio / 4), cfg))
    assert probs.sum() == pytest.approx(1.0)
    # a failure in bin 2 makes bin 2 and the bins just before it likelier than the one after
    assert probs[2] > probs[3] and probs[1] > probs[3] and probs[0] < probs[1]


def test_start_frames_stay_in_their_bin():
    cfg = config.SamplingConfig()
    bins = jnp.asarray([[0.0, 0.0, 50.0, 0.0]])      # 199 frames: 4 bins of 49.5 start frames
    params = commands.TaskParams(o_ref=jnp.zeros((1, 199)), bin_failed=bins)
    table = commands.clip_table([199], 50.0, cfg)
    keys = jax.random.split(jax.random.PRNGKey(3), 200)
    clips, frames = (np.asarray(x) for x in jax.vmap(lambda k: commands.sample_start(k, params, table, cfg))(keys))
    assert (clips == 0).all() and frames.min() >= 0 and frames.max() <= 197
    assert np.mean((frames >= 99) & (frames < 149)) > 0.9
    with pytest.raises(ValueError, match="bin_failed"):
        commands.sample_start(keys[0], params, commands.clip_table([300], 50.0, cfg), cfg)


@pytest.mark.parametrize("num_frames,fps,bin_seconds,bins", [(368, 50.0, 1.0, 8), (201, 50.0, 1.0, 5),
                                                              (90, 30.0, 1.0, 4), (101, 50.0, 0.5, 5),
                                                              (76, 50.0, 0.5, 4), (40, 50.0, 1.0, 1)])
def test_bins_partition_the_start_frames_as_failures_are_filed(num_frames, fps, bin_seconds, bins):
    """BeyondMimic's bin count; every frame but the last starts episodes from exactly one bin (the old
    inclusive upper bound gave each bin boundary frame two bins' probability), the bins differ in
    width by at most one frame (the old 1-s bins left a short last bin with a whole bin's
    probability), and a failure at a frame is counted in the bin that frame starts from."""
    cfg = config.SamplingConfig(bin_seconds=bin_seconds)
    n = commands.num_bins(num_frames, fps, cfg)
    assert n == bins == num_frames // (bin_seconds * fps) + 1
    owners, widths = {}, []
    for b in range(n):
        lo, hi = (int(x) for x in commands.bin_start_frames(b, num_frames, np.float32(
            commands.bin_width(num_frames, fps, cfg))))
        assert 0 <= lo < hi <= num_frames - 1
        widths.append(hi - lo)
        for f in range(lo, hi):
            owners.setdefault(f, []).append(b)
    assert sorted(owners) == list(range(num_frames - 1))
    assert all(len(bs) == 1 for bs in owners.values())
    assert max(widths) - min(widths) <= 1
    once = dataclasses.replace(cfg, ema_alpha=1.0)
    table = commands.clip_table([num_frames], fps, cfg)
    zero = jnp.array([0])
    for f, (b,) in owners.items():
        filed = commands.update_bin_failures(jnp.zeros((1, n)), jnp.array([True]), zero, jnp.array([f]), table, once)[0]
        assert int(jnp.argmax(filed)) == b and float(filed.sum()) == 1.0
    last = commands.update_bin_failures(jnp.zeros((1, n)), jnp.array([True]), zero, jnp.array([num_frames - 1]),
                                        table, once)[0]
    assert int(jnp.argmax(last)) == n - 1
    with pytest.raises(ValueError, match="bin_failed"):
        commands.update_bin_failures(jnp.zeros((1, n + 1)), jnp.array([True]), zero, jnp.array([0]), table, cfg)


def test_motion_at_wrong_rate_is_refused(motion):
    import pmx.motion as pm
    slow = pm.resample_motion(motion, 30.0)
    with pytest.raises(ValueError, match="fps"):
        TrackingEnv(slow, config.default())


# ------------------------------------------------------------------------------- MJX vs MuJoCo
def test_mjx_agrees_with_cpu_mujoco_for_the_first_steps(env, venv, rollout):
    """World 0 (its own randomised friction and torso CoM) re-simulated in CPU MuJoCo from the
    same initial state with the same PD targets: positions agree within 2 mm over 0.2 s."""
    _, states = rollout
    m = mujoco.MjModel.from_xml_path(str(__import__("pmx.g1.scene", fromlist=["x"]).scene_path("train")))
    if venv.model_axes is not None:
        m.pair_friction[:] = np.asarray(venv.model.pair_friction[0])
        m.body_ipos[:] = np.asarray(venv.model.body_ipos[0])
    d = mujoco.MjData(m)
    s0 = states[0]
    d.qpos[:] = np.asarray(s0.pipeline_state.qpos[0])
    d.qvel[:] = np.asarray(s0.pipeline_state.qvel[0])
    offset = np.asarray(s0.info["joint_offset"][0])
    default = np.asarray(env.default_joint_pos) + offset
    err = []
    for k in range(1, len(states)):
        frame = int(states[k - 1].info["frame"][0])
        action = np.asarray(_ref_action(env, jnp.asarray(frame)))
        d.ctrl[:] = default + np.asarray(env.action_scale) * action
        for _ in range(env.n_substeps):
            mujoco.mj_step(m, d)
        err.append(np.abs(d.qpos[:3] - np.asarray(states[k].pipeline_state.qpos[0, :3])).max())
        np.testing.assert_allclose(d.qpos[7:], np.asarray(states[k].pipeline_state.qpos[0, 7:]), atol=2e-2)
    assert max(err) < 2e-3, err
