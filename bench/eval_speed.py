"""Speed of the CPU evaluation (a benchmark, not a test): N trials of a motion of D seconds with the
hand-built reference-following bundle (pmx.eval.reference_bundle), every trial run to the end of the
motion (no stop at falls), observation and initial-state noise on.

    python -m bench.eval_speed [--trials N] [--seconds D]   (defaults: --help)
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--trials", type=int, default=20)
    p.add_argument("--seconds", type=float, default=10.0)
    args = p.parse_args(argv)
    from pmx.eval.reference_bundle import reference_following_bundle
    from pmx.eval.rollout import CpuEvaluator, EvalSettings
    from pmx.motion import default_motion
    with tempfile.TemporaryDirectory() as tmp:
        bundle, _ = reference_following_bundle(Path(tmp) / "policy")
    motion = default_motion(duration=args.seconds)
    t0 = time.perf_counter()
    ev = CpuEvaluator(bundle, motion, EvalSettings(trials=args.trials, stop_on_fall=False))
    t_setup = time.perf_counter() - t0
    out = ev.evaluate(progress=False)
    steps = sum(t["n_completed"] for t in out["trials"])
    total = time.perf_counter() - t0
    print(f"{args.trials} trials x {args.seconds:g} s motion ({motion.num_frames} frames): "
          f"{total:.1f} s total ({t_setup:.1f} s set-up and compile, {out['summary']['seconds']:.1f} s trials, "
          f"{steps / out['summary']['seconds']:.0f} control steps/s, {steps} steps)")


if __name__ == "__main__":
    main()
