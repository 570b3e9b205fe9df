"""The PPO update's advantage estimators and rsl_rl's loss pieces (``pmx.rl.advantages``,
``pmx.rl.losses``), each against a recursion or formula written out here in plain numpy: rsl_rl's
GAE with a time-out and a fall inside the rollout (one and several reward heads), the normalisation
over the whole batch, Brax's estimator (``advantage="brax"``) as Brax computes it, rsl_rl's loss
and the KL-adaptive learning rate over a hand-made KL sequence. No MJX program is compiled."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.agents.ppo import losses as brax_losses

from pmx.rl import advantages, losses
from pmx.rl.ppo_config import PPOConfig

GAMMA, LAM = 0.99, 0.95


def _rollout(k=None, seed=0, t_len=7, b=3):
    """Rewards and values [T, B(, K)], a bootstrap [B(, K)]; world 0 falls at step 2, world 1 times
    out at step 4 (both ends are dones, the time-out also a time-out), world 2 runs through."""
    rng = np.random.default_rng(seed)
    shape = (t_len, b) if k is None else (t_len, b, k)
    r = rng.normal(size=shape).astype(np.float32)
    v = rng.normal(size=shape).astype(np.float32)
    boot = rng.normal(size=shape[1:]).astype(np.float32)
    dones = np.zeros((t_len, b), np.float32)
    time_outs = np.zeros((t_len, b), np.float32)
    dones[2, 0] = 1.0
    dones[4, 1] = time_outs[4, 1] = 1.0
    return r, v, boot, dones, time_outs


def _numpy_rsl_rl(r, v, boot, dones, time_outs, gamma, lam):
    """rsl_rl's storage and compute_returns written out, step by step: the time-out bootstrap is added
    to the stored reward, then delta and A backwards with next_is_not_terminal = 1 - done."""
    r = r.astype(np.float64).copy()
    v = v.astype(np.float64)
    extra = (lambda x: x[..., None]) if v.ndim == 3 else (lambda x: x)
    r += gamma * v * extra(time_outs)
    t_len = r.shape[0]
    adv = np.zeros_like(r)
    a = np.zeros_like(r[0])
    for t in reversed(range(t_len)):
        next_v = boot if t == t_len - 1 else v[t + 1]
        not_term = extra(1.0 - dones[t])
        delta = r[t] + not_term * gamma * next_v - v[t]
        a = delta + not_term * gamma * lam * a
        adv[t] = a
    return adv + v, adv


@pytest.mark.parametrize("k", [None, 3])
def test_gae_is_rsl_rls_recursion_with_a_time_out_and_a_fall(k):
    r, v, boot, dones, time_outs = _rollout(k)
    returns, adv = advantages.gae(r, v, dones, time_outs, boot, GAMMA, LAM)
    want_ret, want_adv = _numpy_rsl_rl(r, v, boot, dones, time_outs, GAMMA, LAM)
    np.testing.assert_allclose(np.asarray(adv), want_adv, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(returns), want_ret, rtol=1e-5, atol=1e-5)
    # the rules themselves, on single entries: the fall's target is its reward (no bootstrap) ...
    np.testing.assert_allclose(np.asarray(returns)[2, 0], r[2, 0], rtol=1e-6)
    # ... the time-out's is its reward plus gamma V(s_t), the value it started from
    np.testing.assert_allclose(np.asarray(returns)[4, 1], r[4, 1] + GAMMA * v[4, 1], rtol=1e-5)
    # lambda is in the advantage's own recursion: A_t - lam gamma A_{t+1} = delta_t where nothing ended
    a = np.asarray(adv)
    delta_5 = r[5, 2] + GAMMA * v[6, 2] - v[5, 2]
    np.testing.assert_allclose(a[5, 2] - GAMMA * LAM * a[6, 2], delta_5, rtol=1e-5, atol=1e-6)


def test_normalisation_is_over_the_whole_batch_with_torchs_std():
    r, v, boot, dones, time_outs = _rollout(seed=1, t_len=8, b=4)
    _, adv = advantages.gae(r, v, dones, time_outs, boot, GAMMA, LAM)
    a = np.asarray(adv, np.float64)
    got = np.asarray(advantages.normalize(adv))
    np.testing.assert_allclose(got, (a - a.mean()) / (a.std(ddof=1) + 1e-8), rtol=1e-5, atol=1e-6)
    assert abs(got.mean()) < 1e-6 and got.std(ddof=1) == pytest.approx(1.0, rel=1e-5)
    # once over the batch, not per minibatch: a minibatch's slice is not itself standardised
    assert abs(got[:, :2].mean()) > 1e-3


def _numpy_brax(r, v, boot, trunc, term, gamma, lam):
    """Brax's compute_gae written out: deltas masked on truncated steps, the lambda-return vs by the
    recursion, then the advantage r + gamma vs_{t+1} - V (no lambda in it)."""
    t_len = r.shape[0]
    vs = np.zeros_like(r, np.float64)
    acc = np.zeros_like(boot, np.float64)
    nxt = np.concatenate([v[1:], boot[None]], 0)
    for t in reversed(range(t_len)):
        delta = (r[t] + gamma * (1 - term[t]) * nxt[t] - v[t]) * (1 - trunc[t])
        acc = delta + gamma * (1 - term[t]) * (1 - trunc[t]) * lam * acc
        vs[t] = acc + v[t]
    vs_next = np.concatenate([vs[1:], boot[None]], 0)
    return vs, (r + gamma * (1 - term) * vs_next - v) * (1 - trunc)


def test_brax_option_is_braxs_compute_gae_and_differs_from_gae():
    r, v, boot, dones, time_outs = _rollout(seed=2)
    term = dones * (1 - time_outs)
    vs, adv = brax_losses.compute_gae(jnp.asarray(time_outs), jnp.asarray(term), jnp.asarray(r), jnp.asarray(v),
                                      jnp.asarray(boot), LAM, GAMMA)
    want_vs, want_adv = _numpy_brax(r, v, boot, time_outs, term, GAMMA, LAM)
    np.testing.assert_allclose(np.asarray(vs), want_vs, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(adv), want_adv, rtol=1e-5, atol=1e-5)
    # the vector loss's per-head estimator is the same function per head
    vr = np.stack([r, 2 * r], -1)
    vv = np.stack([v, -v], -1)
    vb = np.stack([boot, 0.5 * boot], -1)
    vvs, vadv = losses.compute_vector_gae(jnp.asarray(time_outs), jnp.asarray(term), jnp.asarray(vr),
                                          jnp.asarray(vv), jnp.asarray(vb), LAM, GAMMA)
    for h in range(2):
        ws, wa = _numpy_brax(vr[..., h], vv[..., h], vb[..., h], time_outs, term, GAMMA, LAM)
        np.testing.assert_allclose(np.asarray(vvs)[..., h], ws, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(np.asarray(vadv)[..., h], wa, rtol=1e-5, atol=1e-5)
    # Brax's time-out: the step is masked (advantage 0, target V(s_t)), where rsl_rl bootstraps it
    assert float(adv[4, 1]) == 0.0 and float(vs[4, 1]) == pytest.approx(float(v[4, 1]))
    g_ret, g_adv = advantages.gae(r, v, dones, time_outs, boot, GAMMA, LAM)
    assert not np.allclose(np.asarray(g_adv), np.asarray(adv), atol=1e-3)   # lambda < 1: other advantages
    # with lambda = 1 and no time-out both are the discounted return minus V
    no_to = np.zeros_like(time_outs)
    d1 = dones * (1 - time_outs)
    _, a_brax = brax_losses.compute_gae(jnp.asarray(no_to), jnp.asarray(d1), jnp.asarray(r), jnp.asarray(v),
                                        jnp.asarray(boot), 1.0, GAMMA)
    _, a_gae = advantages.gae(r, v, d1, no_to, boot, GAMMA, 1.0)
    np.testing.assert_allclose(np.asarray(a_brax), np.asarray(a_gae), rtol=1e-4, atol=1e-5)


# ------------------------------------------------------------------------- rsl_rl's loss and KL rule

def _samples(nets, params, norm, rng, b=16, k=None):
    from pmx.rl.losses import Samples
    f = lambda *s: jnp.asarray(rng.normal(size=s).astype(np.float32))  # noqa: E731
    obs = {"state": f(b, 5), "privileged_state": f(b, 7)}
    loc, scale = nets.policy_network.apply(norm, params.policy, obs)
    loc = loc + 0.1 * f(b, 3)            # the policy at acting time was a little different
    scale = scale * (1.0 + 0.05 * jnp.abs(f(b, 3)))
    raw = loc + scale * f(b, 3)
    dist = nets.parametric_action_distribution
    log_prob = dist.log_prob((loc, scale), raw)
    shape = (b,) if k is None else (b, k)
    return Samples(observation=obs, raw_action=raw, log_prob=log_prob, loc=loc, scale=scale, value=f(*shape),
                   returns=f(*shape), advantage=f(b))


def _nets(k=None):
    from pmx.rl.networks import init_normalizer, make_networks
    sizes = {"state": 5, "privileged_state": 7}
    ppo = PPOConfig(num_envs=4, num_minibatches=1, policy_hidden=(8,), value_hidden=(8,), init_noise_std=0.7)
    nets = make_networks(sizes, 3, ppo, value_heads=k or 0)
    params = brax_losses.PPONetworkParams(policy=nets.policy_network.init(jax.random.PRNGKey(1)),
                                          value=nets.value_network.init(jax.random.PRNGKey(2)))
    return nets, params, init_normalizer(sizes)


@pytest.mark.parametrize("k", [None, 2])
def test_rsl_rl_loss_is_its_formula(k):
    """Surrogate, value loss (clipped, summed over the heads, no 1/2), entropy and rsl_rl's Gaussian
    KL(old || new), from the networks' outputs by hand."""
    nets, params, norm = _nets(k)
    s = _samples(nets, params, norm, np.random.default_rng(0), k=k)
    loss, m = losses.compute_rsl_rl_loss(params, norm, s, jax.random.PRNGKey(0), nets, entropy_cost=0.01,
                                         clipping_epsilon=0.2, vf_coefficient=1.0, clipping_epsilon_value=0.2)
    loc, scale = (np.asarray(x, np.float64) for x in nets.policy_network.apply(norm, params.policy, s.observation))
    value = np.asarray(nets.value_network.apply(norm, params.value, s.observation), np.float64)
    raw = np.asarray(s.raw_action, np.float64)
    logp = np.sum(-0.5 * ((raw - loc) / scale) ** 2 - np.log(scale) - 0.5 * np.log(2 * np.pi), -1)
    ratio = np.exp(logp - np.asarray(s.log_prob))
    adv = np.asarray(s.advantage)
    surrogate = np.mean(np.maximum(-adv * ratio, -adv * np.clip(ratio, 0.8, 1.2)))
    old_v, ret = np.asarray(s.value), np.asarray(s.returns)
    clipped = old_v + np.clip(value - old_v, -0.2, 0.2)
    v_err = np.maximum((value - ret) ** 2, (clipped - ret) ** 2)
    v_loss = np.mean(v_err if k is None else v_err.sum(-1))
    entropy = np.mean(np.sum(0.5 + 0.5 * np.log(2 * np.pi) + np.log(scale), -1))
    o_loc, o_scale = np.asarray(s.loc), np.asarray(s.scale)
    kl = np.mean(np.sum(np.log(scale / o_scale + 1e-5) + (o_scale ** 2 + (o_loc - loc) ** 2) / (2 * scale ** 2) - 0.5,
                        -1))
    np.testing.assert_allclose(float(m["policy_loss"]), surrogate, rtol=1e-5)
    np.testing.assert_allclose(float(m["v_loss"]), v_loss, rtol=1e-5)
    np.testing.assert_allclose(float(m["entropy_loss"]), -0.01 * entropy, rtol=1e-5)
    np.testing.assert_allclose(float(loss), surrogate + v_loss - 0.01 * entropy, rtol=1e-5)
    np.testing.assert_allclose(float(m["approx_kl"]), kl, rtol=1e-4)
    # at the acting policy itself rsl_rl's KL is not 0 but (action size) x log(1 + 1e-5), the +1e-5 in its log,
    # so the rule's `kl > 0` does not hold the rate there
    same = s.replace(loc=jnp.asarray(loc, jnp.float32), scale=jnp.asarray(scale, jnp.float32))
    _, m0 = losses.compute_rsl_rl_loss(params, norm, same, jax.random.PRNGKey(0), nets, 0.01, 0.2, 1.0, None)
    np.testing.assert_allclose(float(m0["approx_kl"]), 3 * np.log1p(1e-5), rtol=1e-2)


