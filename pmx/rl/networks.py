"""Actor and asymmetric critic from Brax's PPO network factory (policy on ``obs['state']``, value on
``obs['privileged_state']``, Gaussian with a state-independent std, ELU MLPs 512-256-128, kernels
initialised as PyTorch's nn.Linear, like rsl_rl)."""

from __future__ import annotations

import jax
from brax.training.acme import running_statistics
from brax.training.agents.ppo import networks as ppo_networks
from brax.training import types
from flax import linen

from pmx.rl.ppo_config import PPOConfig

ACTIVATIONS = {"elu": linen.elu, "relu": linen.relu, "swish": linen.swish, "tanh": linen.tanh}


# PyTorch's nn.Linear default kernel init, kaiming_uniform(a=sqrt(5)) = U(+-1/sqrt(fan_in)), i.e.
# variance 1/(3 fan_in); Brax's default is lecun_uniform, variance 1/fan_in.
KERNEL_INITS = {
    "torch": (jax.nn.initializers.variance_scaling, {"scale": 1.0 / 3.0, "mode": "fan_in", "distribution": "uniform"}),
    "lecun": (jax.nn.initializers.lecun_uniform, {}),
}


def make_networks(obs_sizes: dict, action_size: int, cfg: PPOConfig) -> ppo_networks.PPONetworks:
    init_fn, init_kw = KERNEL_INITS[cfg.kernel_init]
    preprocess = (running_statistics.normalize if cfg.normalize_observations
                  else types.identity_observation_preprocessor)
    return ppo_networks.make_ppo_networks(
        observation_size={k: (v,) for k, v in obs_sizes.items()},
        action_size=action_size,
        preprocess_observations_fn=preprocess,
        policy_hidden_layer_sizes=tuple(cfg.policy_hidden),
        value_hidden_layer_sizes=tuple(cfg.value_hidden),
        activation=ACTIVATIONS[cfg.activation],
        policy_obs_key="state",
        value_obs_key="privileged_state",
        distribution_type="normal",
        noise_std_type="scalar",
        init_noise_std=cfg.init_noise_std,
        policy_network_kernel_init_fn=init_fn, policy_network_kernel_init_kwargs=init_kw,
        value_network_kernel_init_fn=init_fn, value_network_kernel_init_kwargs=init_kw,
    )


def init_normalizer(obs_sizes: dict):
    spec = {k: jax.ShapeDtypeStruct((v,), jax.numpy.float32) for k, v in obs_sizes.items()}
    return running_statistics.init_state(spec)
