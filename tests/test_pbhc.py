"""PBHC (KungfuBot) as ``--policy pbhc``: the adaptive tracking factor follows the paper's update
rule (checked against a numpy recursion on a hand-made error sequence), stops at its floor, and is
restored exactly from a checkpoint; the CoM stability report finds a known unstable stretch; one
tiny pbhc training iteration runs (the module's only training compile)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from dataclasses import replace
import orbax.checkpoint as ocp
import pytest

from pmx.motion import build, stats
from pmx.rl import adaptive_tracking as adapt
from pmx.rl import curriculum as cur
from pmx.run.checkpoint import Checkpointer, CheckpointError
from pmx.rl import ppo_config
from pmx.rl.ppo_config import PPOConfig
from pmx.rl.train import Trainer, restore, task_params
from pmx.sim import config, rewards
from pmx.g1 import constants as g1
from pmx.g1 import scene as g1_scene


def _numpy_rule(sigma0, errors, alpha, floor):
    """PBHC's rule written out: ema <- (1-a) ema + a x, sigma <- max(floor, min(sigma, ema)), ema_0 = sigma_0."""
    ema, sigma, out = sigma0, sigma0, []
    for x in errors:
        ema = (1 - alpha) * ema + alpha * x
        sigma = max(floor, min(sigma, ema))
        out.append((ema, sigma))
    return out


def _state(sigma0: float, floor_fraction: float):
    cfg = config.pbhc()
    stds = dict(cfg.rewards.stds, motion_body_pos=np.sqrt(sigma0))
    rcfg = dict(weights=cfg.rewards.weights, stds=stds)
    from dataclasses import replace
    return adapt.init(replace(cfg.rewards, **rcfg), replace(cfg.tracking, floor_fraction=floor_fraction),
                      ("motion_body_pos",))


def test_factor_follows_the_papers_update_and_its_closed_form():
    alpha = 0.1
    s0 = float(np.float32(np.sqrt(0.5)) ** 2)
    state = _state(0.5, 0.01)
    assert float(state.sigma["motion_body_pos"]) == pytest.approx(s0) == pytest.approx(float(state.error_ema["motion_body_pos"]))
    # errors first above sigma (the factor must not grow), then falling, in two rollouts of 5 steps
    errors = np.array([0.9, 0.8, 0.6, 0.3, 0.2, 0.1, 0.1, 0.05, 0.05, 0.05])
    for chunk in (errors[:5], errors[5:]):
        state = adapt.update(state, {"motion_body_pos": jnp.asarray(chunk)}, alpha)
    ema, sigma = _numpy_rule(s0, errors, alpha, 0.01 * s0)[-1]
    assert float(state.error_ema["motion_body_pos"]) == pytest.approx(ema, rel=1e-5)
    assert float(state.sigma["motion_body_pos"]) == pytest.approx(sigma, rel=1e-5)
    # closed form of the moving average: ema_T = (1-a)^T s0 + a sum_t (1-a)^(T-1-t) x_t
    t = len(errors)
    closed = (1 - alpha) ** t * s0 + alpha * np.sum((1 - alpha) ** (t - 1 - np.arange(t)) * errors)
    assert float(state.error_ema["motion_body_pos"]) == pytest.approx(closed, rel=1e-5)
    # with a constant error x, sigma converges to x: the paper's sigma* = mean optimal error
    state = adapt.update(state, {"motion_body_pos": jnp.full((400,), 0.05)}, alpha)
    assert float(state.sigma["motion_body_pos"]) == pytest.approx(0.05, rel=1e-4)


def test_factor_never_grows_never_passes_its_floor_and_skips_empty_steps():
    state = _state(0.2, 0.25)
    floor = 0.25 * float(state.sigma["motion_body_pos"])
    seq = []
    for errors in ([0.5, 0.5, 0.5], [0.0] * 50, [1.0, 2.0], [np.nan, np.nan], [0.0] * 20):
        before = state
        state = adapt.update(state, {"motion_body_pos": jnp.asarray(errors, jnp.float32)}, 0.2)
        seq.append(float(state.sigma["motion_body_pos"]))
        if np.all(np.isnan(errors)):   # no valid world in these steps: nothing moves
            assert float(state.error_ema["motion_body_pos"]) == float(before.error_ema["motion_body_pos"])
    assert all(b <= a + 1e-12 for a, b in zip(seq, seq[1:]))           # non-increasing
    assert min(seq) == pytest.approx(floor) and all(s >= floor - 1e-9 for s in seq)
    # the env mean leaves out NaN-reset worlds, and a step with none is NaN
    m = adapt.env_mean(jnp.array([[1.0, 3.0, 100.0], [1.0, 1.0, 1.0]]), jnp.array([[True, True, False], [False] * 3]))
    assert float(m[0]) == 2.0 and np.isnan(float(m[1]))


def test_fixed_factor_variants_keep_their_state_and_rewards():
    for cfg in (config.psp(), config.beyondmimic()):
        assert rewards.adaptive_terms(cfg.rewards, cfg.tracking) == ()
        state = adapt.init(cfg.rewards, cfg.tracking, ())
        assert jax.tree_util.tree_leaves(state) == []   # no new checkpoint leaves for psp / beyondmimic
    with pytest.raises(KeyError, match="not active exponential tracking terms"):
        cfg = config.pbhc()
        from dataclasses import replace
        rewards.adaptive_terms(cfg.rewards, replace(cfg.tracking, terms=("action_rate_l2",)))


# --------------------------------------------------------------------------------- stability


def test_stability_report_of_hand_made_com_and_soles():
    """A 1-m-square support (one foot's 4 points) and a CoM that walks out of it on frames 4-6."""
    t = 10
    square = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float)
    soles = np.zeros((t, 2, 4, 3))
    soles[:, 0] = square
    soles[:, 1] = square + [5.0, 0, 0]
    contact = np.zeros((t, 2), bool)
    contact[:, 0] = True
    com = np.tile([0.5, 0.5, 0.8], (t, 1))
    com[4:7, 0] = [1.2, 1.5, 1.3]          # 0.2, 0.5, 0.3 m outside the right edge
    r = stats.stability_report(com, soles, contact, fps=10.0, tol=0.01)
    assert r["pass_fraction"] == pytest.approx(0.7)
    assert r["worst_stretch"] == {"start_frame": 4, "end_frame": 6, "frames": 3, "duration_s": pytest.approx(0.3)}
    assert r["max_distance_m"] == pytest.approx(0.5) and r["first_frame_passes"] and r["last_frame_passes"]
    # a vertex region: the distance is to the corner, not to an edge line
    assert stats.distance_outside([2.0, 2.0], stats.convex_hull(square[:, :2])) == pytest.approx(np.sqrt(2))
    # both feet in contact: the polygon spans the gap, so the same CoM at x = 1.5 now passes
    contact[:, 1] = True
    assert stats.stability_report(com, soles, contact, fps=10.0)["pass_fraction"] == 1.0


def test_stability_report_of_a_motion_standing_on_one_labelled_foot():
    """The G1 standing still in its default pose, both feet flat: the CoM lies between the feet. Label
    only the left foot in contact on frames 20-34 and the CoM leaves the support polygon exactly there."""
    model = g1_scene.load_model("train")
    q0 = g1_scene.default_qpos(model)
    t = 60
    root_pos = np.tile(q0[:3], (t, 1))
    root_quat = np.tile(q0[3:7], (t, 1))
    joints = np.tile([g1.DEFAULT_JOINT_POS[j] for j in g1.JOINT_NAMES], (t, 1))
    motion = build.motion_from_trajectory(root_pos, root_quat, joints, fps=50.0)
    assert motion.foot_contact.all()
    contact = motion.foot_contact.copy()
    contact[20:35, 1] = False
    s = stats.motion_summary(motion.replace(foot_contact=contact))["com_stability"]
    assert s["worst_stretch"]["start_frame"] == 20 and s["worst_stretch"]["end_frame"] == 34
    assert s["worst_stretch"]["duration_s"] == pytest.approx(15 / 50)
    assert s["pass_fraction"] == pytest.approx(45 / 60) and s["airborne_frames"] == 0


# --------------------------------------------------------------------------------- training


