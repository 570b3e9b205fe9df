"""Environments sharded over all local devices (one host): a 1-D mesh ``envs``; every array whose
leading axis is the environment axis (env state, per-environment curriculum records) is split along
it, everything else (parameters, optimiser, normaliser, task tables) is replicated. The jitted
iteration keeps these shardings on its inputs and outputs, so XLA inserts the collectives (the
normaliser and gradient reductions, the minibatch gathers) and nothing else changes."""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P


def env_mesh(devices=None) -> Mesh:
    devices = jax.local_devices() if devices is None else devices
    return Mesh(np.asarray(devices), ("envs",))


def state_shardings(ts, num_envs: int, mesh: Mesh):
    """A sharding per leaf of ``ts``: split on axis 0 when that axis is the environment axis."""
    n_dev = mesh.devices.size
    if num_envs % n_dev:
        raise ValueError(f"num_envs {num_envs} is not divisible by the {n_dev} local devices")
    split, rep = NamedSharding(mesh, P("envs")), NamedSharding(mesh, P())

    def pick(path, leaf):
        keys = jax.tree_util.keystr(path)
        per_env = (".env_state" in keys or ".record_" in keys or ".ep_length" in keys)
        return split if per_env and np.ndim(leaf) >= 1 and np.shape(leaf)[0] == num_envs else rep

    return jax.tree_util.tree_map_with_path(pick, ts)


def replicated(mesh: Mesh):
    return NamedSharding(mesh, P())
