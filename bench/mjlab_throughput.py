"""mjlab 1.6.0's G1 tracking environment by mjlab's own throughput protocol, to set beside pmx's (issue 34).

    # mjlab, in a process of its own (its mujoco 3.11 off pmx's path; bench/gpu_run.sh bench-mjlab does all three)
    MUJOCO_GL=disable PYTHONPATH=/tmp/mjlab_site:$PWD python3 -m bench.mjlab_throughput run \\
        --envs 4096 8192 --motion CLIP.npz --json mjlab.json
    # pmx, by the same protocol
    python3 -m bench.env_throughput --impl warp --envs 4096 8192 --steps 200 --warmup 50 --actions zero \\
        --motion CLIP.npz --json pmx.json
    # the two in one table (and --json)
    python3 -m bench.mjlab_throughput compare pmx.json mjlab.json [--json both.json]

``run`` builds mjlab's env from ``unitree_g1_flat_tracking_env_cfg()`` with ``scene.num_envs`` worlds and
``commands["motion"].motion_file`` = CLIP (a pmx npz: its keys are mjlab's, its 30 bodies and 29 joints
in the order of mjlab's G1, which ``run`` checks against the built robot), as
``ManagerBasedRlEnv(cfg=cfg, device=...)``, and measures it as mjlab's
``scripts/benchmarks/measure_throughput.py`` does: ``env.reset()``, 50 ``env.step`` with zero actions
(warm-up), raw physics (200 x decimation ``env.sim.step()``), ``env.reset()``, then 200 timed
``env.step`` with zero actions, the device synchronised around each timed loop.

The rates, the same for both stacks:
  * ``env_steps_per_s``: worlds x env steps per second of the full environment step;
  * ``physics_steps_per_s``: the physics steps inside it, ``env_steps_per_s`` x decimation (4 for both);
  * ``raw_env_steps_per_s``: raw physics alone, in env steps (decimation physics steps each) per second:
    what mjlab's report calls "Physics SPS" (its nightly: 249.0k env / 728.5k physics at 4096 worlds on an
    RTX 5090) and pmx's ``bench.env_throughput`` calls "raw env-steps/s";
  * ``raw_physics_steps_per_s``: ``raw_env_steps_per_s`` x decimation (pmx's "phys steps/s").

The arithmetic (``rates``, ``clip_summary``, ``compare``, ``format_table``) imports neither mjlab nor pmx's
simulator, so the tests run it without either.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time

MJLAB_TASK = "unitree_g1_flat_tracking_env_cfg"   # mjlab.tasks.tracking.config.g1.env_cfgs
PROTOCOL = {"steps": 200, "warmup": 50, "actions": "zero"}   # mjlab's measure_throughput.py
CLIP_JOINTS = 29
CLIP_BODIES = 30          # mjlab's G1 (world excluded); the npz's bodies are indexed by mjlab's body ids
MOTION_KEYS = ("joint_pos", "joint_vel", "body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w")


# ------------------------------------------------------------------------------------------ arithmetic
def rates(envs: int, steps: int, decimation: int, env_s: float, raw_s: float | None = None) -> dict:
    """The four rates of one measurement: ``steps`` env steps of ``envs`` worlds in ``env_s`` seconds,
    and raw physics of ``steps`` x ``decimation`` physics steps in ``raw_s`` seconds (None: not measured)."""
    out = {"env_steps_per_s": envs * steps / env_s}
    out["physics_steps_per_s"] = out["env_steps_per_s"] * decimation
    if raw_s is not None:
        out["raw_env_steps_per_s"] = envs * steps / raw_s
        out["raw_physics_steps_per_s"] = out["raw_env_steps_per_s"] * decimation
    return out


def clip_summary(arrays, fps: float | None = None) -> dict:
    """Checks that ``arrays`` (an npz's) is a clip mjlab's ``MotionLoader`` reads for the G1: its six keys,
    (T, 29) joints, (T, 30, 3 or 4) bodies, unit w-x-y-z quaternions; ``fps`` (the npz's, if any) must be
    mjlab's control rate, one frame per env step. Returns {frames, fps, body_names, joint_names}
    (names None where the npz has none); ValueError names what is off."""
    import numpy as np

    missing = [k for k in MOTION_KEYS if k not in arrays]
    if missing:
        raise ValueError(f"the clip lacks {', '.join(missing)} (mjlab reads {', '.join(MOTION_KEYS)})")
    t = arrays["joint_pos"].shape[0]
    want = {"joint_pos": (t, CLIP_JOINTS), "joint_vel": (t, CLIP_JOINTS), "body_pos_w": (t, CLIP_BODIES, 3),
            "body_quat_w": (t, CLIP_BODIES, 4), "body_lin_vel_w": (t, CLIP_BODIES, 3),
            "body_ang_vel_w": (t, CLIP_BODIES, 3)}
    for k, shape in want.items():
        if tuple(arrays[k].shape) != shape:
            raise ValueError(f"{k} has shape {tuple(arrays[k].shape)}, mjlab's G1 needs {shape}")
    norm = np.linalg.norm(np.asarray(arrays["body_quat_w"], dtype=np.float64), axis=-1)
    if not np.allclose(norm, 1.0, atol=1e-3):
        raise ValueError(f"body_quat_w is not unit quaternions (norms {norm.min():.4f}-{norm.max():.4f})")
    if "fps" in arrays:
        stored = float(np.asarray(arrays["fps"]).reshape(-1)[0])
        if fps is not None and abs(stored - fps) > 1e-6:
            raise ValueError(f"the clip is at {stored:g} fps, mjlab's env steps at {fps:g} Hz: "
                             f"convert it with `python -m pmx.motion convert IN --out OUT.npz --fps {fps:g}`")
        fps = stored
    names = {k: [str(x) for x in arrays[k]] if k in arrays else None for k in ("body_names", "joint_names")}
    return {"frames": int(t), "fps": fps, **names}


def check_names(clip: dict, body_names, joint_names) -> None:
    """The clip's body and joint names (where it has them) in the built robot's order."""
    for key, robot in (("body_names", body_names), ("joint_names", joint_names)):
        if clip[key] is not None and list(clip[key]) != list(robot):
            raise ValueError(f"the clip's {key} are not in mjlab's order: {clip[key]} vs {list(robot)}")


def stack_rows(result: dict, stack: str) -> list[dict]:
    """One JSON's rows as {stack, envs, the four rates, decimation, done_fraction}: mjlab's as ``run``
    writes them, pmx's from ``bench.env_throughput --json`` (its ``substeps`` is the decimation)."""
    out = []
    for r in result["rows"]:
        if "error" in r:
            out.append({"stack": stack, "envs": r["envs"], "error": r["error"]})
            continue
        dec = r.get("decimation", result.get("substeps"))
        row = {"stack": stack, "envs": r["envs"], "decimation": dec, "impl": r.get("impl"),
               "env_steps_per_s": r["env_steps_per_s"], "physics_steps_per_s": r["env_steps_per_s"] * dec}
        if r.get("raw_env_steps_per_s") is not None:
            row["raw_env_steps_per_s"] = r["raw_env_steps_per_s"]
            row["raw_physics_steps_per_s"] = r["raw_env_steps_per_s"] * dec
        row["done_fraction"] = r.get("done_fraction")
        out.append(row)
    return out


RATE_KEYS = ("env_steps_per_s", "physics_steps_per_s", "raw_env_steps_per_s", "raw_physics_steps_per_s")


def compare(pmx: dict, mjlab: dict) -> dict:
    """Both stacks' rows and, per world count measured by both, pmx's rates over mjlab's."""
    rows = stack_rows(pmx, "pmx") + stack_rows(mjlab, "mjlab")
    ratios = []
    for n in sorted({r["envs"] for r in rows}):
        a = next((r for r in rows if r["stack"] == "pmx" and r["envs"] == n and "error" not in r), None)
        b = next((r for r in rows if r["stack"] == "mjlab" and r["envs"] == n and "error" not in r), None)
        if a is None or b is None:
            continue
        ratios.append({"envs": n, **{k: a[k] / b[k] if k in a and k in b else None for k in RATE_KEYS}})
    return {"rows": sorted(rows, key=lambda r: (r["envs"], r["stack"] != "pmx")), "pmx_over_mjlab": ratios,
            "protocol": {"pmx": pmx.get("protocol"), "mjlab": mjlab.get("protocol")},
            "device": {"pmx": pmx.get("device"), "mjlab": mjlab.get("device")},
            "sim": {"pmx": pmx.get("sim"), "mjlab": mjlab.get("sim")},
            "versions": {"pmx": {"jax": pmx.get("jax")}, "mjlab": mjlab.get("versions")}}


def _fmt(x, width: int, digits: int = 0) -> str:
    return f"{'n/a':>{width}}" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:>{width},.{digits}f}"


def format_table(both: dict) -> str:
    head = (f"{'worlds':>6} | {'stack':>5} | {'env-steps/s':>11} | {'physics steps/s':>15} | "
            f"{'raw env-steps/s':>15} | {'raw phys steps/s':>16} | done")
    lines = [head, "-" * len(head)]
    for r in both["rows"]:
        if "error" in r:
            lines.append(f"{r['envs']:>6} | {r['stack']:>5} | error: {r['error']}")
            continue
        lines.append(f"{r['envs']:>6} | {r['stack']:>5} | {_fmt(r['env_steps_per_s'], 11)} | "
                     f"{_fmt(r['physics_steps_per_s'], 15)} | {_fmt(r.get('raw_env_steps_per_s'), 15)} | "
                     f"{_fmt(r.get('raw_physics_steps_per_s'), 16)} | {_fmt(r.get('done_fraction'), 4, 3)}")
    for q in both["pmx_over_mjlab"]:
        lines.append(f"{q['envs']:>6}   pmx / mjlab: env {_fmt(q['env_steps_per_s'], 5, 3)}, "
                     f"raw physics {_fmt(q['raw_env_steps_per_s'], 5, 3)}")
    lines.append("env-steps/s: worlds x control steps / s of the full env step; physics steps/s: that x decimation;")
    lines.append("raw: physics alone (mjlab's \"Physics SPS\" is raw env-steps/s); done: the fraction of the timed "
                 "world-steps that ended an episode")
    for stack in ("pmx", "mjlab"):
        lines.append(f"{stack}: device {both['device'][stack]}, protocol {both['protocol'][stack]}, "
                     f"sim {both['sim'][stack]}")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------ mjlab
def _sync(device: str) -> None:
    import torch
    import warp as wp

    if device.startswith("cuda"):
        torch.cuda.synchronize()
    wp.synchronize()


def measure(env, steps: int, warmup: int) -> dict:
    """mjlab's protocol on a built ``ManagerBasedRlEnv``: seconds of the raw physics and of the env loop."""
    import torch

    device = str(env.device)
    action = torch.zeros(env.num_envs, sum(env.action_manager.action_term_dim), device=env.device)
    env.reset()
    for _ in range(warmup):
        env.step(action)
    _sync(device)
    t0 = time.perf_counter()
    for _ in range(steps * env.cfg.decimation):
        env.sim.step()
    _sync(device)
    raw_s = time.perf_counter() - t0
    env.reset()
    _sync(device)
    done = torch.zeros((), device=env.device)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(action)
        done += (terminated | truncated).sum()   # on the device: no sync inside the timed loop
    _sync(device)
    env_s = time.perf_counter() - t0
    return {"raw_s": raw_s, "env_s": env_s, "done_fraction": float(done) / (steps * env.num_envs)}


def _versions() -> dict:
    from importlib.metadata import version

    out = {"python": platform.python_version()}
    for name in ("mjlab", "mujoco", "mujoco-warp", "warp-lang", "torch"):
        try:
            out[name] = version(name)
        except Exception as e:   # noqa: BLE001 -- recorded, not fatal
            out[name] = f"? ({type(e).__name__})"
    return out


def run(args) -> int:
    import numpy as np
    import mujoco
    import torch

    import mjlab.tasks  # noqa: F401 -- as mjlab's own benchmark: registers (imports) every task
    from mjlab.envs import ManagerBasedRlEnv
    from mjlab.tasks.tracking.config.g1 import env_cfgs

    with np.load(args.motion) as f:
        arrays = {k: f[k] for k in f.files}
    device = args.device
    gpu = torch.cuda.get_device_name(0) if device.startswith("cuda") else platform.processor() or "cpu"
    out = {"stack": "mjlab", "task": MJLAB_TASK, "device": gpu, "versions": _versions(), "motion": args.motion,
           "protocol": {"steps": args.steps, "warmup": args.warmup, "actions": "zero"}, "rows": []}
    print(f"mjlab {out['versions']['mjlab']} on {gpu} ({device}): {out['versions']}", flush=True)
    for n in args.envs:
        t0 = time.perf_counter()
        try:
            cfg = getattr(env_cfgs, MJLAB_TASK)()
            cfg.scene.num_envs = n
            cfg.commands["motion"].motion_file = args.motion
            env = ManagerBasedRlEnv(cfg=cfg, device=device)
            clip = clip_summary(arrays, fps=1.0 / env.step_dt)
            robot = env.scene["robot"]
            check_names(clip, robot.body_names, robot.joint_names)
            build_s = time.perf_counter() - t0
            m = env.sim.mj_model
            out["sim"] = {"timestep": m.opt.timestep, "iterations": m.opt.iterations,
                          "ls_iterations": m.opt.ls_iterations, "decimation": env.cfg.decimation,
                          "nconmax": cfg.sim.nconmax, "njmax": cfg.sim.njmax,
                          "cone": str(mujoco.mjtCone(m.opt.cone)), "cuda_graph": bool(env.sim.use_cuda_graph)}
            out["clip"] = {"frames": clip["frames"], "fps": clip["fps"]}
            t = measure(env, args.steps, args.warmup)
            row = {"envs": n, "steps": args.steps, "decimation": env.cfg.decimation, "build_s": build_s, **t,
                   **rates(n, args.steps, env.cfg.decimation, t["env_s"], t["raw_s"])}
            env.close()
            del env
        except Exception as e:   # noqa: BLE001 -- one world count's failure (memory, say) is recorded
            row = {"envs": n, "error": f"{type(e).__name__}: {e}"}
        if device.startswith("cuda"):
            torch.cuda.empty_cache()
        out["rows"].append(row)
        if "error" in row:
            print(f"{n:>6} worlds: {row['error']}", flush=True)
        else:
            print(f"{n:>6} worlds: env {row['env_steps_per_s']:,.0f} env-steps/s "
                  f"({row['physics_steps_per_s']:,.0f} physics steps/s), raw physics "
                  f"{row['raw_env_steps_per_s']:,.0f} env-steps/s ({row['raw_physics_steps_per_s']:,.0f} "
                  f"physics steps/s); built in {row['build_s']:.1f} s, done {row['done_fraction']:.4f}", flush=True)
        if args.json:   # after each world count: a run cut short keeps what it measured
            with open(args.json, "w") as f:
                json.dump(out, f, indent=1)
    return 1 if any("error" in r for r in out["rows"]) else 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="measure mjlab's G1 tracking env (needs mjlab: bench/pack_mjlab_site.sh)")
    r.add_argument("--envs", type=int, nargs="+", default=[4096, 8192])
    r.add_argument("--motion", required=True, help="the clip, an npz in mjlab's layout (pmx's npz is)")
    r.add_argument("--steps", type=int, default=PROTOCOL["steps"])
    r.add_argument("--warmup", type=int, default=PROTOCOL["warmup"])
    r.add_argument("--device", default="cuda:0")
    r.add_argument("--json")
    c = sub.add_parser("compare", help="pmx's and mjlab's JSON in one table")
    c.add_argument("pmx", help="bench.env_throughput --json")
    c.add_argument("mjlab", help="bench.mjlab_throughput run --json")
    c.add_argument("--json")
    args = p.parse_args(argv)
    if args.cmd == "run":
        return run(args)
    with open(args.pmx) as f, open(args.mjlab) as g:
        both = compare(json.load(f), json.load(g))
    print(format_table(both))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(both, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