@pytest.fixture(scope="module")
def pbhc_trainer():
    from pmx.motion import default_motion
    from pmx.sim.tracking_env import TrackingEnv
    from dataclasses import replace
    cfg = config.pbhc()
    # episodes of 6 steps: within the test's 8 steps every world has timed out and started again
    cfg = replace(cfg, terminations=replace(cfg.terminations, episode_length_s=6 * cfg.ctrl_dt))
    env = TrackingEnv(default_motion(duration=2.0), cfg)
    # PBHC's PPO (its two optimisers' clips, no normaliser, std 0.8, entropy 0.01), smaller networks
    ppo = replace(ppo_config.for_policy("pbhc"), num_envs=4, unroll_length=4, num_minibatches=2, num_epochs=1,
                  policy_hidden=(16, 16), value_hidden=(16, 16))
    return Trainer(env, ppo, cur.CurriculumConfig(enabled=False))


@pytest.mark.slow
def test_pbhc_iteration_adapts_the_factors_and_resumes_exactly(pbhc_trainer, tmp_path):
    tr = pbhc_trainer
    assert "ref_body_pos_b" in tr.env.critic_terms and tr.obs_sizes["privileged_state"] > tr.obs_sizes["state"]
    ts0 = tr.init()
    ts1, m1 = tr.iteration(ts0)
    ts2, m2 = tr.iteration(ts1)
    names = tr.env.adaptive_terms
    assert set(names) >= {"motion_body_pos", "motion_joint_pos", "motion_feet_pos"}
    for n in names:
        s0, s1 = float(ts0.tracking.sigma[n]), float(ts1.tracking.sigma[n])
        assert s1 <= s0 and task_params(ts1).tracking_sigma[n] is ts1.tracking.sigma[n]   # the env reads the owner
        assert np.isfinite(float(m1[f"tracking/sigma/{n}"])) and float(m1[f"error/{n}"]) >= 0.0
        assert f"reward/{n}" in m1
    assert "reward/feet_contact_mask" in m1
    # the moving average moved from its start (errors of a random policy differ from sigma_0)
    assert any(float(ts1.tracking.error_ema[n]) != float(ts0.tracking.error_ema[n]) for n in names)
    # checkpoint round trip: the factors come back bit for bit and training continues identically
    ck = Checkpointer(tmp_path / "ck")
    ck.save(1, ts1)
    restored, _ = Checkpointer(tmp_path / "ck").restore(ts0)
    for n in names:
        assert np.array_equal(np.asarray(restored.tracking.sigma[n]), np.asarray(ts1.tracking.sigma[n]))
        assert np.array_equal(np.asarray(restored.tracking.error_ema[n]), np.asarray(ts1.tracking.error_ema[n]))
    again, _ = tr.iteration(restored)
    for a, b in zip(jax.tree_util.tree_leaves(again), jax.tree_util.tree_leaves(ts2)):
        assert np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)
    _check_history_and_phase(tr, ts1)
    _check_history_and_phase(tr, ts2, restarted=True)
    # PBHC's control delay: each world's delay in [0, 2]; its queue's newest row is the last action
    info = jax.device_get(ts1.env_state.info)
    assert set(np.unique(info["action_delay"])) <= {0, 1, 2} and info["action_queue"].shape == (4, 2, 29)
    np.testing.assert_array_equal(info["action_queue"][:, 0], info["last_action"])
    # one value head per reward term; the time-outs of these short episodes pay no termination penalty
    assert tr.reward_components == rewards.active_terms(tr.env.cfg.rewards) and "termination" in tr.reward_components
    assert np.asarray(ts1.params.value["params"]["hidden_2"]["bias"]).shape == (len(tr.reward_components),)
    assert float(m2["termination/time_out"]) > 0 and float(m1["termination/motion_far"]) == 0.0
    assert "termination/anchor_height" not in m1 and "termination/gravity" in m1   # PBHC's terminations
    # the length curriculum: nothing ended in the first 4 steps, so nothing moved; by step 8 every world
    # timed out after 6 steps (short episodes: motion_far relaxes, the penalties soften)
    lc0, lc1, lc2 = (ts.length_curriculum.values for ts in (ts0, ts1, ts2))
    assert all(float(lc1[k]) == float(lc0[k]) for k in lc0)
    assert 0 < float(lc2["average_length"]) <= 4 * 6 / 10000.0 * (1 + 1e-5)   # 4 worlds of at most 6 steps
    assert float(lc2["motion_far"]) > float(lc0["motion_far"]) and float(lc2["penalty_scale"]) < float(lc0["penalty_scale"])
    assert task_params(ts2).motion_far is lc2["motion_far"] and float(m2["length_curriculum/motion_far"]) > 1.5
    assert float(m1["reward/termination"]) == 0.0 == float(m2["reward/termination"])
    # a checkpoint of the older layout (the env's TaskParams stored too, the factors as copies at
    # .task.tracking_sigma[name]) resumes into the same state; a copy that is not one is refused
    flat = Checkpointer._flat(ts1)
    old = {k: v for k, v in flat.items() if k != ".bin_failed"}
    old.update({".task.o_ref": flat[".curriculum.o_ref"], ".task.bin_failed": flat[".bin_failed"]})
    old.update({f".task.tracking_sigma['{n}']": flat[f".tracking.sigma['{n}']"] for n in names})
    ck_old = Checkpointer(tmp_path / "old")
    ck_old.manager.save(1, args=ocp.args.StandardSave(old), force=True)
    migrated, _ = restore(Checkpointer(tmp_path / "old"), ts0)
    for a, b in zip(jax.tree_util.tree_leaves(migrated), jax.tree_util.tree_leaves(ts1)):
        assert np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)
    n = names[0]
    ck_old.manager.save(2, args=ocp.args.StandardSave(dict(old, **{f".task.tracking_sigma['{n}']": np.float32(9.0)})),
                        force=True)
    with pytest.raises(CheckpointError, match=rf"old/2: .*\.task\.tracking_sigma\['{n}'\] is not a copy of "
                                              rf"\.tracking\.sigma\['{n}'\]"):
        restore(Checkpointer(tmp_path / "old"), ts0, step=2)


