"""Command line of the motion library (thin: parses arguments, calls library functions).

    python -m pmx.motion info FILE [--json] [--input-fps F]
    python -m pmx.motion convert IN --out OUT.npz [--fps F] [--input-fps 60]
    python -m pmx.motion convert DIR|FILES|GLOB ... --out OUT_DIR [--fps F] [--input-fps 60]
    python -m pmx.motion default --out OUT.npz [--duration S] [--fps F]

The defaults (``--help``) are those of the functions the flags pass them to: the control rate for
``--fps``, ``pmx.motion.synthetic.default_motion``'s ``duration`` and ``fps``.

A file that cannot be read prints ``error: <file>: <problem>`` and exits with status 2.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import sys
from pathlib import Path
from typing import Annotated

import tyro

from pmx.flag_types import OptionalPositiveFloat, PositiveFloat, parse_subcommands
from pmx.g1 import constants as g1
from pmx.motion import library, readers, stats, synthetic
from pmx.motion.format import MotionFileError, check_frame_count
from pmx.progress import progress


def _print_summary(s: dict) -> None:
    o = s["pressure_offset"]
    lim = s["joint_limit_violations"]
    lines = [
        f"frames            {s['frames']}",
        f"fps               {s['fps']:g}",
        f"duration          {s['duration_s']:.3f} s",
        f"joints            {s['joints']}",
        f"contact fraction  left {s['contact_fraction']['left']:.3f}  right {s['contact_fraction']['right']:.3f}",
        f"airborne fraction {s['airborne_fraction']:.3f}",
        f"pressure offset   mean {o['mean']:.3f}  min {o['min']:.3f}  max {o['max']:.3f}",
        f"  regimes         double {o['double_support']:.3f}  left {o['single_left']:.3f}  "
        f"right {o['single_right']:.3f}  airborne {o['airborne']:.3f}",
        f"joint limits      {lim['count']} frame-joints outside; worst {lim['worst_joint']} "
        f"margin {lim['worst_margin_rad']:+.4f} rad (frame {lim['worst_frame']})",
        f"lowest foot       {s['lowest_foot_height_m']:+.4f} m",
        "sole points       median over frames of the lowest / highest sole point: " + "  ".join(
            f"{side} {h['lowest']:+.4f} / {h['highest']:+.4f} m" for side, h in s["sole_height_median_m"].items()),
        _stability_line(s["com_stability"]),
        f"pressure source   {s['pressure_source']}",
        f"source format     {s['source_format']}",
    ] + _body_offset_lines(s["source_body_offset_m"])
    print("\n".join(lines))


def _body_offset_lines(offsets: dict | None) -> list[str]:
    """The source file's bodies against pmx's FK of its qpos: the largest offset over frames of each
    body beyond ``readers.BODY_POS_TOL_M``, in the model's body order (none for a file without bodies)."""
    if not offsets:
        return []
    tol = readers.BODY_POS_TOL_M
    over = [n for n in g1.BODY_NAMES if offsets.get(n, 0.0) > tol]
    head = (f"source bodies     {len(offsets)} of the file's bodies against pmx's FK of its qpos: "
            f"{len(offsets) - len(over)} within {tol * 1000:g} mm" + ("; largest offset over frames:" if over else ""))
    return [head] + [f"  {n:<28} {offsets[n] * 1000:7.3f} mm" for n in over]


def _warn_body_offsets(motion) -> None:
    """``warning: <file>: ...`` on stderr when the source file's bodies are off pmx's FK of its qpos."""
    warning = readers.body_offset_warning(motion.metadata)
    if warning:
        print(f"warning: {warning}", file=sys.stderr, flush=True)


def _stability_line(st: dict) -> str:
    """PBHC's CoM-in-support-polygon filter, reported (pmx.motion.stats.stability_report)."""
    w = st["worst_stretch"]
    worst = ("none" if w is None else
             f"frames {w['start_frame']}-{w['end_frame']} ({w['duration_s']:.2f} s)")
    return (f"CoM stability     {st['pass_fraction']:.3f} of frames within {st['tolerance_m'] * 100:.0f} cm of the "
            f"support polygon ({st['airborne_frames']} airborne); longest failing stretch {worst}; "
            f"first frame {'passes' if st['first_frame_passes'] else 'fails'}, "
            f"last {'passes' if st['last_frame_passes'] else 'fails'}")


def cmd_info(args) -> int:
    motion = readers.load_motion(args.file, fps=args.input_fps)
    summary = stats.motion_summary(motion)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        _print_summary(summary)
    return 0


