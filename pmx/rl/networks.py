"""Actor and asymmetric critic from Brax's PPO network factory (policy on ``obs['state']``, value on
``obs['privileged_state']``, Gaussian with a state-independent std, ELU MLPs 512-256-128, kernels
initialised as PyTorch's nn.Linear, like rsl_rl). ``value_heads`` K > 0 replaces Brax's one-output
value network by one with K outputs, ``[..., K]`` (PBHC's reward vectorisation, ``pmx.rl.losses``)."""

from __future__ import annotations

import jax
from brax.training.acme import running_statistics
from brax.training.agents.ppo import networks as ppo_networks
from brax.training import networks as brax_networks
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


def make_networks(obs_sizes: dict, action_size: int, cfg: PPOConfig, value_heads: int = 0) -> ppo_networks.PPONetworks:
    """Brax's PPO networks; with ``value_heads`` K > 0 the value network has K outputs."""
    init_fn, init_kw = KERNEL_INITS[cfg.kernel_init]
    preprocess = (running_statistics.normalize if cfg.normalize_observations
                  else types.identity_observation_preprocessor)
    nets = _brax_networks(obs_sizes, action_size, cfg, preprocess, init_fn, init_kw)
    if not value_heads:
        return nets
    value = make_multi_value_network(obs_sizes["privileged_state"], value_heads, preprocess, tuple(cfg.value_hidden),
                                     ACTIVATIONS[cfg.activation], init_fn(**init_kw))
    return nets.replace(value_network=value)


def make_multi_value_network(obs_size: int, heads: int, preprocess, hidden: tuple, activation, kernel_init,
                             obs_key: str = "privileged_state") -> brax_networks.FeedForwardNetwork:
    """Brax's value MLP (``hidden`` + [heads]) on ``obs[obs_key]`` returning ``[..., heads]`` unsqueezed."""
    module = brax_networks.MLP(layer_sizes=list(hidden) + [heads], activation=activation, kernel_init=kernel_init)

    def apply(normalizer_params, params, obs):
        x = preprocess(obs[obs_key], brax_networks.normalizer_select(normalizer_params, obs_key))
        return module.apply(params, x)

    return brax_networks.FeedForwardNetwork(init=lambda key: module.init(key, jax.numpy.zeros((1, obs_size))),
                                            apply=apply)


def _brax_networks(obs_sizes, action_size, cfg, preprocess, init_fn, init_kw):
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
