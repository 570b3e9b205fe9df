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
    init = [np.asarray(x) for x in jax.tree_util.tree_leaves(ts.params)]
    for _ in range(2):
        ts, m = tr.iteration(ts)
    spec = str(ts.env_state.pipeline_state.qpos.sharding)
    leaves = jax.tree_util.tree_leaves(ts.params)
    np.savez(sys.argv[1], ndev=len(jax.local_devices()), spec=spec,
             **{f"p{i}": np.asarray(x) for i, x in enumerate(leaves)},
             **{f"q{i}": x for i, x in enumerate(init)})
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
    rels = []
    for k in keys:
        q = "q" + k[1:]
        np.testing.assert_array_equal(two[q], one[q], err_msg=q)      # the same initial parameters
        # the same program up to the order of floating-point reductions across devices: after the
        # normaliser warm-up and one PPO update, the updates differ by far less than their size
        # (measured: normaliser statistics agree to 1e-5, but float32 physics makes the worlds
        # drift by ~1e-3 and observation dims whose std sits at the normaliser's 1e-2 floor amplify
        # that, so elementwise bounds on the parameters would be arbitrary; a wrong sharding, e.g.
        # each device training on its half alone, gives a difference of the order of the update)
        d1, d2 = one[k] - one[q], two[k] - two[q]
        assert np.linalg.norm(d1) > 0, k
        rel = np.linalg.norm(d2 - d1) / np.linalg.norm(d1)
        rels.append(rel)
        assert rel <= 0.25, (k, rel)      # measured: at most 0.10, on the input layers
    assert np.median(rels) < 0.01, rels   # measured: ~2e-4