@pytest.mark.slow   # three tiny pbhc runs of the command (one compilation, the others from the XLA cache)
@pytest.mark.long   # (about 170 s on the 2-core box): `make test-long`, not `make test`
@pytest.mark.timeout(2400)   # 200 s on an idle 2-core box; over 900 s when other jobs share it
def test_pbhc_cli_resume_equals_the_uninterrupted_run(tmp_path, capsys):
    """``python -m pmx.train_policy --policy pbhc``: 2 iterations in one go, and 1 then ``--resume`` to
    2, give the same rows (the adaptive factors and their moving averages included) and the same
    policy; a resume under another ``--tracking-alpha`` is refused, naming the entry."""
    import json
    from pmx.train_policy import main
    small = ["--policy", "pbhc", "--num-envs", "4", "--unroll-length", "4", "--num-minibatches", "2", "--num-epochs",
             "1", "--policy-hidden", "16", "16", "--value-hidden", "16", "16", "--checkpoint-every", "1"]
    one, two = tmp_path / "one", tmp_path / "two"
    assert main(small + ["--out", str(one), "--iterations", "2"]) == 0
    assert main(small + ["--out", str(two), "--iterations", "1"]) == 0
    assert main(small + ["--out", str(two), "--iterations", "2", "--resume", "--tracking-alpha", "0.5"]) == 2
    assert "--resume with a different 'adaptive_tracking'" in capsys.readouterr().err
    assert main(small + ["--out", str(two), "--iterations", "2", "--resume"]) == 0

    def rows(run):
        return [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    a, b = rows(one), rows(two)
    assert [r["iteration"] for r in a] == [r["iteration"] for r in b] == [1, 2]
    learnt = [k for k in a[1] if k.startswith(("tracking/", "episode/", "reward/", "ppo/", "error/"))]
    assert any(k.startswith("tracking/error_ema/") for k in learnt)
    for k in learnt:
        assert a[1][k] == b[1][k] or (a[1][k] != a[1][k] and b[1][k] != b[1][k]), k   # equal (or both NaN)
    assert a[1]["tracking/error_ema/motion_body_pos"] != a[0]["tracking/error_ema/motion_body_pos"]
    pa, pb = np.load(one / "policy" / "policy.npz"), np.load(two / "policy" / "policy.npz")
    assert sorted(pa.files) == sorted(pb.files)
    for k in pa.files:
        np.testing.assert_array_equal(pa[k], pb[k], err_msg=k)


def test_pbhc_ppo_defaults_are_pbhcs_and_flags_override_them(capsys):
    """--policy pbhc: PBHC_PPO over rsl_rl's values (--help shows them); a flag still wins; the other
    policies keep PPOConfig's own defaults."""
    from pmx.train_policy import parse_args
    pbhc = ppo_config.for_policy("pbhc")
    assert (pbhc.entropy_cost, pbhc.init_noise_std, pbhc.value_hidden, pbhc.policy_hidden) == (
        0.01, 0.8, (768, 512, 128), (512, 256, 128))
    assert not pbhc.normalize_observations and pbhc.grad_clip == "per_network"
    assert {k for k in PPOConfig.__dataclass_fields__ if getattr(pbhc, k) != getattr(PPOConfig(), k)} == set(
        ppo_config.PBHC_PPO)
    assert parse_args(["--out", "x", "--policy", "pbhc"]).ppo == pbhc
    assert parse_args(["--out", "x", "--policy=pbhc", "--entropy-cost", "0.005"]).ppo == replace(pbhc, entropy_cost=0.005)
    for policy in ("psp", "beyondmimic"):
        assert parse_args(["--out", "x", "--policy", policy]).ppo == PPOConfig() == ppo_config.for_policy(policy)
    with pytest.raises(SystemExit):
        parse_args(["--out", "x", "--policy", "pbhc", "--help"])
    assert "value MLP hidden sizes (default: 768 512 128)" in " ".join(capsys.readouterr().out.split())


def test_pbhc_networks_std_and_no_normaliser():
    """PBHC's critic 768-512-128 (one output per reward head), actor 512-256-128, the action std
    starting at 0.8, and without the normaliser the networks read the observation as it is (the
    normaliser state has no effect)."""
    from brax.training.acme import running_statistics
    from pmx.rl.networks import init_normalizer, make_networks
    ppo = ppo_config.for_policy("pbhc")
    sizes = {"state": 470, "privileged_state": 710}
    nets = make_networks(sizes, 29, ppo, value_heads=14)
    pol = nets.policy_network.init(jax.random.PRNGKey(0))
    val = nets.value_network.init(jax.random.PRNGKey(1))
    kernel = lambda p, i: p["params"][f"hidden_{i}"]["kernel"].shape  # noqa: E731
    assert [kernel(val, i) for i in range(4)] == [(710, 768), (768, 512), (512, 128), (128, 14)]
    assert [pol["params"]["MLP_0"][f"hidden_{i}"]["kernel"].shape[1] for i in range(3)] == [512, 256, 128]
    obs = {"state": jnp.ones((2, 470)) * 3.0, "privileged_state": jnp.ones((2, 710)) * 3.0}
    norm = init_normalizer(sizes)
    moved = running_statistics.update(norm, jax.tree_util.tree_map(lambda x: x * 7.0 + 1.0, obs))
    loc, std = nets.policy_network.apply(norm, pol, obs)
    np.testing.assert_allclose(np.asarray(std), 0.8, rtol=1e-6)
    for net, p in ((nets.policy_network, pol), (nets.value_network, val)):
        a = jax.tree_util.tree_leaves(net.apply(norm, p, obs))
        b = jax.tree_util.tree_leaves(net.apply(moved, p, obs))
        assert all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(a, b))
    with_norm = make_networks(sizes, 29, PPOConfig(policy_hidden=(8,), value_hidden=(8,)))
    p8 = with_norm.value_network.init(jax.random.PRNGKey(1))
    assert not np.array_equal(np.asarray(with_norm.value_network.apply(norm, p8, obs)),
                              np.asarray(with_norm.value_network.apply(moved, p8, obs)))


def test_per_network_clip_is_pbhcs_two_adams():
    """One Adam after clipping the actor's and the critic's gradients each by its own norm equals two
    Adams (clip + Adam on each network) stepped with the same rate, rate changes included; a global
    clip does not (a large critic gradient shrinks the actor's step)."""
    import optax
    from brax.training.agents.ppo.losses import PPONetworkParams
    from pmx.rl.train import make_optimizer
    rng = np.random.default_rng(0)
    params = PPONetworkParams(policy={"w": jnp.asarray(rng.normal(size=(3, 4)), jnp.float32)},
                              value={"w": jnp.asarray(rng.normal(size=(5,)), jnp.float32)})
    grads = [PPONetworkParams(policy={"w": jnp.asarray(0.3 * rng.normal(size=(3, 4)), jnp.float32)},
                              value={"w": jnp.asarray(50.0 * rng.normal(size=(5,)), jnp.float32)}) for _ in range(4)]
    rates = [1e-3, 1.5e-3, 1e-3 / 1.5, 1e-3]
    cfg = ppo_config.for_policy("pbhc")

    def run(opt, p, part=None):
        state = opt.init(p)
        for g, lr in zip(grads, rates):
            state.hyperparams["learning_rate"] = jnp.float32(lr)
            g = g if part is None else getattr(g, part)
            upd, state = opt.update(g, state, p)
            p = optax.apply_updates(p, upd)
        return p

    one = run(make_optimizer(cfg), params)
    two = PPONetworkParams(policy=run(make_optimizer(cfg.__class__(grad_clip="global")), params.policy, "policy"),
                           value=run(make_optimizer(cfg.__class__(grad_clip="global")), params.value, "value"))
    for a, b in zip(jax.tree_util.tree_leaves(one), jax.tree_util.tree_leaves(two)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-7)
    glob = run(make_optimizer(replace(cfg, grad_clip="global")), params)
    assert not np.allclose(np.asarray(glob.policy["w"]), np.asarray(one.policy["w"]), atol=1e-6)
    with pytest.raises(ValueError, match="grad_clip"):
        PPOConfig(grad_clip="adam2")


def test_pbhc_critic_terms_carry_pbhcs_scales():
    """pbhc's critic: its joint-velocity and angular-velocity terms scaled as the actor's (0.05,
    0.25; PBHC's one obs_scales), the rest as they are; without critic_scales nothing is scaled."""
    from pmx.motion import default_motion
    from pmx.sim import commands
    from pmx.sim import observations as O
    m = default_motion(duration=1.0)
    scaled, plain = _env(m), _env(m, replace(config.deterministic(config.pbhc()), critic_scales={}))
    assert scaled.cfg.critic_scales == {"base_ang_vel": 0.25, "joint_vel_rel": 0.05}
    views = [_view_of(commands.frame_at(scaled.ref, t, 0), 0.01 * t) for t in range(2)]
    views = [v.replace(joint_vel=jnp.linspace(-3.0, 3.0, 29), base_ang_vel_b=jnp.array([0.5, -1.0, 2.0]))
             for v in views]
    acts = [np.zeros(29, np.float32)] * 2
    a = np.asarray(_env_obs_sequence(scaled, views, acts)[1]["privileged_state"])
    b = np.asarray(_env_obs_sequence(plain, views, acts)[1]["privileged_state"])
    spans = {n: (s, e) for n, s, e in O.layout(scaled.critic_terms)}
    for name, k in (("joint_vel_rel", 0.05), ("base_ang_vel", 0.25)):
        np.testing.assert_allclose(a[slice(*spans[name])], k * b[slice(*spans[name])], rtol=1e-6)
        assert np.any(b[slice(*spans[name])] != 0)
    rest = np.ones(len(a), bool)
    for name in ("joint_vel_rel", "base_ang_vel"):
        rest[slice(*spans[name])] = False
    np.testing.assert_array_equal(a[rest], b[rest])


