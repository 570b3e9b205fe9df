"""Throughput of the G1 tracking environment vs raw physics of the same scene (a benchmark, not a test).

    python -m bench.env_throughput --envs 1024 4096 8192 --steps 100 [--json OUT]
    python -m bench.env_throughput --envs 4096 --skip-raw --motion CLIP.csv --input-fps 30 \
        --compare-library ../shared/data/g1_moves          # one clip vs a motion library, one process
    python -m bench.env_throughput --envs 1024 4096 --impl jax warp   # MJX-JAX and MJX-Warp, one process
    python -m bench.env_throughput --envs 4096 8192 --impl warp --steps 200 --warmup 50 --actions zero \
        --motion CLIP.npz                                 # mjlab's protocol (bench.mjlab_throughput)

For each environment count it measures, in one process on one device:
  * raw physics: ``vmap`` of 4 ``mjx.step`` substeps (one 50 Hz control step) inside ``scan``, PD
    targets held at the default pose - the scene's own physics and nothing else;
  * the full environment: ``VecTrackingEnv.step`` (pushes, physics, observations with noise,
    rewards incl. the pressure term, terminations, auto-reset with reference-state initialisation,
    per-world randomised models) inside ``scan``, small random actions;
and prints env-steps/s (control steps x worlds per second), physics steps/s, the ratio and the
jit compile time of each program. ``--motion`` takes files, folders or globs (a motion library);
``--compare-library`` also measures the environment over that library at each environment count
and prints its env-steps/s relative to ``--motion``'s, with the device memory of both references.
``--impl`` takes one or more physics implementations (``pmx.sim.physics``: jax, warp, auto; default
auto, the faster one on this device); with two, each environment count is measured under both and a
line gives their ratio (the second's env-steps/s over the first's, raw and full env).
``--warmup N`` first runs N control steps (raw physics from the default pose, the env from its reset)
and times both programs from that state (each as calls of one program of gcd(steps, N) steps, so the
compile column holds compile + warm-up); ``--actions zero`` steps the env with zero actions (the
default pose's PD targets) instead of small random ones. With ``--steps 200 --warmup 50 --actions
zero`` this is mjlab's throughput protocol, which ``bench.mjlab_throughput`` compares against.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import platform
import time

import jax
import jax.numpy as jnp

import pmx  # noqa: F401 -- first, so pmx.warp_notice keeps mjx's Warp notice out of the output
from mujoco import mjx  # noqa: E402

from pmx.control_rate import CONTROL_FPS
from pmx.sim import physics
from pmx.motion import default_motion
from pmx.motion.library import MotionLibrary, load_library
from pmx.sim import config as env_config
from pmx.sim.commands import reference_bytes
from pmx.sim.tracking_env import TrackingEnv, VecTrackingEnv


def _time(fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    jax.block_until_ready(out)
    return time.perf_counter() - t0, out


def _rollouts(run_for, carry_of, keep, steps: int, warmup: int, state: tuple):
    """Compiles and times ``steps`` steps of ``run_for(length)``, a jitted rollout of ``length`` steps
    from ``*state``: (compile_s, run_s, the timed calls' outputs through ``keep``, the last output).

    Without a warm-up, its first call (compile + run) and a second, timed one run from ``state``. With
    ``warmup`` steps, one program of ``gcd(steps, warmup)`` steps (50 for mjlab's 50 + 200) is called
    for the warm-up (compile + run, "compile_s") and then for the timed steps from the state the warm-up
    left (``carry_of(output)`` is the next call's arguments): one compile, as without."""
    if warmup <= 0:
        run = run_for(steps)
        compile_s, _ = _time(run, *state)
        run_s, out = _time(run, *state)
        return compile_s, run_s, [keep(out)], out
    chunk = math.gcd(steps, warmup)
    run = run_for(chunk)

    def calls(state, count):
        t0 = time.perf_counter()
        kept = []
        for _ in range(count):
            out = run(*state)
            kept.append(keep(out))
            state = carry_of(out)
        jax.block_until_ready((state, kept))
        return time.perf_counter() - t0, state, kept, out

    compile_s, state, _, _ = calls(state, warmup // chunk)
    run_s, _, kept, out = calls(state, steps // chunk)
    return compile_s, run_s, kept, out


def bench_raw(env: TrackingEnv, n: int, steps: int, warmup: int = 0):
    m = env.mj_model
    model = env.mjx_model
    data = env.physics.worlds(model, n, m.key_qpos[0], ctrl=m.key_ctrl[0])

    def control_step(d, _):
        d = jax.vmap(lambda x: jax.lax.fori_loop(0, env.n_substeps, lambda _, y: mjx.step(model, y), x))(d)
        return d, None

    def run_for(length):
        return jax.jit(lambda d: jax.lax.scan(control_step, d, None, length=length)[0])

    compile_s, run_s, _, out = _rollouts(run_for, lambda d: (d,), lambda d: None, steps, warmup, (data,))
    finite = bool(jnp.isfinite(out.qpos).all())
    return compile_s, run_s, finite


def bench_env(env: TrackingEnv, n: int, steps: int, warmup: int = 0, zero_actions: bool = False):
    venv = VecTrackingEnv(env, n, jax.random.PRNGKey(1))
    params = env.initial_params()
    state = jax.jit(venv.reset)(jax.random.PRNGKey(0), params)

    def body(carry, _):
        s, key = carry
        key, k = jax.random.split(key)
        a = (jnp.zeros((n, env.action_size)) if zero_actions
             else 0.1 * jax.random.normal(k, (n, env.action_size)))
        s = venv.step(s, a, params)
        return (s, key), (s.done, s.info["nan_reset"])

    def run_for(length):
        return jax.jit(lambda s, k: jax.lax.scan(body, (s, k), None, length=length))

    key = jax.random.PRNGKey(2 if warmup <= 0 else 4)
    compile_s, run_s, kept, _ = _rollouts(run_for, lambda out: out[0], lambda out: out[1], steps, warmup,
                                          (state, key))
    done = jnp.concatenate([d for d, _ in kept])
    nan = jnp.concatenate([x for _, x in kept])
    return compile_s, run_s, float(jnp.mean(done)), float(jnp.sum(nan))


def impl_ratios(rows: list[dict], impls) -> list[dict]:
    """Per environment count measured under both of ``impls`` (first, second): the second's
    env-steps/s over the first's, raw physics and full env (None where one was not measured)."""
    first, second = impls
    out = []
    for n in dict.fromkeys(r["envs"] for r in rows):
        a = next((r for r in rows if r["envs"] == n and r["impl"] == first), None)
        b = next((r for r in rows if r["envs"] == n and r["impl"] == second), None)
        if a is None or b is None:
            continue
        ratio = {"envs": n, "impls": [first, second]}
        for key in ("raw_env_steps_per_s", "env_steps_per_s"):
            ratio[key] = b[key] / a[key] if key in a and key in b else None
        out.append(ratio)
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--envs", type=int, nargs="+", default=[1024, 4096, 8192])
    p.add_argument("--steps", type=int, default=100, help="control steps per timed rollout")
    p.add_argument("--warmup", type=int, default=0,
                   help="control steps run before the timed rollouts, which start from their state (mjlab: 50)")
    p.add_argument("--actions", choices=["random", "zero"], default="random",
                   help="the env's actions: small random ones, or zero (the default pose's targets; mjlab's)")
    p.add_argument("--motion", nargs="+", help="motion files, folders or globs (default: pmx's bundled synthetic motion)")
    p.add_argument("--input-fps", type=float, help="frame rate of .csv motions")
    p.add_argument("--compare-library", nargs="+", metavar="SPEC",
                   help="also measure the environment over this motion library (files, folders, globs)")
    p.add_argument("--policy", choices=["psp", "beyondmimic"], default="psp")
    p.add_argument("--skip-raw", action="store_true")
    p.add_argument("--iterations", type=int, help="solver iterations (default: the scene's)")
    p.add_argument("--ls-iterations", type=int, help="line-search iterations (default: the scene's)")
    p.add_argument("--impl", nargs="+", default=["auto"], choices=physics.IMPL_CHOICES,
                   help="physics implementations to measure, each in turn (default: auto, the faster one here)")
    p.add_argument("--json", help="write the results here")
    args = p.parse_args(argv)
    try:   # resolved, each once; a warp that is not installed is named here, before anything is built
        impls = list(dict.fromkeys(physics.require(i) for i in args.impl))
    except physics.PhysicsImplError as e:
        p.error(str(e))
    if len(impls) > 2:
        p.error("--impl: at most two implementations")

    motion = (load_library(args.motion, input_fps=args.input_fps) if args.motion
              else MotionLibrary.single(default_motion(), "default_motion"))
    assert abs(motion.fps - CONTROL_FPS) < 1e-6
    cfg = env_config.psp() if args.policy == "psp" else env_config.beyondmimic()
    scene = cfg.scene
    if args.iterations:
        scene = dataclasses.replace(scene, iterations=args.iterations)
    if args.ls_iterations:
        scene = dataclasses.replace(scene, ls_iterations=args.ls_iterations)
    cfg = dataclasses.replace(cfg, scene=scene)
    library = load_library(args.compare_library, input_fps=args.input_fps) if args.compare_library else None
    envs = {i: TrackingEnv(motion, dataclasses.replace(cfg, impl=i)) for i in impls}
    lib_envs = {i: TrackingEnv(library, dataclasses.replace(cfg, impl=i)) if library is not None else None
                for i in impls}
    env = envs[impls[0]]
    dev = jax.devices()[0]
    print(f"device: {dev.device_kind} ({dev.platform}), jax {jax.__version__}, host {platform.node()}")
    if "warp" in impls:
        import warp
        print(f"warp {warp.__version__}")
    print(f"scene: nv={env.mj_model.nv} contact pairs={env.mj_model.npair} "
          f"iterations={env.mj_model.opt.iterations}/{env.mj_model.opt.ls_iterations} dt={env.mj_model.opt.timestep}")
    for name, e in (("--motion", env), ("--compare-library", lib_envs[impls[0]])):
        if e is not None:
            lib = e.library
            print(f"{name}: {lib.num_clips} clip(s), {lib.durations.sum():.1f} s, {lib.frame_counts.min()}-"
                  f"{lib.max_frames} frames; reference on device {reference_bytes(e.ref) / 2 ** 20:.2f} MiB "
                  f"(padded to {lib.max_frames} frames)")
    rows = []
    header = (f"{'envs':>6} | {'impl':>4} | {'raw env-steps/s':>15} | {'env env-steps/s':>15} | {'ratio':>5} | "
              f"{'phys steps/s':>12} | {'compile raw/env s':>17} | done/nan")
    print(header)
    print("-" * len(header))
    for n in args.envs:
        for impl in impls:
            env, lib_env = envs[impl], lib_envs[impl]
            row = {"envs": n, "impl": impl, "steps": args.steps}
            if not args.skip_raw:
                c, t, finite = bench_raw(env, n, args.steps, args.warmup)
                row.update(raw_compile_s=c, raw_env_steps_per_s=n * args.steps / t, raw_finite=finite)
            c, t, done_frac, nans = bench_env(env, n, args.steps, args.warmup, args.actions == "zero")
            row.update(env_compile_s=c, env_steps_per_s=n * args.steps / t, done_fraction=done_frac, nan_resets=nans)
            raw = row.get("raw_env_steps_per_s", float("nan"))
            row["ratio"] = row["env_steps_per_s"] / raw if raw == raw else None
            rows.append(row)
            print(f"{n:>6} | {impl:>4} | {raw:>15,.0f} | {row['env_steps_per_s']:>15,.0f} | "
                  f"{row['ratio'] or float('nan'):>5.2f} | {raw * env.n_substeps:>12,.0f} | "
                  f"{row.get('raw_compile_s', float('nan')):>7.1f} / {c:>7.1f} | {done_frac:.3f}/{nans:.0f}", flush=True)
            if lib_env is not None:
                c, t, done_frac, nans = bench_env(lib_env, n, args.steps)
                row.update(library_compile_s=c, library_env_steps_per_s=n * args.steps / t,
                           library_clips=lib_env.num_clips, library_reference_bytes=reference_bytes(lib_env.ref),
                           library_done_fraction=done_frac, library_nan_resets=nans)
                row["library_ratio"] = row["library_env_steps_per_s"] / row["env_steps_per_s"]
                print(f"{'':>6}   library of {lib_env.num_clips} clips: {row['library_env_steps_per_s']:>12,.0f} "
                      f"env-steps/s = {row['library_ratio']:.3f} x the single reference (compile {c:.1f} s, "
                      f"done/nan {done_frac:.3f}/{nans:.0f})", flush=True)
        if len(impls) == 2:
            for r in impl_ratios([r for r in rows if r["envs"] == n], impls):
                raw_ratio = f"{r['raw_env_steps_per_s']:.3f}" if r["raw_env_steps_per_s"] is not None else "n/a"
                print(f"{'':>6}   {impls[1]} / {impls[0]} at {n} worlds: env {r['env_steps_per_s']:.3f}, "
                      f"raw {raw_ratio}", flush=True)
        if args.json:   # after each env count, so that a run cut short keeps the counts it measured
            m = env.mj_model
            with open(args.json, "w") as f:
                json.dump({"device": dev.device_kind, "jax": jax.__version__, "impls": impls,
                           "reference_bytes": reference_bytes(env.ref), "rows": rows,
                           "impl_ratios": impl_ratios(rows, impls) if len(impls) == 2 else [],
                           "protocol": {"steps": args.steps, "warmup": args.warmup, "actions": args.actions},
                           "substeps": env.n_substeps, "motion": args.motion,
                           "sim": {"timestep": m.opt.timestep, "iterations": m.opt.iterations,
                                   "ls_iterations": m.opt.ls_iterations}}, f, indent=1)


if __name__ == "__main__":
    main()