def test_kl_adaptive_learning_rate_follows_rsl_rls_rule_over_a_hand_made_sequence():
    """desired 0.01: above 0.02 divide by 1.5 (floor 1e-5), below 0.005 and above 0 multiply by 1.5
    (ceiling 1e-2), else keep; checked once per minibatch, as the trainer calls it."""
    kls = [0.03, 0.03, 0.01, 0.004, 0.0, 0.001, 0.001, 0.001, 0.001, 0.001, 0.001, 0.001, 0.001, 0.5]
    lr, want = 1e-3, []
    for kl in kls:   # the rule written out
        if kl > 0.02:
            lr = max(1e-5, lr / 1.5)
        elif 0 < kl < 0.005:
            lr = min(1e-2, lr * 1.5)
        want.append(lr)
    got, lr_j = [], jnp.float32(1e-3)
    for kl in kls:
        lr_j = losses.adapt_learning_rate(lr_j, jnp.float32(kl), 0.01, (1e-5, 1e-2))
        got.append(float(lr_j))
    np.testing.assert_allclose(got, want, rtol=1e-6)
    assert want[4] == want[3] and max(want) == 1e-2   # KL 0 keeps the rate; the ceiling is reached
    lr_j = jnp.float32(2e-5)
    for _ in range(3):
        lr_j = losses.adapt_learning_rate(lr_j, jnp.float32(1.0), 0.01, (1e-5, 1e-2))
    assert float(lr_j) == pytest.approx(1e-5)
    # pmx's rule before issue 36 (advantage="brax"): a KL of exactly 0 raised the rate
    assert float(losses.adapt_learning_rate(jnp.float32(1e-3), jnp.float32(0.0), 0.01, (1e-5, 1e-2),
                                            positive_kl_only=False)) == pytest.approx(1.5e-3)