def test_pbhc_terminations_gravity_and_motion_far():
    """gravity: ||g_xy|| of the pelvis-frame gravity above 0.75 (a tilt of asin(0.75) ~ 48.6 deg);
    motion_far: any body beyond the threshold from its reference, the curriculum's value when given."""
    from pmx import rotations as R
    from pmx.motion import default_motion
    from pmx.sim import commands, terminations as T
    from pmx.sim.quantities import relative_reference
    env = _env(default_motion(duration=1.0))
    cfg = env.cfg.terminations
    assert cfg.terms == ("gravity", "motion_far") and cfg.gravity_xy == 0.75 and cfg.motion_far == 1.5
    f = commands.frame_at(env.ref, 0, 0)
    view = _view_of(f)

    def falls(v, thr=None):
        rel = relative_reference(v, f, env.idx.anchor)
        return T.compute_falls(v, f, rel, env.idx.anchor, tuple(int(i) for i in env.idx.end_effectors), cfg, thr)

    fell, flags = falls(view)
    assert not bool(fell) and set(flags) == {"termination/gravity", "termination/motion_far"}

    def tilted(deg):
        q = R.quat_mul(R.axis_angle_to_quat(jnp.array([jnp.deg2rad(deg), 0.0, 0.0])),
                       view.body_quat_w[0])
        return view.replace(body_quat_w=view.body_quat_w.at[0].set(q))
    g_xy = lambda v: float(jnp.linalg.norm(R.gravity_in_frame(v.body_quat_w[0])[:2]))  # noqa: E731
    for deg in (45.0, 52.0):
        v = tilted(deg)
        assert bool(falls(v)[1]["termination/gravity"]) == (g_xy(v) > 0.75)
    assert g_xy(tilted(45.0)) < 0.75 < g_xy(tilted(52.0))
    hand = view.replace(body_pos_w=view.body_pos_w.at[-1].add(jnp.array([0.0, 1.0, 0.0])))   # one body 1 m off
    assert not bool(falls(hand)[0]) and bool(falls(hand, jnp.float32(0.7))[1]["termination/motion_far"])
    assert bool(falls(hand, jnp.float32(0.99))[0]) and not bool(falls(hand, jnp.float32(1.01))[0])


def _numpy_length_curriculum(done, length, cfg, far0):
    """HumanoidVerse's rule written out: per step with resets, the running mean then both factors."""
    avg, far, pen = 0.0, far0, cfg.penalty_start
    out = []
    for d, l in zip(done, length):
        n = int(d.sum())
        if n:
            w = n / cfg.average_over
            avg = avg * (1 - w) + float(l[d].mean()) * w
            if avg < cfg.level_down:
                far, pen = far * (1 + cfg.motion_far_degree), pen * (1 - cfg.penalty_degree)
            elif avg > cfg.level_up:
                far, pen = far * (1 - cfg.motion_far_degree), pen * (1 + cfg.penalty_degree)
            far = min(max(far, cfg.motion_far_range[0]), cfg.motion_far_range[1])
            pen = min(max(pen, cfg.penalty_range[0]), cfg.penalty_range[1])
        out.append((avg, far, pen))
    return out


def test_length_curriculum_follows_humanoidverses_rule():
    """Short episodes relax motion_far and soften the penalties, long ones tighten and harden them,
    within their ranges; steps without an ended episode (or only NaN resets) move nothing."""
    from pmx.rl import length_curriculum as LC
    cfg = replace(config.pbhc().length_curriculum, average_over=20.0, motion_far_degree=0.05, penalty_degree=0.1,
                  motion_far_range=(0.3, 1.6))
    tcfg = config.pbhc().terminations
    rng = np.random.default_rng(0)
    t_len, n = 60, 8
    done = rng.uniform(size=(t_len, n)) < 0.3
    done[5] = False                                   # a step without resets
    length = np.where(np.arange(t_len)[:, None] < 30, rng.integers(5, 20, (t_len, n)),
                      rng.integers(200, 400, (t_len, n)))   # short episodes, then long ones
    valid = np.ones((t_len, n), bool)
    valid[7, :] = False                               # NaN resets: left out
    state = LC.init(cfg, tcfg)
    for a, b in ((0, 25), (25, 60)):                  # two rollouts
        state = LC.update(state, jnp.asarray(done[a:b]), jnp.asarray(length[a:b]), jnp.asarray(valid[a:b]), cfg)
    want = _numpy_length_curriculum(done & valid, length, cfg, tcfg.motion_far)[-1]
    got = tuple(float(state.values[k]) for k in LC.KEYS)
    np.testing.assert_allclose(got, want, rtol=1e-5)
    mid = _numpy_length_curriculum(done & valid, length, cfg, tcfg.motion_far)[29]
    assert mid[1] == 1.6 and mid[2] < cfg.penalty_start    # relaxed to the ceiling, penalties softened
    assert want[1] < mid[1] and want[2] > mid[2]            # then tightened and hardened
    assert LC.init(config.beyondmimic().length_curriculum, tcfg).values == {}   # off: no leaves


def test_penalty_curriculum_scales_only_the_penalty_terms():
    """With the env's penalty scale, the penalties (action rate, joint limits, contacts) are
    multiplied by it, the tracking terms and the termination penalty are not."""
    from pmx.motion import default_motion
    from pmx.sim import commands
    from pmx.sim.quantities import relative_reference
    env = _env(default_motion(duration=1.0))
    cfg, dt = env.cfg.rewards, env.cfg.ctrl_dt
    f = commands.frame_at(env.ref, 0, 0)
    view = _view_of(f, push=0.3)

    def terms(scale):
        c = rewards.RewardContext(robot=view, ref=f, rel=relative_reference(view, f, env.idx.anchor),
                                  anchor=env.idx.anchor, tracked=tuple(int(i) for i in env.idx.tracked),
                                  action=jnp.full(29, 0.5), last_action=jnp.zeros(29),
                                  jnt_soft_range=env.jnt_soft_range, o_robot=jnp.asarray(0.5), o_ref=jnp.asarray(0.5),
                                  feet=tuple(int(i) for i in env.idx.feet), foot_contact=jnp.array([True, True]),
                                  tracking_sigma=env.initial_params().tracking_sigma, terminated=jnp.asarray(True),
                                  penalty_scale=scale, penalty_terms=env.cfg.length_curriculum.penalty_terms)
        return rewards.compute_rewards(c, cfg, dt)
    total_1, full = terms(None)
    total_s, scaled = terms(jnp.float32(0.1))
    pen = {f"reward/{k}" for k in env.cfg.length_curriculum.penalty_terms}
    assert float(full["reward/action_rate_l2"]) < 0
    for k in full:
        want = 0.1 * float(full[k]) if k in pen else float(full[k])
        np.testing.assert_allclose(float(scaled[k]), want, rtol=1e-6, err_msg=k)
    np.testing.assert_allclose(float(total_s), sum(float(v) for v in scaled.values()), rtol=1e-5)
    assert float(env.initial_params().penalty_scale) == pytest.approx(0.1) and float(env.initial_params().motion_far) == 1.5


def _tiny_pbhc_bundle(tmp_path, m):
    """A pbhc policy bundle of untrained 8-unit networks for motion ``m`` in ``tmp_path/policy``; its env."""
    from pmx.rl.bundle import save_bundle
    from pmx.rl.networks import init_normalizer, make_networks
    from pmx.train_policy import bundle_metadata
    env = _env(m)
    ppo = PPOConfig(num_envs=4, policy_hidden=(8,), value_hidden=(8,))
    sizes = {"state": 470, "privileged_state": 8}
    nets = make_networks(sizes, 29, ppo)
    meta = dict(bundle_metadata(env, ppo, "pbhc", "default_motion"), reference_clip="motion")
    save_bundle(tmp_path / "policy", nets.policy_network.init(jax.random.PRNGKey(0)), init_normalizer(sizes), meta,
                np.zeros(m.num_frames), np.zeros(m.num_frames))
    return env


def _tiny_pbhc_evaluator(tmp_path, m, **settings):
    from pmx.eval.rollout import CpuEvaluator, EvalSettings
    from pmx.rl.bundle import load_bundle
    env = _tiny_pbhc_bundle(tmp_path, m)
    return CpuEvaluator(load_bundle(tmp_path), m, EvalSettings(**settings)), env


