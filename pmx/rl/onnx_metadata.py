"""pmx's entries in an exported ONNX file's metadata (``metadata_props``) that an evaluator of the file
reads back, each written by one function and read by one function, for every export format (pmx's
``policy.onnx``, the BeyondMimic layout; ``pmx.rl.onnx_export``) and every reader (``pmx.eval onnx``).
It imports nothing of the observation code, so the evaluator's independent observation can use it.

* ``pmx_env_config`` (``ENV_CONFIG_KEY``): the run's environment settings, the JSON of
  ``pmx.sim.config.to_record`` (what ``policy.json["env_config"]`` holds): scene, noise widths, reset
  noise, pushes, terminations, pressure, control dt. Written by ``env_config_entry``, read by
  ``env_config_of``. A file without it (an older bundle's export, another exporter's file) records
  no settings, and ``pmx.eval onnx`` refuses it unless the user passes them.
* ``BEYONDMIMIC_TERM_NAMES``: BeyondMimic's names of pmx's policy observation terms, as
  ``observation_names`` lists them (the others are the same); ``pmx_term_name`` maps back.
"""

from __future__ import annotations

import json
from collections.abc import Mapping

from pmx.sim import config as env_config

ENV_CONFIG_KEY = "pmx_env_config"
BEYONDMIMIC_TERM_NAMES = {"joint_pos_rel": "joint_pos", "joint_vel_rel": "joint_vel"}
_PMX_TERM_NAMES = {v: k for k, v in BEYONDMIMIC_TERM_NAMES.items()}


def pmx_term_name(name: str) -> str:
    """pmx's name of a term of ``observation_names`` (BeyondMimic's ``joint_pos`` is ``joint_pos_rel``)."""
    return _PMX_TERM_NAMES.get(name, name)


def env_config_entry(record: dict | None) -> dict[str, str]:
    """``{ENV_CONFIG_KEY: JSON}`` of an ``EnvConfig`` record (``policy.json["env_config"]``), checked by
    reading it back (``from_record``: fields the record predates take their defaults); ``{}`` for a
    bundle that records none (written before bundles recorded their run's settings)."""
    if record is None:
        return {}
    cfg = env_config.from_record(record)
    return {ENV_CONFIG_KEY: json.dumps(env_config.to_record(cfg), sort_keys=True, separators=(",", ":"))}


def env_config_of(meta: Mapping[str, str], source) -> env_config.EnvConfig | None:
    """The ``EnvConfig`` a file's metadata ``meta`` records (``ENV_CONFIG_KEY``), or None where it
    records none; a value that is not such a record is a ValueError naming ``source`` and the key."""
    raw = meta.get(ENV_CONFIG_KEY)
    if raw is None:
        return None
    try:
        return env_config.from_record(json.loads(raw))
    except (ValueError, TypeError) as e:   # json.JSONDecodeError is a ValueError
        raise ValueError(f"{source}: metadata {ENV_CONFIG_KEY} is not an EnvConfig record: {e}") from None
