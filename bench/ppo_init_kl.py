"""How far one PPO iteration moves a freshly initialised policy, per kernel initialisation.

    python -m bench.ppo_init_kl [--motion FILE [--input-fps 60]] [--num-envs 128] [--lr 1e-3 1e-4]

One rollout of the initial policy fits the observation normaliser; actions are then sampled from
each freshly initialised policy on those observations, and the PPO epochs (5 x 4 minibatches, as
the trainer) run at a *fixed* learning rate. Printed: the approximate KL (the trainer's estimator)
before each minibatch step, and its mean. With the KL-adaptive schedule (target 0.01) a KL far
above 0.02 at lr 1e-3 means the schedule will cut the rate many times in the first iteration.
"""

from __future__ import annotations

import argparse
import dataclasses

import jax
import jax.numpy as jnp
import optax
from brax.training.acme import running_statistics
from brax.training.agents.ppo import losses as ppo_losses

from pmx.rl.networks import KERNEL_INITS, make_networks
from pmx.rl.train import NORMALIZER_STD_MIN, Trainer, make_optimizer
from pmx.train_policy import build, parse_args


def kl_sequence(tr: Trainer, params, normalizer, data, lr: float, seed: int = 0) -> list[float]:
    cfg = dataclasses.replace(tr.cfg, learning_rate=lr)
    opt = make_optimizer(cfg)
    grad_fn = jax.jit(jax.value_and_grad(tr._loss, has_aux=True))
    kl_fn = jax.jit(tr._approx_kl)
    data = jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 0, 1), data)   # [N, T, ...]
    n, mb = cfg.num_envs, cfg.num_envs // cfg.num_minibatches
    state, key, kls = opt.init(params), jax.random.PRNGKey(seed), []
    for _ in range(cfg.num_epochs):
        key, k_perm = jax.random.split(key)
        perm = jax.random.permutation(k_perm, n)
        for m in range(cfg.num_minibatches):
            batch = jax.tree_util.tree_map(lambda x: x[perm[m * mb:(m + 1) * mb]], data)
            kls.append(float(kl_fn(params, normalizer, batch)))
            (_, _), grads = grad_fn(params, normalizer, batch, k_perm)
            updates, state = opt.update(grads, state, params)
            params = optax.apply_updates(params, updates)
    return kls


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--motion")
    p.add_argument("--input-fps", type=float)
    p.add_argument("--num-envs", type=int, default=128)
    p.add_argument("--lr", type=float, nargs="+", default=[1e-3, 1e-4])
    args = p.parse_args(argv)
    targs = ["--num-envs", str(args.num_envs), "--out", "unused"]
    if args.motion:
        targs += ["--motion", args.motion]
    if args.input_fps:
        targs += ["--input-fps", str(args.input_fps)]
    _, src, env, ppo, ccfg = build(parse_args(targs))
    tr = Trainer(env, ppo, ccfg)
    ts = tr.init()
    _, data, _ = jax.jit(tr._rollout)(ts, jax.random.PRNGKey(3))
    normalizer = running_statistics.update(ts.normalizer, data.observation, std_min_value=NORMALIZER_STD_MIN)
    print(f"motion {src}, {ppo.num_envs} envs x {ppo.unroll_length} steps, {ppo.num_epochs} epochs x "
          f"{ppo.num_minibatches} minibatches, device {jax.devices()[0].device_kind}")
    for kind in KERNEL_INITS:
        tr.cfg = dataclasses.replace(ppo, kernel_init=kind)
        tr.networks = make_networks(tr.obs_sizes, env.action_size, tr.cfg)
        params = ppo_losses.PPONetworkParams(policy=tr.networks.policy_network.init(jax.random.PRNGKey(1)),
                                             value=tr.networks.value_network.init(jax.random.PRNGKey(2)))
        dist = tr.networks.parametric_action_distribution
        logits = tr.networks.policy_network.apply(normalizer, params.policy, data.observation)
        raw = dist.sample_no_postprocessing(logits, jax.random.PRNGKey(9))   # on-policy actions
        extras = dict(data.extras["policy_extras"], raw_action=raw, log_prob=dist.log_prob(logits, raw),
                      distribution_params=logits)
        own = data._replace(action=raw, extras=dict(data.extras, policy_extras=extras))
        for lr in args.lr:
            kls = kl_sequence(tr, params, normalizer, own, lr)
            print(f"kernel_init={kind:6s} lr {lr:.0e}: KL after 1 step {kls[1]:.3g}, after the last "
                  f"{kls[-1]:.3g}, mean {sum(kls) / len(kls):.3g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
