"""PPO settings; defaults are BeyondMimic's (rsl_rl) values, ``for_policy("pbhc")`` PBHC's (MHPPO).

Each field's docstring is its help text: ``python -m pmx.train_policy`` exposes every field as a
flag (``--num-envs``, ``--unroll-length``, ...; tyro reads the defaults and docstrings here, and
under ``--policy pbhc`` the values of ``PBHC_PPO``), so a default is written here only.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

KernelInit = Literal["torch", "lecun"]
Advantage = Literal["gae", "brax"]
ADVANTAGES = ("gae", "brax")
GradClip = Literal["global", "per_network"]


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    num_envs: int = 4096
    """parallel environments (worlds)"""
    unroll_length: int = 24
    """steps per env per iteration"""
    num_epochs: int = 5
    """passes over an iteration's rollout"""
    num_minibatches: int = 4
    """minibatches per epoch (must divide --num-envs)"""
    discounting: float = 0.99
    """discount factor gamma"""
    gae_lambda: float = 0.95
    """GAE lambda"""
    clipping_epsilon: float = 0.2
    """PPO ratio clip"""
    clipping_epsilon_value: float | None = 0.2
    """value-function clip (None: unclipped)"""
    entropy_cost: float = 0.005
    """entropy bonus weight"""
    vf_coefficient: float = 1.0
    """value loss weight"""
    learning_rate: float = 1e-3
    """initial Adam learning rate"""
    desired_kl: float = 0.01
    """KL target of the KL-adaptive learning rate (rsl_rl's schedule)"""
    lr_bounds: tuple[float, float] = (1e-5, 1e-2)
    """bounds of the KL-adaptive learning rate"""
    max_grad_norm: float = 1.0
    """gradient norm clip"""
    grad_clip: GradClip = "global"
    """global: one norm over actor, critic and std (rsl_rl's one Adam); per_network: the actor's and the critic's
    gradients clipped each by its own norm (PBHC's two Adams, pmx.rl.train.make_optimizer)"""
    advantage: Advantage = "gae"
    """advantage estimator and update: gae: rsl_rl's (GAE over the rollout with the values of acting time, normalised
    once over the batch, minibatches of transitions; pmx.rl.advantages); brax: Brax's compute_ppo_loss per minibatch of
    whole trajectories (pmx before issue 36)"""
    normalize_advantage: bool = True
    """normalise the advantages (gae: once over the batch; brax: per minibatch)"""
    normalize_observations: bool = True
    """running mean / std observation normaliser"""
    normalizer_until: float | None = 1e8
    """the normaliser's statistics stop changing once they count this many samples (rsl_rl's until; None: never)"""
    policy_hidden: tuple[int, ...] = (512, 256, 128)
    """policy MLP hidden sizes"""
    value_hidden: tuple[int, ...] = (512, 256, 128)
    """value MLP hidden sizes"""
    activation: Literal["elu", "relu", "swish", "tanh"] = "elu"
    """hidden-layer activation (pmx.rl.networks.ACTIVATIONS; the policy bundle's evaluation supports elu only)"""
    # "torch": PyTorch's nn.Linear default, U(+-1/sqrt(fan_in)), which rsl_rl and so BeyondMimic use;
    # "lecun": Brax's default, U(+-sqrt(3/fan_in)). `python -m bench.ppo_init_kl` (B_HandsUp, 128
    # envs, 2-core CPU): after one iteration's 20 minibatch steps at lr 1e-3 the KL is 16.9 with
    # "lecun" and 0.28 with "torch"; the KL-adaptive schedule (target 0.01) then has to cut the rate
    # far further with "lecun" (docs/training.md, "PPO settings").
    kernel_init: KernelInit = "torch"
    """initial weights: torch (rsl_rl's) or lecun (Brax's)"""
    init_noise_std: float = 1.0
    """initial action noise std"""
    reward_scaling: float = 1.0
    """reward multiplier"""
    seed: int = 0
    """random seed (networks, environments, sampling)"""

    def __post_init__(self):
        for name in ("num_envs", "unroll_length", "num_epochs", "num_minibatches"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)} (--{name.replace('_', '-')})")
        if self.advantage not in ADVANTAGES:
            raise ValueError(f"advantage must be one of {', '.join(ADVANTAGES)}, got {self.advantage!r}")
        if self.kernel_init not in ("torch", "lecun"):
            raise ValueError(f"kernel_init must be 'torch' or 'lecun', got {self.kernel_init!r}")
        if self.grad_clip not in ("global", "per_network"):
            raise ValueError(f"grad_clip must be 'global' or 'per_network', got {self.grad_clip!r}")
        if self.num_envs % self.num_minibatches:
            raise ValueError(f"num_envs {self.num_envs} must be divisible by num_minibatches {self.num_minibatches} "
                             f"(--num-envs, --num-minibatches)")


# PBHC's PPO (HumanoidVerse's MHPPO and its motion-tracking config) where it differs from rsl_rl's
# BeyondMimic values; docs/training.md, "Training as the authors train", has the table with sources
PBHC_PPO = {
    "entropy_cost": 0.01,
    "init_noise_std": 0.8,
    "value_hidden": (768, 512, 128),
    "normalize_observations": False,   # PBHC scales its observation terms instead (ProprioObsConfig.scales)
    "grad_clip": "per_network",        # an actor and a critic Adam, each with its own gradient clip
}
POLICY_PPO = {"psp": {}, "beyondmimic": {}, "pbhc": PBHC_PPO}


def for_policy(policy: str) -> PPOConfig:
    """The PPO defaults of a policy kind (``--policy``): rsl_rl's for psp and beyondmimic, PBHC's
    (``PBHC_PPO`` over them) for pbhc."""
    return dataclasses.replace(PPOConfig(), **POLICY_PPO[policy])
