"""An open-loop baseline bundle built by hand: an ELU network whose output is exactly the reference
joint-position target (the observation's ``command`` slice -> action = (q_ref - default) / scale),
i.e. PD tracking of the reference without feedback. Used by the evaluation tests and benchmark, and
useful as a floor for comparisons (it falls where the reference needs balance)."""

from __future__ import annotations

import numpy as np

from pmx.control_rate import CTRL_DT
from pmx.motion import default_motion
from pmx.rl.bundle import load_bundle, save_bundle
from pmx.g1 import constants as g1
from pmx.sim import config as env_config, observations


def reference_following_bundle(directory, joint_names=g1.JOINT_NAMES, motion=None,
                               cfg: env_config.EnvConfig | None = None):
    """Write the bundle into ``directory`` and return (bundle, motion); its policy.json records
    ``cfg`` (default ``pmx.sim.config.default()``) as its run's ``env_config``."""
    cfg = env_config.default() if cfg is None else cfg
    default = np.array([g1.DEFAULT_JOINT_POS[j] for j in g1.JOINT_NAMES], np.float32)
    scale = np.array([g1.action_scale(j) for j in g1.JOINT_NAMES], np.float32)
    n_obs = sum(observations.TERM_SIZES[t] for t in observations.POLICY_TERMS)
    k0 = np.zeros((n_obs, 29), np.float32)
    k0[np.arange(29), np.arange(29)] = 1.0          # the command's reference joint positions come first
    b0 = np.full(29, 10.0, np.float32)               # keeps the ELU in its linear part
    k1 = np.diag(1.0 / scale).astype(np.float32)
    b1 = ((-10.0 - default) / scale).astype(np.float32)
    params = {"params": {"MLP_0": {"hidden_0": {"kernel": k0, "bias": b0}},
                         "Dense_0": {"kernel": k1, "bias": b1}, "std_param": {"value": np.ones(29, np.float32)}}}

    class Norm:
        mean = {"state": np.zeros(n_obs, np.float32)}
        std = {"state": np.ones(n_obs, np.float32)}

    meta = {"robot": "unitree_g1_29dof", "policy": "reference-following", "joint_names": list(joint_names),
            "default_joint_pos": default.tolist(), "action_scale": scale.tolist(), "ctrl_dt": CTRL_DT,
            "observation_terms": list(observations.POLICY_TERMS), "state_estimation": True, "activation": "elu",
            "env_config": env_config.to_record(cfg)}
    motion = default_motion(duration=3.0) if motion is None else motion
    save_bundle(directory, params, Norm(), meta, motion.pressure_offset, motion.pressure_offset)
    return load_bundle(directory), motion