def test_pbhc_onnx_metadata_names_its_470_inputs(tmp_path):
    """PBHC's actor vector (one frame's terms, the history blocks, the phase) is named piece by piece
    in the pmx-format file, with spans that tile the whole input; the graph takes that many inputs."""
    import onnxruntime as ort
    from pmx.motion import default_motion
    from pmx.rl import onnx_export as ox
    env = _tiny_pbhc_bundle(tmp_path, default_motion(duration=1.0))
    path = ox.export_onnx(tmp_path)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    props = sess.get_modelmeta().custom_metadata_map
    names = props["observation_names"].split(",")
    assert names == [n for n, _, _ in env.policy_layout()]
    assert names[:4] == ["actions", "base_ang_vel", "joint_pos_rel", "joint_vel_rel"]
    assert names[-2:] == ["projected_gravity", "motion_phase"] and "history/motion_phase" in names
    spans = [p.split(":") for p in props["observation_layout"].split(",")]
    assert [s[0] for s in spans] == names
    ends = [(int(a), int(b)) for _, a, b in spans]
    assert ends[0][0] == 0 and all(b == a2 for (_, b), (a2, _) in zip(ends, ends[1:])) and ends[-1][1] == 470
    width = {s[0]: int(s[2]) - int(s[1]) for s in spans}
    assert width["history/actions"] == 4 * 29 and width["history/motion_phase"] == 4 and width["motion_phase"] == 1
    assert props["observation_size"] == "470" and props["observation_history"] == "4"
    assert props["observation_history_order"] == "newest first" and props["policy"] == "pbhc"
    assert sess.get_inputs()[0].shape[1] == 470


def test_completion_ratio_is_pbhcs_next_to_sr(tmp_path):
    """SR and MC judge every policy by BeyondMimic's falls; CR is the fraction of the clip run before
    PBHC's terminations (motion_far at its evaluation threshold 0.7) end the trial, which runs on,
    unrecorded, after a BeyondMimic fall until then."""
    from pmx.eval import metrics as M
    from pmx.motion import default_motion
    from pmx.sim import commands
    m = default_motion(duration=1.0)
    ev, env = _tiny_pbhc_evaluator(tmp_path, m, trials=1, obs_noise=False, init_noise=False)
    T = ev.num_frames
    assert ev._sr_falls.terms == config.BEYONDMIMIC_FALLS and ev._pbhc_falls.motion_far_eval == 0.7
    view = _view_of(commands.frame_at(env.ref, 3, 0))
    far = lambda d: view.replace(body_pos_w=view.body_pos_w.at[-1].add(jnp.array([d, 0.0, 0.0])))  # noqa: E731
    v_np = lambda v: jax.tree_util.tree_map(np.asarray, v)  # noqa: E731
    assert ev._falls(v_np(far(0.8)), 3, pbhc=True) and not ev._falls(v_np(far(0.6)), 3, pbhc=True)
    assert not ev._falls(v_np(far(0.8)), 3)   # one hand off: no BeyondMimic fall

    def scripted(bm_at, pbhc_at):
        ev._falls = lambda v, t, pbhc=False: t >= (pbhc_at if pbhc else bm_at)
        robot, fell = ev.run_trial(0)
        return robot["body_pos_w"].shape[0], robot["pbhc_completed"], fell
    assert scripted(5, 9) == (6, 10, True)        # falls at 5, PBHC would end at 9: recorded to 5, CR 10 / T
    assert scripted(7, 3) == (8, 4, True)
    assert scripted(T + 5, T + 5) == (T, T, False)
    robot = {"body_pos_w": np.zeros((6, 3, 3)), "joint_pos": np.zeros((6, 29)), "fps": 50.0, "pbhc_completed": 10}
    ref = {"body_pos_w": np.zeros((T, 3, 3)), "joint_pos": np.zeros((T, 29)), "fps": 50.0}
    t = M.trial_metrics(robot, ref, True, n_reference=T)
    assert t["CR"] == pytest.approx(10 / T) and t["MC"] == pytest.approx(6 / T)
    assert M.aggregate([t, dict(t, CR=1.0)])["CR"] == pytest.approx((10 / T + 1) / 2)


def test_pbhc_randomisation_draws_masses_gains_and_keeps_the_other_draws():
    """PBHC's model draws per world: each link's mass and inertia times one factor in [0.9, 1.1];
    each joint's Kp (gain and the bias's position term) and Kd times their own factors in
    [0.9, 1.1]; the friction and CoM draws are the ones without them (bit for bit)."""
    from pmx.motion import default_motion
    from pmx.sim import randomize
    from pmx.sim.tracking_env import TrackingEnv
    cfg = config.pbhc()
    rc = cfg.randomization
    assert (rc.link_mass_scale, rc.pd_gain_scale, rc.action_delay_steps) == ((0.9, 1.1), (0.9, 1.1), (0, 2))
    assert (rc.push_interval_s, rc.push_lin_vel, rc.torso_com_offset) == ((5.0, 10.0), (0.1, 0.1, 0.0),
                                                                          (0.05, 0.05, 0.01))
    env = TrackingEnv(default_motion(duration=1.0), cfg)
    m0, n = env.mjx_model, 6
    key = jax.random.PRNGKey(3)
    model, axes = randomize.randomize_model(m0, key, n, rc, env._torso_body)
    plain, _ = randomize.randomize_model(m0, key, n, replace(rc, link_mass_scale=None, pd_gain_scale=None),
                                         env._torso_body)
    np.testing.assert_array_equal(np.asarray(model.pair_friction), np.asarray(plain.pair_friction))
    np.testing.assert_array_equal(np.asarray(model.body_ipos), np.asarray(plain.body_ipos))
    mass0, inertia0 = np.asarray(m0.body_mass), np.asarray(m0.body_inertia)
    s = np.asarray(model.body_mass)[:, 1:] / mass0[1:]
    assert s.shape == (n, len(mass0) - 1) and (s >= 0.9).all() and (s <= 1.1).all() and s.std() > 0.02
    np.testing.assert_allclose(np.asarray(model.body_inertia)[:, 1:], inertia0[None, 1:] * s[..., None], rtol=1e-5)
    g0, b0 = np.asarray(m0.actuator_gainprm), np.asarray(m0.actuator_biasprm)
    kp = np.asarray(model.actuator_gainprm)[:, :, 0] / g0[:, 0]
    kd = np.asarray(model.actuator_biasprm)[:, :, 2] / b0[:, 2]
    np.testing.assert_allclose(np.asarray(model.actuator_biasprm)[:, :, 1], b0[None, :, 1] * kp, rtol=1e-6)
    for f in (kp, kd):
        assert (f >= 0.9).all() and (f <= 1.1).all() and f.std() > 0.02
    assert not np.allclose(kp, kd)
    assert axes.body_mass == 0 and axes.actuator_gainprm == 0 and axes.geom_size is None
    beyond, _ = randomize.randomize_model(m0, key, n, config.beyondmimic().randomization, env._torso_body)
    assert np.asarray(beyond.body_mass).shape == mass0.shape   # BeyondMimic's: masses and gains not drawn


def test_control_delay_applies_the_action_of_n_steps_before():
    """delay 0: this step's action; 1, 2: the one or two steps before (zeros before the episode's
    first); each episode draws its delay in [0, 2]."""
    from pmx.sim import randomize
    actions = [jnp.full(3, float(t + 1)) for t in range(5)]
    for delay in (0, 1, 2):
        queue = jnp.zeros((2, 3))
        got = []
        for a in actions:
            applied, queue = randomize.delayed_action(a, queue, jnp.int32(delay))
            got.append(float(applied[0]))
        assert got == [max(t + 1 - delay, 0) if t >= delay else 0.0 for t in range(5)], (delay, got)
    draws = {int(randomize.action_delay(jax.random.PRNGKey(k), config.pbhc().randomization)) for k in range(40)}
    assert draws == {0, 1, 2}


def test_eval_table_lists_pbhc_first_in_each_reference(tmp_path):
    import json
    from pmx.eval import table
    files = []
    for policy, ref, sr in [("psp", "GVHMR", 0.9), ("pbhc", "GVHMR", 0.05), ("beyondmimic", "GVHMR", 0.8),
                            ("beyondmimic", "FRAPPE++", 0.7), ("psp", "FRAPPE++", 0.95)]:
        path = tmp_path / f"{policy}_{ref}.json"
        path.write_text(json.dumps({"policy": policy, "reference": ref,
                                    "motions": {"a.npz": {"summary": dict.fromkeys(table.COLUMNS, sr)}}}))
        files.append(path)
    lines = table.format_table(table.build_rows(files)).splitlines()
    order = [(ln.split()[0], ln.split()[1]) for ln in lines[1:] if ln and not ln.startswith(("-", "("))]
    assert order == [("FRAPPE++", "BeyondMimic"), ("FRAPPE++", "PSP"),
                     ("GVHMR", "PBHC"), ("GVHMR", "BeyondMimic"), ("GVHMR", "PSP")]


