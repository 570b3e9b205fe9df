"""MJX's two implementations of the G1 train scene side by side: raw physics throughput and a
rollout's agreement with CPU MuJoCo (a benchmark and a probe, not a test).

    python -m bench.mjx_impl --impl jax warp --envs 16 64 --steps 20      # throughput
    python -m bench.mjx_impl --impl jax warp --parity --worlds 4 --parity-steps 50
    python -m bench.mjx_impl --impl jax warp --env --envs 16 64 --steps 20  # the full tracking env

``--impl warp`` needs NVIDIA Warp (``pip install warp-lang==1.18.0``, pmx's ``warp`` extra; MJX
3.17 carries its own copy of MuJoCo Warp, the ``mujoco-warp`` wheel is not imported) and runs on
the default JAX device: a CUDA GPU when JAX has one, else the CPU (Warp's LLVM CPU kernels). The
models and data of both implementations come from ``pmx.sim.physics``, as the env's do.

Throughput is measured as ``bench.env_throughput``'s raw physics: ``vmap`` of ``n_substeps``
``mjx.step`` calls (one 50 Hz control step) inside ``scan``, PD targets held at the default pose,
from the ``default`` keyframe; it prints physics steps/s and env-steps/s (control steps x worlds
per second) after the jit compile. The parity check steps ``--worlds`` identical worlds
``--parity-steps`` physics steps under each implementation and ``mujoco.mj_step`` (float64),
from the keyframe with a fixed small root velocity, and prints the largest difference from CPU
MuJoCo of the root position, the joint angles, the two feet's touch forces and o_R (the env's
deadband and k), plus the spread between worlds of one implementation. ``--env`` times the whole
tracking environment instead (``bench.env_throughput``'s ``bench_env``: the psp config with
randomised models, pushes and auto-resets), pmx's env under ``EnvConfig.impl``.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

import pmx  # noqa: F401 -- first, so pmx.warp_notice keeps mjx's Warp notice out of the output
from mujoco import mjx  # noqa: E402

from pmx.g1 import constants as g1
from pmx.g1 import scene as g1_scene
from pmx.motion import default_motion
from pmx.motion.library import MotionLibrary
from pmx.sim import config as env_config
from pmx.sim.config import EnvConfig, PressureConfig
from pmx.sim.physics import Physics
from pmx.sim.quantities import robot_pressure
from pmx.sim.tracking_env import TrackingEnv

# a fixed push so that the parity rollout moves (root linear and angular velocity, world frame)
PARITY_QVEL0 = np.array([0.15, -0.1, 0.0, 0.2, 0.3, -0.1])


def _time(fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    jax.block_until_ready(out)
    return time.perf_counter() - t0, out


def throughput(m, impl: str, n: int, steps: int, n_substeps: int, repeats: int = 2) -> dict:
    phys = Physics.of(m, impl)
    mx = phys.put_model()
    data = phys.worlds(mx, n, m.key_qpos[0], np.zeros(m.nv), m.key_ctrl[0])

    def control_step(d, _):
        d = jax.vmap(lambda x: jax.lax.fori_loop(0, n_substeps, lambda _, y: mjx.step(mx, y), x),
                     in_axes=0)(d)
        return d, None

    run = jax.jit(lambda d: jax.lax.scan(control_step, d, None, length=steps)[0])
    compile_s, out = _time(run, data)
    run_s = min(_time(run, data)[0] for _ in range(repeats))
    return {"impl": impl, "envs": n, "control_steps": steps, "n_substeps": n_substeps,
            "compile_s": round(compile_s, 2), "run_s": round(run_s, 3),
            "physics_steps_per_s": round(n * steps * n_substeps / run_s, 1),
            "env_steps_per_s": round(n * steps / run_s, 1),
            "finite": bool(jnp.isfinite(out.qpos).all())}


def _quantities(qpos, sensordata, touch_adr, pc: PressureConfig):
    """Root position, joint angles, touch forces [left, right] and o_R of (T, ...) arrays."""
    touch = sensordata[:, touch_adr]
    o_r = np.array([float(robot_pressure(t, pc.contact_force, pc.k)[0]) for t in touch])
    return {"root_pos": qpos[:, :3], "joint_pos": qpos[:, 7:], "foot_force": touch, "o_R": o_r}


def parity(m, impls, worlds: int, steps: int) -> dict:
    touch_adr = np.array([m.sensor(n).adr[0] for n in g1.TOUCH_SENSORS])
    pc = EnvConfig().pressure
    qvel0 = np.zeros(m.nv)
    qvel0[:6] = PARITY_QVEL0

    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    d.qvel[:] = qvel0
    qs, ss = [], []
    for _ in range(steps):
        mujoco.mj_step(m, d)
        qs.append(d.qpos.copy())
        ss.append(d.sensordata.copy())
    ref = _quantities(np.array(qs), np.array(ss), touch_adr, pc)

    out = {"worlds": worlds, "physics_steps": steps, "cpu_final": {
        "root_pos": ref["root_pos"][-1].round(5).tolist(), "foot_force": ref["foot_force"][-1].round(3).tolist(),
        "o_R": round(float(ref["o_R"][-1]), 5)}, "impls": {}}
    for impl in impls:
        phys = Physics.of(m, impl)
        mx = phys.put_model()
        data = phys.worlds(mx, worlds, m.key_qpos[0], qvel0, m.key_ctrl[0])
        def roll(dd):
            def body(x, _):
                x = jax.vmap(mjx.step, in_axes=(None, 0))(mx, x)
                return x, (x.qpos, x.sensordata)
            return jax.lax.scan(body, dd, None, length=steps)[1]

        compile_s, (qpos, sens) = _time(jax.jit(roll), data)
        qpos, sens = np.asarray(qpos, np.float64), np.asarray(sens, np.float64)   # (T, W, ...)
        res = {"compile_plus_run_s": round(compile_s, 2)}
        worst = {k: 0.0 for k in ref}
        spread = {k: 0.0 for k in ref}
        first = None
        for w in range(worlds):
            q = _quantities(qpos[:, w], sens[:, w], touch_adr, pc)
            for k in ref:
                worst[k] = max(worst[k], float(np.max(np.abs(q[k] - ref[k]))))
                if first is not None:
                    spread[k] = max(spread[k], float(np.max(np.abs(q[k] - first[k]))))
            first = q if first is None else first
        res["max_abs_diff_vs_cpu"] = {k: float(f"{v:.3g}") for k, v in worst.items()}
        res["max_abs_spread_between_worlds"] = {k: float(f"{v:.3g}") for k, v in spread.items()}
        res["final"] = {"root_pos": first["root_pos"][-1].round(5).tolist(),
                        "foot_force": first["foot_force"][-1].round(3).tolist(),
                        "o_R": round(float(first["o_R"][-1]), 5)}
        out["impls"][impl] = res
    return out


def env_throughput(impl: str, n: int, steps: int) -> dict:
    from bench.env_throughput import bench_env
    motion = MotionLibrary.single(default_motion(), "default_motion")
    env = TrackingEnv(motion, dataclasses.replace(env_config.psp(), impl=impl))
    compile_s, run_s, done_frac, nans = bench_env(env, n, steps)
    return {"impl": impl, "envs": n, "control_steps": steps, "mode": "env", "compile_s": round(compile_s, 2),
            "run_s": round(run_s, 3), "env_steps_per_s": round(n * steps / run_s, 1),
            "done_fraction": round(done_frac, 4), "nan_resets": nans}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--impl", nargs="+", default=["jax", "warp"], choices=["jax", "warp"])
    p.add_argument("--envs", type=int, nargs="+", default=[16, 64])
    p.add_argument("--steps", type=int, default=20, help="control steps per timed run")
    p.add_argument("--parity", action="store_true", help="run the parity check instead of the throughput")
    p.add_argument("--env", action="store_true", help="time the full tracking env instead of raw physics")
    p.add_argument("--worlds", type=int, default=4)
    p.add_argument("--parity-steps", type=int, default=50, help="physics steps of the parity rollout")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)

    m = g1_scene.load_model("train")
    n_substeps = EnvConfig().n_substeps
    dev = jax.devices()[0]
    header = {"device": f"{dev.platform}:{dev.device_kind}", "cpu": platform.processor() or platform.machine(),
              "jax": jax.__version__, "mujoco": mujoco.__version__}
    try:
        import warp as wp
        header["warp"] = wp.__version__
    except ImportError:
        header["warp"] = None
    print(json.dumps(header), flush=True)
    rows = []
    if args.parity:
        res = parity(m, args.impl, args.worlds, args.parity_steps)
        print(json.dumps(res, indent=1), flush=True)
        rows.append(res)
    else:
        for n in args.envs:
            for impl in args.impl:
                r = (env_throughput(impl, n, args.steps) if args.env
                     else throughput(m, impl, n, args.steps, n_substeps))
                print(json.dumps(r), flush=True)
                rows.append(r)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"header": header, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
