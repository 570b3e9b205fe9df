"""docs/training.md, "Training as the authors train": every ``file:line field`` pointer of the table
names a line that holds that field, and the values the table gives for rsl_rl / BeyondMimic and for
PBHC's MHPPO are pmx's defaults wherever the table says the row is equal."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from pmx.rl import ppo_config
from pmx.rl.ppo_config import PPOConfig

ROOT = Path(__file__).resolve().parents[1]
POINTER = re.compile(r"`((?:pmx|bench)/[\w/]+\.py):(\d+) ([^`]+)`")

# the authors' values as the table gives them (rsl_rl_ppo_cfg.py / rsl_rl 2.3; HumanoidVerse's MHPPO config)
RSL_RL = {"unroll_length": 24, "num_epochs": 5, "num_minibatches": 4, "discounting": 0.99, "gae_lambda": 0.95,
          "clipping_epsilon": 0.2, "clipping_epsilon_value": 0.2, "vf_coefficient": 1.0, "entropy_cost": 0.005,
          "learning_rate": 1e-3, "desired_kl": 0.01, "lr_bounds": (1e-5, 1e-2), "max_grad_norm": 1.0,
          "grad_clip": "global", "advantage": "gae", "normalize_advantage": True, "normalize_observations": True,
          "normalizer_until": 1e8, "policy_hidden": (512, 256, 128), "value_hidden": (512, 256, 128),
          "activation": "elu", "kernel_init": "torch", "init_noise_std": 1.0}
PBHC = dict(RSL_RL, entropy_cost=0.01, init_noise_std=0.8, value_hidden=(768, 512, 128), normalize_observations=False,
            grad_clip="per_network")


def _section() -> str:
    text = (ROOT / "docs" / "training.md").read_text()
    start = text.index("## Training as the authors train")
    return text[start:text.index("\n## ", start + 1)]


def test_every_pointer_names_its_line():
    pointers = POINTER.findall(_section())
    assert len(pointers) > 40
    for path, line, name in pointers:
        lines = (ROOT / path).read_text().splitlines()
        assert int(line) <= len(lines), (path, line)
        assert name.strip('"') in lines[int(line) - 1], f"{path}:{line} does not hold {name!r}: {lines[int(line) - 1]!r}"


@pytest.mark.parametrize("policy, want", [("beyondmimic", RSL_RL), ("psp", RSL_RL), ("pbhc", PBHC)])
def test_rows_marked_equal_are_the_defaults(policy, want):
    cfg = ppo_config.for_policy(policy)
    for field, value in want.items():
        assert getattr(cfg, field) == value, (policy, field)
    assert ppo_config.for_policy("beyondmimic") == PPOConfig()


def test_pbhc_environment_rows_are_pbhcs_preset():
    """The PBHC column's environment values (terminations and their curriculum, penalty curriculum,
    randomisation, evaluation threshold, termination penalty) are config.pbhc()'s."""
    from pmx.sim import config
    c = config.pbhc()
    t, lc, r = c.terminations, c.length_curriculum, c.randomization
    assert t.terms == ("gravity", "motion_far") and (t.gravity_xy, t.motion_far, t.motion_far_eval) == (0.75, 1.5, 0.7)
    assert lc.enabled and (lc.level_down, lc.level_up, lc.motion_far_degree, lc.motion_far_range) == (40, 42, 2.5e-5,
                                                                                                    (0.3, 2.0))
    assert (lc.penalty_start, lc.penalty_range, lc.penalty_degree) == (0.1, (0.0, 1.0), 1e-5)
    assert (r.push_interval_s, r.push_lin_vel[:2], r.torso_com_offset) == ((5.0, 10.0), (0.1, 0.1), (0.05, 0.05, 0.01))
    assert (r.link_mass_scale, r.pd_gain_scale, r.action_delay_steps) == ((0.9, 1.1), (0.9, 1.1), (0, 2))
    assert r.friction[1] == 1.2 and c.rewards.weights["termination"] == -200.0
    bm = config.beyondmimic()
    assert bm.terminations.terms == config.BEYONDMIMIC_FALLS and not bm.length_curriculum.enabled
    assert (bm.randomization.link_mass_scale, bm.randomization.pd_gain_scale) == (None, None)
