"""Tracing time of the tracking env's MJX programs, and what jitting MJX's functions once saves (a
benchmark, not a test).

    python -m bench.mjx_trace                 # pmx as it runs: MJX's step/kinematics/com_pos jitted once
    python -m bench.mjx_trace --plain         # the plain MJX functions (pmx before 2026-12-24)
    python -m bench.mjx_trace --compare-bits  # 60 steps of 4 worlds, jitted vs plain: the same bits?

In one process it builds three envs of the G1 scene one after the other (PSP on a 4-s clip with 4
worlds, PSP on a 3-s clip with 8, a deterministic PSP on a 0.9-s clip with 6: the kinds the suite
builds) and times ``jax.make_jaxpr`` of each vmapped reset and step: the Python tracing that every
``jit`` pays before XLA compiles. ``pmx.sim.physics`` jits ``mjx.step``, ``mjx.kinematics`` and
``mjx.com_pos`` once per process, so the second and third envs reuse MJX's traces; ``--plain``
puts the plain functions back to measure what that saves. ``--compare-bits`` compiles one env's reset
and step both ways (with the suite's XLA setting unless ``JAX_DISABLE_MOST_OPTIMIZATIONS=0``), steps
60 times with the same actions, and compares qpos, observations and rewards bit for bit.
Figures are this machine's (printed with it).
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("JAX_DISABLE_MOST_OPTIMIZATIONS", "1")   # the suite's setting (tests/conftest.py)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from mujoco import mjx  # noqa: E402

from bench.first_hour import machine  # noqa: E402
from pmx.motion import default_motion  # noqa: E402
from pmx.sim import config, physics  # noqa: E402
from pmx.sim.tracking_env import TrackingEnv, VecTrackingEnv  # noqa: E402

JITTED = {name: getattr(physics, name) for name in ("step", "kinematics", "com_pos")}
PLAIN = {name: getattr(mjx, name) for name in JITTED}


def use(functions: dict) -> None:
    for name, fn in functions.items():
        setattr(physics, name, fn)


def trace_times() -> list[tuple[str, float, float]]:
    rows = []
    for duration, n, cfg, label in ((4.0, 4, config.psp(), "psp 4 s"), (3.0, 8, config.psp(), "psp 3 s"),
                                    (0.9, 6, config.deterministic(config.psp()), "deterministic psp 0.9 s")):
        env = TrackingEnv(default_motion(duration=duration), cfg)
        venv = VecTrackingEnv(env, n, jax.random.PRNGKey(7))
        params = env.initial_params()
        t0 = time.perf_counter()
        jax.make_jaxpr(venv.reset)(jax.random.PRNGKey(0), params)
        t1 = time.perf_counter()
        state = jax.eval_shape(venv.reset, jax.random.PRNGKey(0), params)
        t2 = time.perf_counter()
        jax.make_jaxpr(venv.step)(state, jnp.zeros((n, env.action_size)), params)
        rows.append((f"{label}, {n} worlds", t1 - t0, time.perf_counter() - t2))
    return rows


def rollout(steps: int = 60) -> np.ndarray:
    env = TrackingEnv(default_motion(duration=1.0), config.psp())
    venv = VecTrackingEnv(env, 4, jax.random.PRNGKey(7))
    params = env.initial_params()
    reset, step = jax.jit(venv.reset), jax.jit(venv.step)
    s = reset(jax.random.PRNGKey(0), params)
    out = []
    for i in range(steps):
        s = step(s, jnp.full((4, env.action_size), 0.1 * np.sin(i), jnp.float32), params)
        out += [np.asarray(s.pipeline_state.qpos), np.asarray(s.obs["state"]), np.asarray(s.reward)[:, None]]
    return np.concatenate([o.reshape(4, -1) for o in out], axis=1)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--plain", action="store_true", help="trace with the plain MJX functions")
    p.add_argument("--compare-bits", action="store_true", help="jitted vs plain MJX functions: the same outputs?")
    a = p.parse_args(argv)
    m = machine()
    where = (f"{m['cpu']}, {m['cores']} cores, load {os.getloadavg()[0]:.1f}, jax {jax.__version__}, "
             f"JAX_DISABLE_MOST_OPTIMIZATIONS={os.environ['JAX_DISABLE_MOST_OPTIMIZATIONS']}")
    if a.compare_bits:
        use(JITTED)
        jitted = rollout()
        use(PLAIN)
        plain = rollout()
        same = np.array_equal(jitted, plain)
        print(f"{jitted.size} values over 60 steps of 4 worlds: {'the same bits' if same else 'DIFFERENT'} "
              f"(max |difference| {np.abs(jitted - plain).max():.3g}); {where}")
        return 0 if same else 1
    use(PLAIN if a.plain else JITTED)
    print(f"MJX functions: {'plain' if a.plain else 'jitted once (pmx.sim.physics)'}; {where}")
    print(f"{'env (in build order, one process)':34s} {'reset trace s':>14s} {'step trace s':>13s}")
    for label, reset_s, step_s in trace_times():
        print(f"{label:34s} {reset_s:14.1f} {step_s:13.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
