"""The exported policy bundle: everything needed to run the policy without the trainer.

``RUN_DIR/policy/``:
  * ``policy.npz``  - MLP weights (``layer{i}/kernel``, ``layer{i}/bias``, in order), the action std,
                      observation-normaliser mean and std of the policy input, the pressure
                      references (``o_ref_human``, ``o_ref``) of the run;
  * ``policy.json`` - robot and task metadata: joint names, default joint positions, action scale,
                      Kp / Kd, effort limits, control dt, observation terms and layout, activation,
                      network sizes, motion source, pmx policy kind (psp / beyondmimic).
``load_bundle`` and ``PolicyBundle.act`` need only numpy.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

BUNDLE_VERSION = 1


def _flatten_mlp(policy_params) -> list[tuple[np.ndarray, np.ndarray]]:
    """Dense layers of Brax's policy network in order: the activated hidden layers
    (``MLP_0/hidden_i``) and the linear output layer (``Dense_0``, the action mean)."""
    p = policy_params["params"] if "params" in policy_params else policy_params
    if "MLP_0" not in p or "Dense_0" not in p:
        raise KeyError(f"unexpected policy parameter layout {sorted(p)} (expected MLP_0 and Dense_0)")
    mlp = p["MLP_0"]
    names = sorted((k for k in mlp if k.startswith("hidden_")), key=lambda k: int(k.split("_")[1]))
    layers = [(np.asarray(mlp[n]["kernel"]), np.asarray(mlp[n]["bias"])) for n in names]
    return layers + [(np.asarray(p["Dense_0"]["kernel"]), np.asarray(p["Dense_0"]["bias"]))]


def _std_param(policy_params) -> np.ndarray:
    p = policy_params["params"] if "params" in policy_params else policy_params
    for key in ("std_param", "std_logparam"):
        if key in p:
            v = np.asarray(p[key]["value"] if isinstance(p[key], dict) else p[key])
            return np.exp(v) if key == "std_logparam" else v
    raise KeyError("policy params hold no std parameter")


def save_bundle(directory: Path, policy_params, normalizer, metadata: dict, o_ref_human, o_ref) -> Path:
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    layers = _flatten_mlp(policy_params)
    arrays = {}
    for i, (k, b) in enumerate(layers):
        arrays[f"layer{i}/kernel"] = k.astype(np.float32)
        arrays[f"layer{i}/bias"] = b.astype(np.float32)
    arrays["action_std"] = _std_param(policy_params).astype(np.float32)
    mean = np.asarray(normalizer.mean["state"]) if hasattr(normalizer, "mean") else np.zeros(layers[0][0].shape[0])
    std = np.asarray(normalizer.std["state"]) if hasattr(normalizer, "std") else np.ones(layers[0][0].shape[0])
    arrays["obs_mean"], arrays["obs_std"] = mean.astype(np.float32), std.astype(np.float32)
    arrays["o_ref_human"], arrays["o_ref"] = np.asarray(o_ref_human, np.float32), np.asarray(o_ref, np.float32)
    tmp = directory / "policy.tmp.npz"
    np.savez(tmp, **arrays)
    os.replace(tmp, directory / "policy.npz")
    meta = dict(metadata, bundle_version=BUNDLE_VERSION, num_layers=len(layers))
    (directory / "policy.json.tmp").write_text(json.dumps(meta, indent=1))
    os.replace(directory / "policy.json.tmp", directory / "policy.json")
    return directory


@dataclass
class PolicyBundle:
    layers: list
    action_std: np.ndarray
    obs_mean: np.ndarray
    obs_std: np.ndarray
    o_ref_human: np.ndarray
    o_ref: np.ndarray
    meta: dict

    def act(self, obs: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Deterministic (mean) action, or a sample when ``rng`` is given. ``obs``: (..., obs_dim)."""
        x = (np.asarray(obs, np.float32) - self.obs_mean) / self.obs_std
        for i, (k, b) in enumerate(self.layers):
            x = x @ k + b
            if i < len(self.layers) - 1:
                x = np.where(x > 0, x, np.expm1(np.minimum(x, 0)))  # ELU
        mean = x
        if rng is None:
            return mean
        return mean + self.action_std * rng.standard_normal(mean.shape).astype(np.float32)


def load_bundle(path: Path) -> PolicyBundle:
    path = Path(path)
    directory = path / "policy" if (path / "policy" / "policy.json").is_file() else path
    meta_file, arr_file = directory / "policy.json", directory / "policy.npz"
    for f in (meta_file, arr_file):
        if not f.is_file():
            raise FileNotFoundError(f"{f}: policy bundle file missing (expected RUN_DIR/policy/policy.json and policy.npz)")
    try:
        meta = json.loads(meta_file.read_text())
        arrays = np.load(arr_file)
        n = int(meta["num_layers"])
        layers = [(arrays[f"layer{i}/kernel"], arrays[f"layer{i}/bias"]) for i in range(n)]
        if meta.get("activation", "elu") != "elu":
            raise ValueError(f"{meta_file}: only ELU bundles are supported, got {meta.get('activation')}")
        return PolicyBundle(layers=layers, action_std=arrays["action_std"], obs_mean=arrays["obs_mean"],
                            obs_std=arrays["obs_std"], o_ref_human=arrays["o_ref_human"], o_ref=arrays["o_ref"],
                            meta=meta)
    except (KeyError, ValueError, OSError) as e:
        raise ValueError(f"{directory}: corrupt or incomplete policy bundle ({e})") from e
