"""``python -m pmx.retarget SRC --out OUT.npz``: retarget a human motion to the G1 with placo.

SRC is anything ``pmx.data.load.load_human`` reads (a pmx human npz / FRAPPE++ estimate, an AMASS
npz, a BVH file such as CMU's, a MotionPRO sequence folder), or CMU's native ASF/AMC pair:

    python -m pmx.retarget 01.asf 01_01.amc --out 01_01_g1.npz     # or: 01_01.amc [--asf 01.asf]

(an AMC stores no frame rate: ``--amc-fps``, default 120, CMU's rate). The output is a pmx motion npz
(``pmx.motion.format``) that ``pmx.motion.load``, the tracking environment and the evaluation read;
the quality report is printed and stored in its metadata (``retarget_quality``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from pmx.data.load import load_human
from pmx.data.textio import motion_suffix
from pmx.eval.video import check_video_path
from pmx.retarget import quality
from pmx.retarget.config import RetargetConfig
from pmx.retarget.pipeline import retarget
from pmx.retarget.plot import plot_retarget
from pmx.retarget.video import write_retarget_video

FORMATS = ("auto", "smpl", "amass", "bvh", "amc", "motionpro", "estimate")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m pmx.retarget", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("src", help="human motion file or MotionPRO folder (or an ASF skeleton, then its AMC)")
    p.add_argument("amc", nargs="?", default=None, help="the AMC motion when SRC is an ASF skeleton")
    p.add_argument("--out", required=True, help="output G1 motion .npz")
    p.add_argument("--format", default="auto", choices=FORMATS, help="input format (default: from the path)")
    p.add_argument("--fps", type=float, default=RetargetConfig.fps,
                   help=f"IK and output frame rate (default {RetargetConfig.fps:g}, the control rate)")
    p.add_argument("--height", type=float, default=None, help="human height in m (default: the reader's)")
    p.add_argument("--bvh-rest", default="builtin", choices=("builtin", "scaled", "bvh"),
                   help="BVH sources: skeleton of the SMPL fit (builtin: pmx's anthropometric one, the "
                        "default everywhere in pmx; scaled: its directions with the clip's bone lengths, "
                        "closer to the mocap joints; bvh: the clip's own rest pose)")
    p.add_argument("--asf", default=None, help="ASF skeleton of an AMC SRC (default: SUBJECT.asf beside it)")
    p.add_argument("--amc-fps", type=float, default=120.0,
                   help="frame rate of an AMC motion, which the file does not store (default 120, CMU's)")
    p.add_argument("--start", type=float, default=0.0, help="first second of the clip to use")
    p.add_argument("--duration", type=float, default=None, help="seconds to use (default: to the end)")
    p.add_argument("--scale-mode", default="auto", choices=("auto", "gmr"),
                   help="auto: robot/human segment lengths; gmr: GMR's 0.9/0.8 x height/1.8")
    p.add_argument("--velocity-limit", type=float, default=RetargetConfig.velocity_limit, help="rad/s")
    p.add_argument("--smooth", type=float, default=RetargetConfig.smooth_window_s,
                   help="Savitzky-Golay window in s (0: off)")
    p.add_argument("--report-json", default=None, help="also write the quality report here")
    p.add_argument("--video", default=None, metavar="OUT.mp4|gif",
                   help="human (capsules) beside the G1, same camera framing, contacts in the caption")
    p.add_argument("--video-size", default="320x240", help="WxH of each side of the video (default 320x240)")
    p.add_argument("--video-stride", type=int, default=2, help="render every n-th frame (default 2)")
    p.add_argument("--plot", default=None, metavar="OUT.png",
                   help="per-foot sole height and contact labels (human vs robot) and the pressure offset")
    return p


def slice_human(human, start_s: float, duration_s: float | None):
    """Frames of ``human`` from ``start_s`` for ``duration_s`` seconds (all per-frame arrays)."""
    T = human.num_frames
    a = int(round(max(start_s, 0.0) * human.fps))
    b = T if duration_s is None else min(T, a + int(round(duration_s * human.fps)))
    if a >= T or b - a < 2:
        raise ValueError(f"{human.source}: --start {start_s} / --duration {duration_s} leave "
                         f"{max(0, b - a)} of {T} frames ({T / human.fps:.2f} s at {human.fps:g} fps)")
    if a == 0 and b == T:
        return human
    per_frame = ("global_orient", "body_pose", "transl", "joints", "joint_rot", "contact", "foot_load",
                 "pressure_offset", "pressure")
    return human.replace(**{k: None if getattr(human, k) is None else np.asarray(getattr(human, k))[a:b]
                            for k in per_frame})


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    src, asf = Path(args.src), args.asf
    if motion_suffix(src) == ".asf":
        if args.amc is None:
            print(f"error: {src} is an ASF skeleton; name its AMC motion too "
                  "(python -m pmx.retarget SUBJECT.asf TRIAL.amc --out OUT.npz)", file=sys.stderr)
            return 2
        if asf is not None:
            print("error: give the ASF either first or with --asf, not both", file=sys.stderr)
            return 2
        src, asf = Path(args.amc), args.src
    elif args.amc is not None:
        print(f"error: a second positional argument ({args.amc}) follows only an ASF skeleton", file=sys.stderr)
        return 2
    for path in (src,) + (() if asf is None else (Path(asf),)):
        if not path.exists():
            print(f"error: {path}: no such file or folder", file=sys.stderr)
            return 2
    try:
        video_size = _size(args.video_size)
        if args.video:
            check_video_path(args.video)
            if args.video_stride < 1:
                raise ValueError(f"--video-stride must be >= 1, got {args.video_stride}")
        if args.plot and (Path(args.plot).suffix.lower() != ".png" or not Path(args.plot).parent.exists()):
            raise ValueError(f"--plot {args.plot}: must be a .png in an existing folder")
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        human = load_human(src, format=args.format, height=args.height, bvh_rest=args.bvh_rest, asf=asf,
                           amc_fps=args.amc_fps)
        human = slice_human(human, args.start, args.duration)
        cfg = RetargetConfig(fps=args.fps, scale_mode=args.scale_mode, velocity_limit=args.velocity_limit,
                             smooth_window_s=args.smooth).validate()
    except (ValueError, KeyError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"[pmx.retarget] {src}: {human.num_frames} frames at {human.fps:g} fps "
          f"({human.duration:.1f} s), height {human.height:.2f} m, contacts from {human.contact_source}, "
          f"read in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    step = [0]

    def progress(i, n):
        if i == n or i * 10 // n > step[0]:
            step[0] = i * 10 // n
            print(f"\r[pmx.retarget] IK {i}/{n} frames", end="\n" if i == n else "", file=sys.stderr,
                  flush=True)

    motion, rep = retarget(human, cfg, progress=progress)
    out = motion.save(args.out)
    print(quality.format_report(rep))
    print(f"IK {rep['ik_frames_per_s']:.0f} frames/s, total {rep['total_seconds']:.1f} s; "
          f"wrote {out} ({motion.num_frames} frames at {motion.fps:g} fps)")
    if args.report_json:
        Path(args.report_json).write_text(json.dumps(rep, indent=2, sort_keys=True))
    if args.plot:
        print(f"wrote {plot_retarget(human, motion, args.plot)}")
    if args.video:
        t1 = time.perf_counter()
        n = -(-motion.num_frames // args.video_stride)

        def vprogress(i, total):
            if i == total or i % 50 == 0:
                print(f"\r[pmx.retarget] video {i}/{total} frames", end="\n" if i == total else "",
                      file=sys.stderr, flush=True)

        path = write_retarget_video(human, motion, args.video, *video_size, stride=args.video_stride,
                                    progress=vprogress)
        print(f"wrote {path} ({n} frames, {time.perf_counter() - t1:.1f} s)")
    return 0


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--video-size {text!r}: expected WxH, e.g. 320x240") from None
    if w < 16 or h < 16:
        raise ValueError(f"--video-size {text!r}: at least 16x16")
    return w, h


if __name__ == "__main__":
    raise SystemExit(main())
