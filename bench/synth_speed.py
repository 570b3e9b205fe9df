"""Speed of synthetic MotionPRO-style data (a benchmark, not a test): frames/s of each stage and of
the whole ``pmx.data.synth.synthesize`` call (written to a temporary folder).

    python -m bench.synth_speed [--motion walk_in_place] [--frames 150] [--res 160x120 224x224]
                                [--feature-dim 2048] [--msaa 0]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PMX_PROGRESS", "0")


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--motion", default="walk_in_place")
    p.add_argument("--frames", type=int, default=150)
    p.add_argument("--res", nargs="+", default=["160x120", "224x224"])
    p.add_argument("--feature-dim", type=int, default=2048)
    p.add_argument("--msaa", type=int, default=0)
    args = p.parse_args(argv)
    from pmx.body import feet
    from pmx.data import image_features as imf
    from pmx.data import render
    from pmx.data.human import MatGeometry
    from pmx.data.pressure_synth import synthesize_pressure
    from pmx.data.simple_motions import simple_motion
    from pmx.data.synth import SynthConfig, synthesize

    T = args.frames
    motion, dt = _timed(lambda: simple_motion(args.motion, num_frames=T))
    print(f"simple motion {args.motion}: {T} frames in {dt * 1e3:.1f} ms ({T / dt:.0f} frames/s)")
    soles = feet.sole_points(motion.joints, motion.joint_rot, motion.height)
    _, dt = _timed(lambda: synthesize_pressure(soles, motion.joints, MatGeometry(), motion.height))
    print(f"pressure mat 160x120: {T / dt:.0f} frames/s")
    for res in args.res:
        w, h = (int(v) for v in res.split("x"))
        cam = render.camera_track(render.CameraConfig(width=w, height=h), T)
        rcfg = render.RenderConfig(msaa_samples=args.msaa)
        with render.BodyRenderer(motion.joints, motion.height, cam, MatGeometry(), rcfg) as r:
            r.render(0)
            frames, dt = _timed(lambda: np.stack([r.render(t) for t in range(T)]))
        print(f"render {res} (msaa {args.msaa}): {T / dt:.1f} frames/s")
        boxes = render.bounding_boxes(motion.joints, cam, motion.height)
        kp = render.keypoints_2d(motion.joints, cam)
        imf.projection_matrix.cache_clear()
        _, dt_first = _timed(lambda: imf.image_features(frames, boxes, kp, cam.K, args.feature_dim))
        _, dt = _timed(lambda: imf.image_features(frames, boxes, kp, cam.K, args.feature_dim))
        print(f"features {args.feature_dim}-d at {res}: {T / dt:.0f} frames/s "
              f"(first call {dt_first:.2f} s incl. the projection matrix)")
        with tempfile.TemporaryDirectory() as tmp:
            cfg = SynthConfig(width=w, height=h, feature_dim=args.feature_dim, render=rcfg, show_progress=False)
            _, dt = _timed(lambda: synthesize(motion, cfg, Path(tmp) / "seq"))
        print(f"synthesize() end to end at {res}: {T / dt:.1f} frames/s ({dt:.2f} s for {T} frames)")


if __name__ == "__main__":
    main()
