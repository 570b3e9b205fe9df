"""The exported policy bundle: everything needed to run the policy without the trainer.

``RUN_DIR/policy/``:
  * ``policy.npz``  - MLP weights (``layer{i}/kernel``, ``layer{i}/bias``, in order), the action std,
                      observation-normaliser mean and std of the policy input, the pressure
                      references (``o_ref_human``, ``o_ref``) of the run;
  * ``policy.json`` - robot and task metadata: joint names, default joint positions, action scale,
                      Kp / Kd, effort limits, control dt, observation terms and layout, activation,
                      network sizes, motion source, pmx policy kind (psp / beyondmimic) and
                      ``env_config``, the run's ``EnvConfig`` (``pmx.sim.config.to_record``; bundles
                      written before it hold only its ``scene`` and ``pressure``).

The o_ref arrays are the run's record (plots, the curriculum's end state); nothing that runs the
policy reads them: the pressure reference is a critic input only.

The run's motion is recorded two ways (bundles written before this have neither): ``policy.json``'s
``motion_sha256`` is the SHA-256 of the motion file named by ``motion`` (when it names a file), and,
when ``save_bundle`` is given the reference, ``policy.npz`` holds the clip as training saw it (at the
control rate, after resampling) for the tracked bodies: ``reference/joint_pos`` (T, 29),
``reference/joint_vel`` (T, 29), ``reference/body_pos_w``, ``reference/body_lin_vel_w``,
``reference/body_ang_vel_w`` (T, 14, 3), ``reference/body_quat_w`` (T, 14, 4, w x y z), bodies named
by ``policy.json``'s ``reference_body_names`` (``pmx.g1.constants.TRACKED_BODIES``), frame rate
``reference_fps``. The BeyondMimic-layout ONNX export (``pmx.rl.onnx_export``) bakes it in.
``load_bundle`` and ``PolicyBundle.act`` need only numpy.

Motion libraries (bundles of runs since libraries, one clip or many): ``policy.json["library"]`` is the
training library's ``MotionLibrary.record()`` (clip names, frame counts, content hashes
``pmx.motion.library.clip_sha256``, sources: what ``pmx.eval.trained_motion`` matches an evaluation's
clips by; ``motion_sha256`` is of the file's bytes, which another save of the same clip changes), ``o_ref_human``
and ``o_ref`` are (C, T_max) float32, one row per clip in library order, each row padded past its
clip's frames by repeating the clip's last value; ``reference/*`` holds the library's first clip
(``policy.json["reference_clip"]``). A bundle without "library" is of one clip with (T,) arrays.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pmx import safe_load
from pmx.g1 import constants as g1

BUNDLE_VERSION = 1
REFERENCE_FIELDS = ("joint_pos", "joint_vel", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w")


def file_sha256(path) -> str:
    """Hex SHA-256 of a file's bytes (the motion record of a bundle)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def tracked_reference(reference, body_names=g1.BODY_NAMES, tracked=g1.TRACKED_BODIES) -> dict[str, np.ndarray]:
    """The six reference arrays of ``reference`` (a ``pmx.motion.Motion``, the env's ``MotionRef`` or a
    dict; bodies in ``body_names`` order) restricted to the ``tracked`` bodies, float32."""
    get = (lambda k: reference[k]) if isinstance(reference, dict) else (lambda k: getattr(reference, k))
    missing = [n for n in tracked if n not in body_names]
    if missing:
        raise ValueError(f"reference lacks the tracked bodies {missing}")
    rows = [list(body_names).index(n) for n in tracked]
    out = {}
    for k in REFERENCE_FIELDS:
        a = np.asarray(get(k), np.float32)
        out[k] = a if k.startswith("joint") else a[:, rows]
    t = out["joint_pos"].shape[0]
    for k, a in out.items():
        if a.shape[0] != t:
            raise ValueError(f"reference {k} has {a.shape[0]} frames, joint_pos {t}")
    return out


def pad_clip_rows(rows: np.ndarray, frames: list[int], what: str = "o_ref") -> np.ndarray:
    """(C, T_max) per-clip values with each row's entries past its clip's ``frames`` replaced by the
    clip's last valid value (a clear error unless there is one row per clip, long enough)."""
    rows = np.atleast_2d(np.asarray(rows, np.float32)).copy()
    if rows.shape[0] != len(frames) or rows.shape[1] < max(frames):
        raise ValueError(f"{what} has shape {rows.shape}, the library's {len(frames)} clips of at most "
                         f"{max(frames)} frames need ({len(frames)}, >= {max(frames)})")
    for i, f in enumerate(frames):
        rows[i, f:] = rows[i, f - 1]
    return rows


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