def cmd_convert(args) -> int:
    if len(args.input) == 1 and Path(args.input[0]).is_file() and args.out.lower().endswith(".npz"):
        motion = readers.load_motion(args.input[0], fps=args.input_fps, target_fps=args.fps)
        check_frame_count(motion, args.input[0])
        _warn_body_offsets(motion)
        path = motion.save(args.out)
        print(f"wrote {path}: {motion.num_frames} frames at {motion.fps:g} fps "
              f"(pressure {motion.metadata.get('pressure_source', 'unknown')})")
        return 0
    return convert_library(args.input, Path(args.out), args.input_fps, args.fps)


def clip_line(name: str, motion, path) -> str:
    """One clip's summary line of ``convert``: name, frames, duration, contact fractions, output."""
    left, right = motion.foot_contact.mean(axis=0)
    return (f"{name:<32} {motion.num_frames:6d} frames {motion.duration:8.2f} s  "
            f"contact left {left:.3f} right {right:.3f}  -> {path}")


def convert_library(specs, out_dir: Path, input_fps, fps) -> int:
    """Every clip of ``specs`` to ``out_dir/<name>.npz`` (the folder structure kept); the clips that
    fail are listed together at the end (exit status 2), none is skipped silently."""
    files = library.motion_files(specs)
    errors, frames, seconds = [], 0, 0.0
    for src, name in progress(files, desc="convert"):
        dst = out_dir / f"{name}.npz"
        try:
            if dst.resolve() == src.resolve():
                raise MotionFileError(src, f"the output {dst} is the input itself")
            motion = library.load_clip(src, input_fps, fps)
            check_frame_count(motion, src)
        except MotionFileError as exc:
            errors.append((exc.path, exc.problem))
            continue
        _warn_body_offsets(motion)
        motion.save(dst)
        frames += motion.num_frames
        seconds += motion.duration
        print(clip_line(name, motion, dst), flush=True)
    done = len(files) - len(errors)
    print(f"converted {done} of {len(files)} clips: {frames} frames, {seconds:.1f} s ({seconds / 60:.1f} min) "
          f"at {fps:g} fps -> {out_dir}")
    if errors:
        raise library.MotionLibraryError(library.library_label(specs), errors, len(files))
    return 0


def cmd_default(args) -> int:
    motion = synthetic.default_motion(duration=args.duration, fps=args.fps)
    path = motion.save(args.out)
    print(f"wrote {path}: {motion.num_frames} frames at {motion.fps:g} fps")
    return 0


def _default(fn, name: str):
    """The default of ``fn``'s parameter ``name``: a flag that passes a value to it defaults to it, written once."""
    return inspect.signature(fn).parameters[name].default


@dataclasses.dataclass(frozen=True)
class InfoArgs:
    """summary statistics of a motion file"""
    file: Annotated[tyro.conf.Positional[str], tyro.conf.arg(metavar="FILE")]
    """a motion file (.npz, .csv)"""
    json: bool = False
    """print JSON"""
    input_fps: OptionalPositiveFloat = None
    """frame rate of a .csv input"""


@dataclasses.dataclass(frozen=True)
class ConvertArgs:
    """convert (and resample) a .csv / .npz motion, or a whole library (folders, files, globs), to pmx npz"""
    input: Annotated[tyro.conf.Positional[tuple[str, ...]], tyro.conf.arg(metavar="IN [IN ...]")]
    """a motion file, or several files, folders (searched recursively) and globs"""
    out: str
    """output .npz for one file; for a library an output folder (<name>.npz per clip, the folder structure kept)"""
    fps: PositiveFloat = _default(library.load_clip, "target_fps")
    """output frame rate"""
    input_fps: OptionalPositiveFloat = None
    """frame rate of a .csv input"""


@dataclasses.dataclass(frozen=True)
class DefaultArgs:
    """write pmx's synthetic default motion (pmx.motion.synthetic.default_motion)"""
    out: str
    """output .npz; missing parent folders are created"""
    duration: PositiveFloat = _default(synthetic.default_motion, "duration")
    """seconds"""
    fps: PositiveFloat = _default(synthetic.default_motion, "fps")
    """frame rate"""


COMMANDS = {InfoArgs: cmd_info, ConvertArgs: cmd_convert, DefaultArgs: cmd_default}


def parse(argv=None):
    """The subcommand's options; a bad value: tyro's message naming the flag, SystemExit(2)."""
    return parse_subcommands({"info": InfoArgs, "convert": ConvertArgs, "default": DefaultArgs}, argv,
                             "python -m pmx.motion", __doc__)


def main(argv=None) -> int:
    args = parse(argv)
    try:
        return COMMANDS[type(args)](args)
    except MotionFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
