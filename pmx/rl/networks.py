"""Actor and asymmetric critic from Brax's PPO network factory (policy on ``obs['state']``, value on
``obs['privileged_state']``, Gaussian with a state-independent std, ELU MLPs 512-256-128)."""

from __future__ import annotations

import jax
from brax.training.acme import running_statistics
from brax.training.agents.ppo import networks as ppo_networks
from brax.training import types
from flax import linen

from pmx.rl.ppo_config import PPOConfig

ACTIVATIONS = {"elu": linen.elu, "relu": linen.relu, "swish": linen.swish, "tanh": linen.tanh}


def make_networks(obs_sizes: dict, action_size: int, cfg: PPOConfig) -> ppo_networks.PPONetworks:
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
    )


def init_normalizer(obs_sizes: dict):
    spec = {k: jax.ShapeDtypeStruct((v,), jax.numpy.float32) for k, v in obs_sizes.items()}
    return running_statistics.init_state(spec)