def test_pbhc_rewards_on_the_reference_and_with_adapted_factors():
    """On the reference every PBHC tracking term and the contact mask give 1 (total = sum of the
    positive weights x dt); with the trainer's factors the kernel is exp(-x / sigma) for that sigma."""
    from pmx import rotations as R
    from pmx.motion import default_motion
    from pmx.sim import commands
    from pmx.sim.quantities import RobotView, relative_reference
    from pmx.sim.tracking_env import TrackingEnv
    env = TrackingEnv(default_motion(duration=2.0), config.pbhc())
    cfg, dt = env.cfg.rewards, env.cfg.ctrl_dt
    f = commands.frame_at(env.ref, 0, 0)
    assert bool(np.all(np.asarray(f.foot_contact)))
    view = RobotView(body_pos_w=f.body_pos_w, body_quat_w=f.body_quat_w, body_lin_vel_w=f.body_lin_vel_w,
                     body_ang_vel_w=f.body_ang_vel_w, joint_pos=f.joint_pos, joint_vel=f.joint_vel,
                     base_lin_vel_b=R.quat_rotate_inv(f.root_quat_w, f.root_lin_vel_w),
                     base_ang_vel_b=R.quat_rotate_inv(f.root_quat_w, f.root_ang_vel_w),
                     foot_force=jnp.array([160.0, 160.0]), undesired_force=jnp.zeros(()), undesired_count=jnp.zeros(()))

    def ctx(v, sigma):
        return rewards.RewardContext(robot=v, ref=f, rel=relative_reference(v, f, env.idx.anchor), anchor=env.idx.anchor,
                                     tracked=tuple(int(i) for i in env.idx.tracked), action=jnp.zeros(29),
                                     last_action=jnp.zeros(29), jnt_soft_range=env.jnt_soft_range,
                                     o_robot=jnp.asarray(0.5), o_ref=jnp.asarray(0.5),
                                     feet=tuple(int(i) for i in env.idx.feet), foot_contact=jnp.array([True, True]),
                                     tracking_sigma=sigma, terminated=jnp.asarray(False))
    sigma0 = env.initial_params().tracking_sigma
    total, terms = rewards.compute_rewards(ctx(view, sigma0), cfg, dt)
    np.testing.assert_allclose(float(total), sum(w for w in cfg.weights.values() if w > 0) * dt, rtol=1e-5)
    # joints off by 0.2 rad: exp(-0.04 / sigma) with the initial and with a tightened factor
    bent = view.replace(joint_pos=view.joint_pos + 0.2)
    for s in (float(sigma0["motion_joint_pos"]), 0.01):
        _, t = rewards.compute_rewards(ctx(bent, dict(sigma0, motion_joint_pos=jnp.asarray(s))), cfg, dt)
        np.testing.assert_allclose(float(t["reward/motion_joint_pos"]) / dt, np.exp(-0.04 / s), rtol=1e-4)
    # PBHC's termination penalty: -200 (x dt) on a terminating step, nothing otherwise
    assert float(terms["reward/termination"]) == 0.0
    _, t = rewards.compute_rewards(ctx(view, sigma0).replace(terminated=jnp.asarray(True)), cfg, dt)
    np.testing.assert_allclose(float(t["reward/termination"]), -200.0 * dt, rtol=1e-6)
    # one foot's contact lost: the mask reward halves
    _, t = rewards.compute_rewards(ctx(view, sigma0).replace(foot_contact=jnp.array([True, False])), cfg, dt)
    np.testing.assert_allclose(float(t["reward/feet_contact_mask"]) / dt, 0.5 * cfg.weights["feet_contact_mask"], rtol=1e-6)


def test_table_labels_name_the_rows_of_each_run(tmp_path):
    import json
    from pmx.eval import table
    files = []
    for name, sr in [("a", 0.6), ("b", 0.9)]:
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps({"policy": "pbhc", "reference": "mocap",
                                    "motions": {"a.npz": {"summary": dict.fromkeys(table.COLUMNS, sr)}}}))
        files.append(path)
    rows = table.build_rows(files, labels=["PBHC", "PBHC (fixed sigma)"])
    assert [(r["policy"], r["SR"]) for r in rows] == [("PBHC", 0.6), ("PBHC (fixed sigma)", 0.9)]
    with pytest.raises(ValueError, match="1 labels for 2 runs"):
        table.build_rows(files, labels=["PBHC"])


def test_tracking_alpha_flag_sets_the_factor_rate_of_pbhc_only():
    from pmx.train_policy import build, parse_args
    args = parse_args(["--policy", "pbhc", "--tracking-alpha", "0", "--out", "unused", "--num-envs", "4"])
    env = build(args)[2]
    assert env.cfg.tracking.enabled and env.cfg.tracking.alpha == 0.0
    for bad in (["--policy", "psp", "--tracking-alpha", "0"], ["--policy", "pbhc", "--tracking-alpha", "2"]):
        with pytest.raises(SystemExit):
            parse_args(bad + ["--out", "unused"])


# ------------------------------------------------------------------ PBHC's actor observation

REFERENCE_TERMS = {"command", "motion_anchor_pos_b", "motion_anchor_ori_b", "ref_body_pos_b", "body_pos_b",
                   "body_ori_b", "pressure_reference", "base_lin_vel"}


def _check_history_and_phase(tr, ts, restarted=False):
    """Per world of a training state: the history's row 0 is the frame of the current observation,
    its other rows are the observation's history (shifted by one), a world holds only the frames of
    its own episode (zeros before: the history restarts at its reset), and the phase is t / T."""
    from pmx.sim import observations as O
    cfg = tr.env.proprio
    obs = np.asarray(ts.env_state.obs["state"])
    hist = np.asarray(ts.env_state.info["obs_history"])
    steps, frames = np.asarray(ts.env_state.info["step"]), np.asarray(ts.env_state.info["frame"])
    order = O.proprio_order(cfg)
    d, h = O.frame_size(cfg), cfg.history
    t_len = int(tr.env.clip_frames[0])
    assert (steps < 6).all() and (not restarted or (steps < 4).all())   # episodes of 6 steps: after 8, all restarted
    for w in range(obs.shape[0]):
        full = np.empty(d * (h + 1), np.float32)
        full[order] = obs[w]                            # undo PBHC's order: [frame, history rows]
        frame, seen = full[:d], full[d:].reshape(h, d)
        np.testing.assert_array_equal(hist[w, 0], frame)
        np.testing.assert_array_equal(hist[w, 1:], seen[:-1])
        filled = min(int(steps[w]) + 1, h)
        assert np.all(np.any(hist[w, :filled] != 0, axis=-1)) and np.all(hist[w, filled:] == 0)
        phase = obs[w][dict((n, (a, b)) for n, a, b in O.proprio_layout(cfg))["motion_phase"][0]]
        assert phase == pytest.approx(frames[w] / (t_len - 1), rel=1e-6)


def test_proprio_order_and_history_shift_on_numbered_frames():
    """Frames whose entries are their own (step, index): the actor vector holds PBHC's sorted terms with
    the history block between dof_vel and projected_gravity, each term's frames newest first."""
    from pmx.sim import observations as O
    cfg = config.pbhc().actor
    d, h = O.frame_size(cfg), cfg.history
    assert d == 29 * 3 + 3 + 3 + 1 and O.proprio_size(cfg) == (h + 1) * d == 470
    assert not REFERENCE_TERMS & set(cfg.terms)
    hist = np.zeros((h, d), np.float32)
    frames = [np.arange(d, dtype=np.float32) + 1000.0 * (k + 1) for k in range(6)]
    for k, f in enumerate(frames):
        obs = O.proprio_obs(f, hist, cfg)
        spans = {n: (a, b) for n, a, b in O.proprio_layout(cfg)}
        assert [n for n, _, _ in O.proprio_layout(cfg)] == [
            "actions", "base_ang_vel", "joint_pos_rel", "joint_vel_rel", "history/actions", "history/base_ang_vel",
            "history/joint_pos_rel", "history/joint_vel_rel", "history/projected_gravity", "history/motion_phase",
            "projected_gravity", "motion_phase"]
        a, b = spans["history/actions"]
        past = obs[a:b].reshape(h, 29)   # newest first
        for j in range(h):
            want = frames[k - 1 - j][:29] if k - 1 - j >= 0 else np.zeros(29)
            np.testing.assert_array_equal(past[j], want)
        np.testing.assert_array_equal(obs[slice(*spans["motion_phase"])], f[-1:])
        hist = O.push_history(hist, f)
    # per world under vmap: one world's reset (zeros) does not touch the other's history
    import jax.numpy as jnp
    hs = jnp.stack([jnp.asarray(hist), jnp.asarray(hist)])
    fs = jnp.stack([jnp.asarray(frames[0]), jnp.asarray(frames[1])])
    pushed = jax.vmap(O.push_history)(hs, fs)
    np.testing.assert_array_equal(np.asarray(pushed[0, 1:]), hist[:-1])
    assert O.motion_phase(0, 11) == 0.0 and O.motion_phase(10, 11) == 1.0 and O.motion_phase(5, 11) == 0.5


