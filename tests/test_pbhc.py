"""PBHC (KungfuBot) as ``--policy pbhc``: the adaptive tracking factor follows the paper's update
rule (checked against a numpy recursion on a hand-made error sequence), stops at its floor, and is
restored exactly from a checkpoint; the CoM stability report finds a known unstable stretch; one
tiny pbhc training iteration runs (the module's only training compile)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
import pytest

from pmx.motion import build, stats
from pmx.rl import adaptive_tracking as adapt
from pmx.rl import curriculum as cur
from pmx.run.checkpoint import Checkpointer, CheckpointError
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
    env = TrackingEnv(default_motion(duration=2.0), config.pbhc())
    ppo = PPOConfig(num_envs=4, unroll_length=4, num_minibatches=2, num_epochs=1,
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
                                     tracking_sigma=sigma)
    sigma0 = env.initial_params().tracking_sigma
    total, terms = rewards.compute_rewards(ctx(view, sigma0), cfg, dt)
    np.testing.assert_allclose(float(total), sum(w for w in cfg.weights.values() if w > 0) * dt, rtol=1e-5)
    # joints off by 0.2 rad: exp(-0.04 / sigma) with the initial and with a tightened factor
    bent = view.replace(joint_pos=view.joint_pos + 0.2)
    for s in (float(sigma0["motion_joint_pos"]), 0.01):
        _, t = rewards.compute_rewards(ctx(bent, dict(sigma0, motion_joint_pos=jnp.asarray(s))), cfg, dt)
        np.testing.assert_allclose(float(t["reward/motion_joint_pos"]) / dt, np.exp(-0.04 / s), rtol=1e-4)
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
