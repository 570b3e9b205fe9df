"""``python -m pmx.eval policy``: run a policy bundle in CPU MuJoCo on motions and report the paper's
imitation metrics (SR, MC, FCA, RPE, RVE, WMPJPE, MJAE, PMPJPE; errors divided by MC, raw beside).

    python -m pmx.eval policy --run runs/clip_psp --motion clip.npz [--motion other.npz] --trials 20 \\
        [--seed 0] [--pushes] [--no-obs-noise] [--no-init-noise] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys

os.environ.setdefault("JAX_PLATFORMS", "cpu")   # evaluation runs on the CPU

from pmx.motion import MotionFileError, load_motion  # noqa: E402
from pmx.rl.bundle import load_bundle  # noqa: E402

COLUMNS = ("SR", "MC", "FCA", "RPE", "RVE", "WMPJPE", "MJAE", "PMPJPE")


def _fmt(v):
    return "  n/a " if v is None else f"{v:6.4f}"


def cmd_policy(args) -> int:
    from pmx.eval.rollout import CpuEvaluator, EvalSettings
    try:
        bundle = load_bundle(args.run)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    settings = EvalSettings(trials=args.trials, seed=args.seed, init_noise=not args.no_init_noise,
                            obs_noise=not args.no_obs_noise, pushes=args.pushes)
    print(f"[pmx.eval] {args.run}: policy {bundle.meta.get('policy')}, {settings.trials} trials per motion, "
          f"seed {settings.seed}, init noise {settings.init_noise}, obs noise {settings.obs_noise}, "
          f"pushes {settings.pushes}", flush=True)
    results = {"run": str(args.run), "settings": vars(args), "motions": {}}
    rows = []
    for path in args.motion:
        try:
            motion = load_motion(path, fps=args.input_fps, target_fps=50.0)
            ev = CpuEvaluator(bundle, motion, settings)
        except (MotionFileError, ValueError, FileNotFoundError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        src = motion.metadata.get("pressure_source", "file")
        print(f"[pmx.eval] {path}: {motion.num_frames} frames; contact labels from {src}", flush=True)
        out = ev.evaluate(progress=not args.quiet)
        out["summary"]["contact_labels"] = src
        results["motions"][str(path)] = out
        rows.append((str(path), out["summary"]))
    print("\n" + f"{'motion':40s} " + " ".join(f"{c:>7s}" for c in COLUMNS))
    for name, s in rows:
        print(f"{os.path.basename(name)[:40]:40s} " + " ".join(f"{_fmt(s.get(c)):>7s}" for c in COLUMNS))
    print("(errors divided by MC as in the paper; raw values in the JSON as <name>_raw)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=1, default=lambda o: o.item() if hasattr(o, "item") else str(o))
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m pmx.eval", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    pp = sub.add_parser("policy", help="evaluate a policy bundle in CPU MuJoCo")
    pp.add_argument("--run", required=True, help="run directory (with policy/) or a policy bundle folder")
    pp.add_argument("--motion", action="append", required=True, help="motion file (repeat for several)")
    pp.add_argument("--input-fps", type=float, help="frame rate of .csv motions")
    pp.add_argument("--trials", type=int, default=20)
    pp.add_argument("--seed", type=int, default=0)
    pp.add_argument("--pushes", action="store_true")
    pp.add_argument("--no-obs-noise", action="store_true")
    pp.add_argument("--no-init-noise", action="store_true")
    pp.add_argument("--json")
    pp.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    return cmd_policy(args)


if __name__ == "__main__":
    sys.exit(main())