def _env(motion, cfg=None):
    from pmx.sim.tracking_env import TrackingEnv
    return TrackingEnv(motion, cfg or config.deterministic(config.pbhc()))


def _view_of(frame, push=0.0):
    """The robot exactly at reference ``frame`` (plus ``push`` on its joints)."""
    from pmx import rotations as R
    from pmx.sim.quantities import RobotView
    return RobotView(body_pos_w=frame.body_pos_w, body_quat_w=frame.body_quat_w, body_lin_vel_w=frame.body_lin_vel_w,
                     body_ang_vel_w=frame.body_ang_vel_w, joint_pos=frame.joint_pos + push, joint_vel=frame.joint_vel,
                     base_lin_vel_b=R.quat_rotate_inv(frame.root_quat_w, frame.root_lin_vel_w),
                     base_ang_vel_b=R.quat_rotate_inv(frame.root_quat_w, frame.root_ang_vel_w),
                     foot_force=jnp.array([160.0, 160.0]), undesired_force=jnp.zeros(()),
                     undesired_count=jnp.zeros(()))


def _env_obs_sequence(env, views, actions):
    hist = jnp.zeros(env.history_shape, jnp.float32)
    last = jnp.zeros(29)
    out = []
    for t, (v, a) in enumerate(zip(views, actions)):
        obs, hist = env._obs(v, jnp.int32(0), jnp.int32(t), env.default_joint_pos, last, jnp.zeros(()),
                             jnp.zeros(()), jax.random.PRNGKey(t), hist)
        out.append(obs)
        last = jnp.asarray(a)
    return out


def test_pbhc_actor_sees_no_reference_target():
    """Two references of the same length, the same robot states: the actor's observations agree
    exactly (it sees none of the reference), the critic's differ (it sees the reference)."""
    from pmx.motion import default_motion
    from pmx.sim import commands
    m = default_motion(duration=1.0)
    other = m.replace(joint_pos=m.joint_pos + 0.3, body_pos_w=m.body_pos_w + np.array([0.5, 0.0, 0.0]))
    env_a, env_b = _env(m), _env(other)
    assert env_a.policy_terms == env_b.policy_terms and not REFERENCE_TERMS & set(env_a.policy_terms)
    views = [_view_of(commands.frame_at(env_a.ref, t, 0), 0.01 * t) for t in range(3)]
    actions = [np.full(29, 0.1 * t, np.float32) for t in range(3)]
    for a, b in zip(_env_obs_sequence(env_a, views, actions), _env_obs_sequence(env_b, views, actions)):
        np.testing.assert_array_equal(np.asarray(a["state"]), np.asarray(b["state"]))
        assert not np.allclose(np.asarray(a["privileged_state"]), np.asarray(b["privileged_state"]))


def test_cpu_evaluation_builds_the_envs_pbhc_observation(tmp_path):
    """A tiny pbhc bundle: CPU evaluation's observation of the same robot states, actions and steps
    is the env's (history included), and a trial runs in CPU MuJoCo: from the reference's first
    frame (no reset noise) to the clip's end (no stop at falls), the policy fed at every step, each
    observation carrying the frames before it (zeros at the start, then the last steps' frames)."""
    from pmx.eval.rollout import CpuEvaluator, EvalSettings
    from pmx.motion import default_motion
    from pmx.rl.bundle import load_bundle, save_bundle
    from pmx.rl.networks import init_normalizer, make_networks
    from pmx.sim import commands
    from pmx.train_policy import bundle_metadata
    m = default_motion(duration=1.0)
    env = _env(m)
    ppo = PPOConfig(num_envs=4, policy_hidden=(8,), value_hidden=(8,))
    sizes = {"state": 470, "privileged_state": 8}
    nets = make_networks(sizes, 29, ppo)
    meta = dict(bundle_metadata(env, ppo, "pbhc", "default_motion"), reference_clip="motion")
    assert meta["observation_history"] == 4 and meta["observation_layout"][-1][2] == 470
    save_bundle(tmp_path / "policy", nets.policy_network.init(jax.random.PRNGKey(0)), init_normalizer(sizes), meta,
                np.zeros(m.num_frames), np.zeros(m.num_frames))
    bundle = load_bundle(tmp_path)
    ev = CpuEvaluator(bundle, m, EvalSettings(trials=1, obs_noise=False, init_noise=False))
    assert ev.proprio is not None and ev.obs_dim == 470
    views = [_view_of(commands.frame_at(env.ref, t, 0), 0.01 * t) for t in range(6)]
    actions = [np.linspace(-0.2, 0.2, 29).astype(np.float32) * t for t in range(6)]
    want = _env_obs_sequence(env, views, actions)
    ev.reset_history()
    last = np.zeros(29, np.float32)
    for t, (v, a) in enumerate(zip(views, actions)):
        v_np = jax.tree_util.tree_map(np.asarray, v)
        got = ev._obs(v_np, t, last, np.zeros(observations_frame(env), np.float32))
        np.testing.assert_allclose(got, np.asarray(want[t]["state"]), rtol=1e-6, atol=1e-6)
        last = a
    from pmx.sim import observations as O
    ev = CpuEvaluator(bundle, m, EvalSettings(trials=1, obs_noise=False, init_noise=False, stop_on_fall=False))
    seen, act = [], ev.bundle.act
    ev.bundle.act = lambda obs: (seen.append(np.asarray(obs).copy()), act(obs))[1]
    robot, fell = ev.run_trial(0)
    assert robot["qpos"].shape[0] == m.num_frames and np.isfinite(robot["qpos"]).all()
    np.testing.assert_allclose(robot["qpos"][0], ev.reference_qpos()[0], atol=1e-6)
    assert len(seen) == m.num_frames - 1 and np.abs(robot["qpos"][-1] - robot["qpos"][0]).max() > 1e-3
    d, h = O.frame_size(ev.proprio), ev.proprio.history
    order = O.proprio_order(ev.proprio)
    frames, history = [], []
    for obs in seen:                      # the actor vector back to (frame, history) by PBHC's layout
        x = np.zeros(order.size, np.float32)
        x[order] = obs
        frames.append(x[:d])
        history.append(x[d:].reshape(h, d))
    assert not history[0].any() and frames[0].any()
    for t in range(1, len(seen)):
        for k in range(h):                # row k of step t's history: the frame of step t - 1 - k
            np.testing.assert_array_equal(history[t][k], frames[t - 1 - k] if t - 1 - k >= 0 else 0.0)


def observations_frame(env):
    from pmx.sim import observations as O
    return O.frame_size(env.proprio)


# ------------------------------------------------------------------ reward vectorisation

def _numpy_gae(r, v, boot, trunc, term, lam, gamma):
    """Brax's compute_gae written out per component (its lambda-return targets vs and its one-step
    advantage; a truncated step contributes nothing). rsl_rl's GAE: tests/test_advantages.py."""
    t_len = r.shape[0]
    adv = np.zeros_like(r)
    acc = np.zeros_like(boot)
    for t in reversed(range(t_len)):
        v_next = boot if t == t_len - 1 else v[t + 1]
        mask = (1 - trunc[t])[..., None]
        not_term = (1 - term[t])[..., None]
        delta = (r[t] + gamma * not_term * v_next - v[t]) * mask
        acc = delta + gamma * not_term * mask * lam * acc
        adv[t] = acc
    return adv + v, adv


