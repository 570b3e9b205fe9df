"""Environments sharded over several local devices give the same training as one device (CPU with
virtual devices via XLA_FLAGS; each run is a subprocess because the device count is fixed at start)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

SCRIPT = textwrap.dedent("""
    import sys, jax, numpy as np
    from pmx.motion import default_motion
    from pmx.rl import curriculum as cur
    from pmx.rl.ppo_config import PPOConfig
    from pmx.rl.train import Trainer
    from pmx.sim import config
    from pmx.sim.tracking_env import TrackingEnv
    env = TrackingEnv(default_motion(duration=3.0), config.psp())
    ppo = PPOConfig(num_envs=8, unroll_length=8, num_minibatches=2, num_epochs=2,
                    policy_hidden=(32, 32), value_hidden=(32, 32))
    tr = Trainer(env, ppo, cur.CurriculumConfig())
    ts = tr.init()
    for _ in range(2):
        ts, m = tr.iteration(ts)
    spec = str(ts.env_state.pipeline_state.qpos.sharding)
    leaves = jax.tree_util.tree_leaves(ts.params)
    np.savez(sys.argv[1], ndev=len(jax.local_devices()), spec=spec,
             **{f"p{i}": np.asarray(x) for i, x in enumerate(leaves)})
""")


def _run(devices: int, out):
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}")
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(out)], env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return np.load(out)


@pytest.mark.slow
@pytest.mark.timeout(1500)   # two subprocesses of up to 600 s each (each compiles a training iteration)
def test_two_devices_train_like_one(tmp_path):
    one = _run(1, tmp_path / "one.npz")
    two = _run(2, tmp_path / "two.npz")
    assert int(one["ndev"]) == 1 and int(two["ndev"]) == 2
    assert "envs" in str(two["spec"])          # the env axis really is split over the two devices
    keys = [k for k in one.files if k.startswith("p")]
    assert keys
    for k in keys:
        # the same program up to the order of floating-point reductions across devices
        np.testing.assert_allclose(two[k], one[k], atol=2e-3, rtol=1e-3, err_msg=k)
