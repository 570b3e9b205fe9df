"""Where a training iteration's time goes, and its env-steps/s against the environment's (a benchmark).

    python -m bench.iteration_ratio --envs 4096 --iterations 20 [--policy psp] [--impl auto] [--json OUT]
    python -m bench.iteration_ratio --envs 64 --iterations 3 --hidden 64 --impl jax   # a CPU check
    python -m bench.iteration_ratio --envs 4096 --profile OUT/profile   # also a jax.profiler trace

The trainer is the one ``pmx.train_policy`` builds (``build``, the command's own flags after ``--``
are passed on: ``-- --advantage brax``), on the default motion or ``--motion``. In one process on
one device it times, each program compiled first and timed over ``--iterations`` calls:

  * env: ``bench.env_throughput``'s full environment (``VecTrackingEnv.step`` in ``scan``, small
    random actions) for ``unroll_length`` steps per call: the environment's own env-steps/s;
  * rollout: the trainer's acting rollout (the policy and critic acting, the environment stepping);
  * update: the PPO epochs over one stored rollout (``Trainer._sgd``);
  * iteration, pipelined: ``Trainer.iteration`` as ``pmx.train_policy`` calls it (the next one
    dispatched before the metrics of the last are read);
  * iteration, host sync: the same with the metrics read after each one (the loop before issue 34).

It prints milliseconds per iteration of each piece, the rest of the iteration (curriculum, sampling
statistics, normaliser, metrics: the iteration less rollout and update), env-steps/s, and the ratio
of the pipelined iteration's env-steps/s to the environment's, which issue 34 wants at >= 0.9 on the
GPU. Figures are this machine's; the JSON row names it. ``--profile DIR`` also records one
pipelined iteration with ``jax.profiler`` into DIR (a Perfetto trace, ``perfetto_trace.json.gz``,
that ui.perfetto.dev opens, beside TensorBoard's ``*.xplane.pb``): which kernels the rest of the iteration
spends its time in. The trace is taken after the row is printed and written, so a failing trace
(an H100 run of MJX-Warp under the profiler failed with a CUDA launch failure, 2026-12-23) leaves
the timings.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
import json
import platform
import time

import jax
import jax.numpy as jnp

import pmx  # noqa: F401 -- first, so pmx.warp_notice keeps mjx's Warp notice out of the output
from bench.env_throughput import bench_env
from pmx import train_policy
from pmx.rl.train import Trainer


def _timed(fn, calls: int) -> float:
    """Seconds per call of ``fn()`` (already compiled), the calls dispatched back to back."""
    t0 = time.perf_counter()
    out = None
    for _ in range(calls):
        out = fn()
    jax.block_until_ready(out)
    return (time.perf_counter() - t0) / calls


def measure(trainer: Trainer, iterations: int) -> tuple[dict, Callable]:
    """The row of timings, and the pipelined iteration (to trace one more after the row is out)."""
    ts = trainer.init()
    n, t = trainer.cfg.num_envs, trainer.cfg.unroll_length
    key = jax.random.PRNGKey(7)
    rollout = jax.jit(trainer._rollout)
    sgd = jax.jit(trainer._sgd)
    t0 = time.perf_counter()
    _, data, _ = jax.block_until_ready(rollout(ts, key))
    compile_rollout = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(sgd(ts, data, key))
    compile_sgd = time.perf_counter() - t0
    t0 = time.perf_counter()
    ts, _ = jax.block_until_ready(trainer.iteration(ts))   # compiles the iteration
    compile_iteration = time.perf_counter() - t0
    ts, _ = jax.block_until_ready(trainer.iteration(ts))

    rollout_s = _timed(lambda: rollout(ts, key), iterations)
    sgd_s = _timed(lambda: sgd(ts, data, key), iterations)

    state = {"ts": ts, "last": None}

    def pipelined():   # as pmx.train_policy's loop: this one dispatched, then the last one's metrics read
        state["ts"], metrics = trainer.iteration(state["ts"])
        if state["last"] is not None:
            jax.device_get(state["last"])
        state["last"] = metrics
        return metrics

    def synced():
        state["ts"], metrics = trainer.iteration(state["ts"])
        return jax.device_get(metrics)

    iteration_s = _timed(pipelined, iterations)
    synced_s = _timed(synced, iterations)

    env_compile, env_run, _, _ = bench_env(trainer.env, n, t * iterations)
    env_s = env_run / iterations
    steps = n * t
    row = {"envs": n, "unroll_length": t, "iterations": iterations, "impl": trainer.env.impl,
           "advantage": trainer.cfg.advantage, "policy_hidden": list(trainer.cfg.policy_hidden),
           "value_hidden": list(trainer.cfg.value_hidden),
           "ms": {"env": 1e3 * env_s, "rollout": 1e3 * rollout_s, "update": 1e3 * sgd_s,
                  "iteration": 1e3 * iteration_s, "iteration_host_sync": 1e3 * synced_s,
                  "rest": 1e3 * (iteration_s - rollout_s - sgd_s)},
           "env_steps_per_s": {"env": steps / env_s, "rollout": steps / rollout_s, "iteration": steps / iteration_s,
                               "iteration_host_sync": steps / synced_s},
           "ratio_iteration_to_env": env_s / iteration_s, "ratio_host_sync_to_env": env_s / synced_s,
           "compile_s": {"env": env_compile, "rollout": compile_rollout, "update": compile_sgd,
                         "iteration": compile_iteration},
           "device": str(jax.devices()[0].device_kind), "backend": jax.default_backend(),
           "machine": platform.processor() or platform.machine(), "jax": jax.__version__}
    return row, pipelined


def report(row: dict) -> str:
    ms, sps = row["ms"], row["env_steps_per_s"]
    lines = [f"{row['envs']} worlds x {row['unroll_length']} steps, impl {row['impl']}, advantage {row['advantage']}, "
             f"{row['device']} ({row['backend']}), {row['iterations']} timed calls each",
             f"{'piece':<28}{'ms / iteration':>16}{'env-steps/s':>14}"]
    for name, label in (("env", "env (random actions)"), ("rollout", "rollout (policy acting)"),
                        ("update", "PPO update"), ("rest", "rest of the iteration"),
                        ("iteration", "iteration, pipelined"), ("iteration_host_sync", "iteration, host sync")):
        rate = f"{sps[name]:>14,.0f}" if name in sps else f"{'':>14}"
        lines.append(f"{label:<28}{ms[name]:>16.2f}{rate}")
    if ms["rest"] < 0:
        lines.append("(the rest is negative: the rollout and the update, each timed as a program of its own, took "
                     "longer than the whole iteration's one program, so here their difference is not the rest's cost)")
    lines.append(f"iteration / env env-steps/s: {row['ratio_iteration_to_env']:.3f} pipelined, "
                 f"{row['ratio_host_sync_to_env']:.3f} with a host sync per iteration (issue 34 wants >= 0.9)")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--envs", type=int, default=4096)
    p.add_argument("--iterations", type=int, default=20, help="timed calls of each program")
    p.add_argument("--policy", default="psp", choices=("psp", "beyondmimic", "pbhc"))
    p.add_argument("--impl", default="auto", help="physics implementation (pmx.sim.physics: jax, warp, auto)")
    p.add_argument("--motion", nargs="*", default=None, help="motion files (default: the bundled default motion)")
    p.add_argument("--hidden", type=int, default=None, help="one width for every layer of both networks (CPU checks)")
    p.add_argument("--json", default=None, help="also write the row to this file")
    p.add_argument("--profile", default=None, help="also trace one iteration with jax.profiler into this folder")
    p.add_argument("train_flags", nargs="*", help="after --: further pmx.train_policy flags")
    a = p.parse_args(argv)
    if a.envs < 1 or a.iterations < 1:
        p.error("--envs and --iterations must be at least 1")
    flags = ["--policy", a.policy, "--num-envs", str(a.envs), "--impl", a.impl, "--out", "/nonexistent/bench"]
    if a.motion:
        flags += ["--motion", *a.motion]
    if a.hidden:
        flags += ["--policy-hidden", *[str(a.hidden)] * 3, "--value-hidden", *[str(a.hidden)] * 3]
    args = train_policy.parse_args(flags + a.train_flags)
    _, _, env, ppo, ccfg = train_policy.build(args)
    row, pipelined = measure(Trainer(env, ppo, ccfg), a.iterations)
    print(report(row), flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(row, f, indent=1)
    if a.profile:   # after the row is out: on an H100 a traced MJX-Warp iteration failed with a CUDA launch
        # failure (experiments/results/iteration_ratio_h100/), which must not take the timings with it
        with jax.profiler.trace(a.profile, create_perfetto_trace=True):
            jax.block_until_ready(pipelined())
        print(f"traced one pipelined iteration into {a.profile}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
