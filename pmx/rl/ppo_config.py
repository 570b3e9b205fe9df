"""PPO settings; defaults are BeyondMimic's (rsl_rl) values."""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    num_envs: int = 4096
    unroll_length: int = 24            # steps per env per iteration
    num_epochs: int = 5
    num_minibatches: int = 4
    discounting: float = 0.99
    gae_lambda: float = 0.95
    clipping_epsilon: float = 0.2
    clipping_epsilon_value: float | None = 0.2
    entropy_cost: float = 0.005
    vf_coefficient: float = 1.0
    learning_rate: float = 1e-3
    desired_kl: float = 0.01           # KL-adaptive learning rate (rsl_rl's schedule)
    lr_bounds: tuple = (1e-5, 1e-2)
    max_grad_norm: float = 1.0
    normalize_advantage: bool = True
    normalize_observations: bool = True
    policy_hidden: tuple = (512, 256, 128)
    value_hidden: tuple = (512, 256, 128)
    activation: str = "elu"
    # "torch": PyTorch's nn.Linear default, U(+-1/sqrt(fan_in)), which rsl_rl and so BeyondMimic use;
    # "lecun": Brax's default, U(+-sqrt(3/fan_in)). `python -m bench.ppo_init_kl` (B_HandsUp, 128
    # envs, 2-core CPU): after one iteration's 20 minibatch steps at lr 1e-3 the KL is 16.9 with
    # "lecun" and 0.28 with "torch"; the KL-adaptive schedule (target 0.01) then has to cut the rate
    # far further with "lecun" (README, "Training").
    kernel_init: str = "torch"
    init_noise_std: float = 1.0
    reward_scaling: float = 1.0
    seed: int = 0

    def __post_init__(self):
        if self.kernel_init not in ("torch", "lecun"):
            raise ValueError(f"kernel_init must be 'torch' or 'lecun', got {self.kernel_init!r}")
        if self.num_envs % self.num_minibatches:
            raise ValueError(f"num_envs {self.num_envs} must be divisible by num_minibatches {self.num_minibatches}")