def test_advantage_field_is_checked():
    assert PPOConfig().advantage == "gae"
    with pytest.raises(ValueError, match="advantage must be one of gae, brax"):
        PPOConfig(advantage="vtrace")


def test_observation_statistics_freeze_after_until_samples():
    """rsl_rl's EmpiricalNormalization(until=1e8): the statistics stop changing once they count
    ``until`` samples; the update that crosses the count still happens; None never freezes."""
    from brax.training.acme import running_statistics
    from pmx.rl.networks import init_normalizer
    from pmx.rl.train import update_normalizer
    rng = np.random.default_rng(0)
    state = init_normalizer({"state": 3})
    batches = [{"state": jnp.asarray(rng.normal(loc=k, size=(6, 3)), jnp.float32)} for k in range(4)]
    counts = []
    for b in batches:
        new = update_normalizer(state, b, until=10)
        counts.append(float(new.count.to_numpy()))
        if float(state.count.to_numpy()) >= 10:
            assert all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in
                       zip(jax.tree_util.tree_leaves(new), jax.tree_util.tree_leaves(state)))
        state = new
    assert counts == [6.0, 12.0, 12.0, 12.0]
    free = init_normalizer({"state": 3})
    for b in batches:
        free = update_normalizer(free, b, until=None)
    ref = init_normalizer({"state": 3})
    for b in batches:
        ref = running_statistics.update(ref, b, std_min_value=1e-2)
    assert float(free.count.to_numpy()) == 24.0
    np.testing.assert_array_equal(np.asarray(free.mean["state"]), np.asarray(ref.mean["state"]))