def save_bundle(directory: Path, policy_params, normalizer, metadata: dict, o_ref_human, o_ref,
                reference=None, reference_fps: float | None = None) -> Path:
    """Write ``policy.npz`` and ``policy.json``. ``reference``: the clip the policy was trained on,
    at the control rate, all bodies in ``pmx.g1.constants.BODY_NAMES`` order (the env's ``MotionRef`` or a
    ``Motion``); its tracked bodies are stored (see the module doc). ``reference_fps`` defaults to
    ``1 / metadata["ctrl_dt"]``. With ``metadata["library"]`` (a ``MotionLibrary.record()``),
    ``o_ref_human`` / ``o_ref`` are (C, T_max), one row per clip; each row is stored padded past its
    clip's frame count by its last valid value."""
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
    if "library" in metadata:
        frames = [int(c["frames"]) for c in metadata["library"]["clips"]]
        for key in ("o_ref_human", "o_ref"):
            arrays[key] = pad_clip_rows(arrays[key], frames, key)
    meta = dict(metadata, bundle_version=BUNDLE_VERSION, num_layers=len(layers))
    motion = meta.get("motion")
    if isinstance(motion, str) and motion and Path(motion).is_file() and "motion_sha256" not in meta:
        meta["motion_sha256"] = file_sha256(motion)
    if reference is not None:
        for k, a in tracked_reference(reference).items():
            arrays[f"reference/{k}"] = a
        meta["reference_body_names"] = list(g1.TRACKED_BODIES)
        meta["reference_fps"] = float(reference_fps if reference_fps is not None else 1.0 / float(meta["ctrl_dt"]))
    tmp = directory / "policy.tmp.npz"
    np.savez(tmp, **arrays)
    os.replace(tmp, directory / "policy.npz")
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
    reference: dict | None = None   # the recorded clip (tracked bodies), or None for older bundles
    source: Path | None = None      # the policy.json it was loaded from (``load_bundle``), for messages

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


def check_shapes(where, layers, arrays: dict, num_actions: int | None) -> None:
    """``ValueError`` naming ``where`` unless the layers chain (each kernel (in, out) with an (out,)
    bias, each ``in`` the previous ``out``), the observation statistics have the first layer's
    inputs and ``action_std`` the last layer's outputs, ``num_actions`` when given (the joints)."""
    def shape(name):
        return tuple(np.shape(arrays[name]))
    width = None
    for i, (kernel, bias) in enumerate(layers):
        k, b = np.shape(kernel), np.shape(bias)
        if len(k) != 2 or b != k[1:]:
            raise ValueError(f"{where}: layer{i}/kernel has shape {k} and layer{i}/bias {b}, expected (in, out) and (out,)")
        if width is not None and k[0] != width:
            raise ValueError(f"{where}: layer{i}/kernel has shape {k}, but layer{i - 1} gives {width} outputs")
        width = k[1]
    inputs = np.shape(layers[0][0])[0] if layers else None
    for name in ("obs_mean", "obs_std"):
        if shape(name) != (inputs,):
            raise ValueError(f"{where}: {name} has shape {shape(name)}, layer0/kernel takes {inputs} inputs")
    if shape("action_std") != (width,) or (num_actions is not None and width != num_actions):
        raise ValueError(f"{where}: the last layer gives {width} outputs and action_std has shape "
                         f"{shape('action_std')}, expected one per joint ({num_actions} in policy.json)")


def load_bundle(path: Path) -> PolicyBundle:
    path = Path(path)
    directory = path / "policy" if (path / "policy" / "policy.json").is_file() else path
    meta_file, arr_file = directory / "policy.json", directory / "policy.npz"
    for f in (meta_file, arr_file):
        if not f.is_file():
            raise FileNotFoundError(f"{f}: policy bundle file missing (expected RUN_DIR/policy/policy.json and policy.npz)")
    try:
        meta = json.loads(meta_file.read_text())
        arrays = safe_load.read_npz(arr_file)
        n = int(meta["num_layers"])
        layers = [(arrays[f"layer{i}/kernel"], arrays[f"layer{i}/bias"]) for i in range(n)]
        if meta.get("activation", "elu") != "elu":
            raise ValueError(f"{meta_file}: only ELU bundles are supported, got {meta.get('activation')}")
        check_shapes(arr_file, layers, arrays, len(meta.get("joint_names") or ()) or None)
        reference = None
        if "reference/joint_pos" in arrays:
            reference = {k: arrays[f"reference/{k}"] for k in REFERENCE_FIELDS}
        return PolicyBundle(layers=layers, action_std=arrays["action_std"], obs_mean=arrays["obs_mean"],
                            obs_std=arrays["obs_std"], o_ref_human=arrays["o_ref_human"], o_ref=arrays["o_ref"],
                            meta=meta, reference=reference, source=meta_file)
    except (KeyError, ValueError, OSError) as e:
        raise ValueError(f"{directory}: corrupt or incomplete policy bundle ({e})") from e
