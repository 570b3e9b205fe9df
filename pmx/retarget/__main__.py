"""``python -m pmx.retarget SRC --out OUT.npz``: retarget a human motion to the G1 with placo.

SRC is anything ``pmx.data.load.load_human`` reads (a pmx human npz / FRAPPE++ estimate, an AMASS
npz, a BVH file such as CMU's, a MotionPRO sequence folder), or CMU's native ASF/AMC pair:

    python -m pmx.retarget 01.asf 01_01.amc --out 01_01_g1.npz     # or: 01_01.amc [--asf 01.asf]

(an AMC stores no frame rate: ``--amc-fps``, default 120, CMU's rate). The output is a pmx motion npz
(``pmx.motion.format``) that ``pmx.motion.load``, the tracking environment and the evaluation read;
the quality report is printed and stored in its metadata (``retarget_quality``).
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import sys
import time
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import tyro

from pmx.data.amass import Gender
from pmx.data.bvh import BvhRest
from pmx.data.load import Format, load_human
from pmx.data.textio import motion_suffix
from pmx.eval.video import VIDEO_STRIDE, check_video_path
from pmx.flag_types import Size
from pmx.retarget import quality
from pmx.retarget.config import RetargetConfig
from pmx.retarget.pipeline import retarget
from pmx.retarget.plot import plot_retarget
from pmx.retarget.video import write_retarget_video

def _default(fn, name: str):
    """The default of ``fn``'s parameter ``name``: a flag that passes a value to it defaults to it, written once."""
    return inspect.signature(fn).parameters[name].default


@dataclasses.dataclass(frozen=True)
class RetargetArgs:
    """The command's options (tyro); the IK settings default to ``RetargetConfig``'s, the reader's to
    ``load_human``'s, the video's to ``write_retarget_video``'s."""
    src: Annotated[tyro.conf.Positional[str], tyro.conf.arg(metavar="SRC")]
    """human motion file or MotionPRO folder (or an ASF skeleton, then its AMC)"""
    amc: Annotated[tyro.conf.Positional[str | None], tyro.conf.arg(metavar="[AMC]")] = None
    """the AMC motion when SRC is an ASF skeleton"""
    out: str = tyro.MISSING
    """output G1 motion .npz"""
    format: Format = _default(load_human, "format")
    """input format (auto: from the path)"""
    fps: float = RetargetConfig.fps
    """IK and output frame rate (the control rate)"""
    height: float | None = None
    """human height in m (default: the reader's)"""
    bvh_rest: BvhRest = _default(load_human, "bvh_rest")
    """BVH sources: skeleton of the SMPL fit (builtin: pmx's; scaled: its directions, the clip's bone lengths; bvh)"""
    asf: str | None = None
    """ASF skeleton of an AMC SRC (default: SUBJECT.asf beside it)"""
    amc_fps: float = _default(load_human, "amc_fps")
    """frame rate of an AMC motion, which the file does not store (CMU's)"""
    gender: Gender | None = _default(load_human, "gender")
    """an AMASS SRC's subject gender (needed when the file stores it as a pickled object)"""
    start: float = 0.0
    """first second of the clip to use"""
    duration: float | None = None
    """seconds to use (default: to the end)"""
    scale_mode: Literal["auto", "gmr"] = RetargetConfig.scale_mode
    """auto: robot/human segment lengths; gmr: GMR's 0.9/0.8 x height/1.8"""
    velocity_limit: float = RetargetConfig.velocity_limit
    """joint velocity limit, rad/s"""
    smooth: float = RetargetConfig.smooth_window_s
    """Savitzky-Golay window in s (0: off)"""
    report_json: str | None = None
    """also write the quality report here"""
    video: Annotated[str | None, tyro.conf.arg(metavar="OUT.mp4|gif")] = None
    """human (capsules) beside the G1, same camera framing, contacts in the caption"""
    video_size: Size = (_default(write_retarget_video, "width"), _default(write_retarget_video, "height"))
    """size of each side of the video"""
    video_stride: int = VIDEO_STRIDE
    """render every n-th frame"""
    plot: Annotated[str | None, tyro.conf.arg(metavar="OUT.png")] = None
    """per-foot sole height and contact labels (human vs robot) and the pressure offset"""


def parse(argv=None) -> RetargetArgs:
    """The options of ``argv``; a bad value: tyro's message naming the flag, SystemExit(2)."""
    return tyro.cli(RetargetArgs, args=argv, prog="python -m pmx.retarget", description=__doc__)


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
    args = parse(argv)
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
        video_size = args.video_size
        if min(video_size) < 16:
            raise ValueError(f"--video-size {video_size[0]}x{video_size[1]}: at least 16x16")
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
                           amc_fps=args.amc_fps, gender=args.gender)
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


if __name__ == "__main__":
    raise SystemExit(main())