def test_per_component_gae_matches_a_hand_computation():
    from pmx.rl import losses
    rng = np.random.default_rng(0)
    t_len, b, k = 6, 3, 2
    r = rng.normal(size=(t_len, b, k)).astype(np.float32)
    v = rng.normal(size=(t_len, b, k)).astype(np.float32)
    boot = rng.normal(size=(b, k)).astype(np.float32)
    term = np.zeros((t_len, b), np.float32)
    trunc = np.zeros((t_len, b), np.float32)
    term[2, 0] = 1.0      # world 0 falls at step 2
    trunc[4, 1] = 1.0     # world 1 times out at step 4
    vs, adv = losses.compute_vector_gae(jnp.asarray(trunc), jnp.asarray(term), jnp.asarray(r), jnp.asarray(v),
                                        jnp.asarray(boot), 0.95, 0.99)
    want_vs, want_adv = _numpy_gae(r, v, boot, trunc, term, 0.95, 0.99)
    np.testing.assert_allclose(np.asarray(vs), want_vs, rtol=1e-5, atol=1e-5)
    # Brax's advantage is the one-step form r + gamma vs' - v, equal to the recursion's where nothing truncates
    a = np.asarray(adv)
    vs_next = np.concatenate([want_vs[1:], boot[None]], 0)
    np.testing.assert_allclose(a, (r + 0.99 * (1 - term)[..., None] * vs_next - v) * (1 - trunc)[..., None],
                               rtol=1e-5, atol=1e-5)
    # a world's fall cuts the return of every component there: step 2's target is its reward alone
    np.testing.assert_allclose(np.asarray(vs)[2, 0], r[2, 0], rtol=1e-6)


def _transition(rng, b, t_len, obs_sizes, k):
    from brax.training.types import Transition
    f = lambda *s: jnp.asarray(rng.normal(size=s).astype(np.float32))  # noqa: E731
    obs = {n: f(b, t_len, d) for n, d in obs_sizes.items()}
    nxt = {n: f(b, t_len, d) for n, d in obs_sizes.items()}
    disc = np.ones((b, t_len), np.float32)
    disc[0, 2] = 0.0
    trunc = np.zeros((b, t_len), np.float32)
    trunc[1, 3] = 1.0
    disc[1, 3] = 0.0
    reward = f(b, t_len, k) if k else f(b, t_len)
    extras = {"state_extras": {"truncation": jnp.asarray(trunc)},
              "policy_extras": {"raw_action": f(b, t_len, 3), "log_prob": f(b, t_len) * 0.1,
                                "value": f(b, t_len, k) if k else f(b, t_len)}}
    return Transition(observation=obs, action=f(b, t_len, 3), reward=reward, discount=jnp.asarray(disc),
                      next_observation=nxt, extras=extras)


def test_vector_loss_with_one_component_is_braxs_loss_and_sums_advantages():
    """K = 1: the vectorised loss is Brax's compute_ppo_loss to float precision (same parameters). K = 2
    with the reward split in two: the policy loss is the one of the summed advantage."""
    from brax.training.agents.ppo import losses as brax_losses
    from pmx.rl import losses
    from pmx.rl.networks import init_normalizer, make_networks
    sizes = {"state": 5, "privileged_state": 7}
    ppo = PPOConfig(num_envs=4, policy_hidden=(8,), value_hidden=(8,))
    scalar, vec = make_networks(sizes, 3, ppo), make_networks(sizes, 3, ppo, value_heads=1)
    params = brax_losses.PPONetworkParams(policy=scalar.policy_network.init(jax.random.PRNGKey(1)),
                                          value=scalar.value_network.init(jax.random.PRNGKey(2)))
    norm = init_normalizer(sizes)
    kw = dict(entropy_cost=0.005, discounting=0.99, reward_scaling=1.0, gae_lambda=0.95, clipping_epsilon=0.2,
              normalize_advantage=True, vf_coefficient=1.0, clipping_epsilon_value=0.2)
    data = _transition(np.random.default_rng(3), 4, 5, sizes, 0)
    logits = scalar.policy_network.apply(norm, params.policy, data.observation)   # what the rollout records
    data = data._replace(extras=dict(data.extras, policy_extras=dict(data.extras["policy_extras"],
                                                                     distribution_params=logits)))
    key = jax.random.PRNGKey(4)
    want, wm = brax_losses.compute_ppo_loss(params, norm, data, key, scalar, **kw)
    one = data._replace(reward=data.reward[..., None], extras=dict(data.extras, policy_extras=dict(
        data.extras["policy_extras"], value=data.extras["policy_extras"]["value"][..., None])))
    got, gm = losses.compute_vec_ppo_loss(params, norm, one, key, vec, **kw)
    for name in ("policy_loss", "v_loss", "entropy_loss"):
        np.testing.assert_allclose(float(gm[name]), float(wm[name]), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(float(got), float(want), rtol=1e-5, atol=1e-7)
    # closed form of the value loss: 0.5 * vf * mean(max((vs - V)^2, (vs - V_clip)^2)), summed over heads
    two_net = make_networks(sizes, 3, ppo, value_heads=2)
    p2 = params.replace(value=two_net.value_network.init(jax.random.PRNGKey(5)))
    split = np.random.default_rng(6).uniform(size=np.shape(data.reward)).astype(np.float32)
    two = data._replace(reward=jnp.stack([data.reward * split, data.reward * (1 - split)], -1),
                        extras=dict(data.extras, policy_extras=dict(
                            data.extras["policy_extras"], value=jnp.zeros(np.shape(data.reward) + (2,)))))
    _, m2 = losses.compute_vec_ppo_loss(p2, norm, two, key, two_net, **dict(kw, clipping_epsilon_value=None))
    sw = jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 0, 1), two)
    base = two_net.value_network.apply(norm, p2.value, sw.observation)
    boot = two_net.value_network.apply(norm, p2.value, jax.tree_util.tree_map(lambda x: x[-1], sw.next_observation))
    trunc = sw.extras["state_extras"]["truncation"]
    vs, _ = losses.compute_vector_gae(trunc, (1 - sw.discount) * (1 - trunc), sw.reward, base, boot, 0.95, 0.99)
    np.testing.assert_allclose(float(m2["v_loss"]), 0.5 * float(jnp.mean(jnp.sum((vs - base) ** 2, -1))), rtol=1e-5)
    # the policy loss is the one of the summed advantage. Brax's advantage, (r + gamma vs' - V) on the
    # steps that are not truncated, is linear in the rewards and values, so the two terms' advantages
    # summed are the advantage of the summed reward against the summed value: computed here in numpy
    # (``_numpy_gae``'s targets), then PPO's clipped surrogate on it, normalised per minibatch or not
    r, v, b = (np.asarray(x).sum(-1)[..., None] for x in (sw.reward, base, boot))
    term, mask = np.asarray((1 - sw.discount) * (1 - trunc)), 1 - np.asarray(trunc)
    vs_sum, _ = _numpy_gae(r, v, b, np.asarray(trunc), term, 0.95, 0.99)
    vs_next = np.concatenate([vs_sum[1:], b[None]], 0)
    adv = ((r + 0.99 * (1 - term)[..., None] * vs_next - v) * mask[..., None])[..., 0]
    dist = two_net.parametric_action_distribution
    logits = two_net.policy_network.apply(norm, p2.policy, sw.observation)
    rho = np.exp(np.asarray(dist.log_prob(logits, sw.extras["policy_extras"]["raw_action"]))
                 - np.asarray(sw.extras["policy_extras"]["log_prob"]))
    for normalise in (True, False):
        a = (adv - adv.mean()) / (adv.std() + 1e-8) if normalise else adv
        want = -np.mean(np.minimum(rho * a, np.clip(rho, 0.8, 1.2) * a))
        _, m = losses.compute_vec_ppo_loss(p2, norm, two, key, two_net, **dict(
            kw, clipping_epsilon_value=None, normalize_advantage=normalise))
        np.testing.assert_allclose(float(m["policy_loss"]), want, rtol=1e-4, atol=1e-6)
    assert np.abs(rho - 1).max() > 0.2   # the clip is exercised
