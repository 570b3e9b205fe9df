"""Command line of pmx's human-side data (thin: parses arguments, calls library functions).

    python -m pmx.data synth --motion squat --out DIR [--frames N] [--fps 30] [--occlusion P]
                             [--camera-drift M] [--seed S] [--res 160x120] [--height 1.70]
                             [--feature-dim 2048] [--no-rgb] [--jpg]
                             [--mat motionpro|motionpro_cropped|ROWSxCOLS] [--cell-m 0.0125]
    python -m pmx.data synth --motion path/to/clip.bvh|amass.npz|human.npz --out DIR ...
    python -m pmx.data synth --default --out ROOT     # bundled dataset: 4 subjects x 9 motions, ROOT/<date>/<subject>/<motion>/
    python -m pmx.data info PATH [--json]             # a sequence folder, a dataset root or a motion file
    python -m pmx.data convert IN... --out DIR [--fps 30] [--bvh-rest scaled] [--mat motionpro_cropped]
                                                      # BVH / AMASS / MotionPRO -> pmx human npz, progress bar

A file that cannot be read prints ``error: <file>: <problem>`` and exits with status 2.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import os
import sys
import time
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import tyro
from tyro.constructors import PrimitiveConstructorSpec

from pmx.data import mat as matmod, simple_motions
from pmx.data.amass import Gender
from pmx.data.human import MAT_PRESETS, MatGeometry
from pmx.data.bvh import BvhRest
from pmx.data.load import load_human, save_human
from pmx.data.motionpro import list_sequences, read_sequence
from pmx.data.synth import SynthConfig, head, synthesize
from pmx.flag_types import OptionalPositiveFloat, PositiveFloat, Size, parse_size, parse_subcommands
from pmx.progress import progress


def parse_mat(text: str) -> str | tuple[int, int]:
    """A mat preset name of ``pmx.data.human.MAT_PRESETS`` or ``ROWSxCOLS`` -> ``(rows, cols)``."""
    if text in MAT_PRESETS:
        return text
    try:
        return parse_size(text)
    except ValueError:
        raise ValueError(f"expected ROWSxCOLS such as 160x120 or a preset ({', '.join(sorted(MAT_PRESETS))}), "
                         f"got {text!r}") from None


# a pressure mat flag: a preset name (``MAT_PRESETS``) or ROWSxCOLS cells (tyro's error names the flag)
MatSpec = Annotated[str | tuple[int, int], PrimitiveConstructorSpec(
    nargs=1, metavar="ROWSxCOLS|PRESET", instance_from_str=lambda args: parse_mat(args[0]),
    is_instance=lambda v: isinstance(v, str) or (isinstance(v, tuple) and len(v) == 2),
    str_from_instance=lambda v: [v if isinstance(v, str) else f"{v[0]}x{v[1]}"])]

# The bundled dataset: every subject performs every simple motion, so the held-out subject's motions
# all occur in training (by other bodies). Four subjects of different heights (m) x the nine motions
# x 90 frames at 30 Hz; the last subject (sorted name) is the one held out by the estimator's split
# (``pmx.estimator.data.split_by_subject``, val_fraction 0.2 of four subjects). Seeds: 10 * subject
# index + motion index, the same as experiments/frappe_ablation.sh, whose data this is.
DEFAULT_DATE = "20260101"
DEFAULT_SUBJECTS = (("S01", 1.58), ("S02", 1.66), ("S03", 1.74), ("S04", 1.86))
DEFAULT_MOTIONS = ("stand", "squat", "hop", "weight_shift", "walk_in_place", "single_leg_balance",
                   "step_forward", "step_turn", "arm_raise")
DEFAULT_HELD_OUT = "S04"
DEFAULT_FRAMES = 90


def _motion(args, name_or_path: str, height: float | None, seed: int):
    if name_or_path in simple_motions.MOTIONS:
        return simple_motions.simple_motion(name_or_path, fps=args.fps, num_frames=args.frames,
                                            height=height or 1.70, seed=seed)
    path = Path(name_or_path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file, and not one of the simple motions "
                                f"({', '.join(simple_motions.MOTIONS)})")
    m = load_human(path, fps=args.fps, height=height, gender=args.gender)
    return head(m, args.frames) if args.frames else m


def _config(args, seed: int):
    w, h = args.res
    if isinstance(args.mat, str):
        mat = MatGeometry.preset(args.mat)
        if args.cell_m is not None:
            mat = MatGeometry.centred(mat.rows, mat.cols, args.cell_m)
    else:
        rows, cols = args.mat
        mat = MatGeometry.centred(rows, cols, SynthConfig.mat.cell_m if args.cell_m is None else args.cell_m)
    return SynthConfig(fps=args.fps, width=w, height=h, occlusion=args.occlusion, mat=mat,
                       camera_drift_m=args.camera_drift, seed=seed, feature_dim=args.feature_dim,
                       write_rgb=args.rgb, image_format="jpg" if args.jpg else "png")


def cmd_synth(args) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    t0 = time.perf_counter()
    if args.default:
        if args.motion:
            raise ValueError("give either --default or --motion, not both")
        n = 0
        args = dataclasses.replace(args, frames=args.frames or DEFAULT_FRAMES)
        for k, (subject, height) in enumerate(DEFAULT_SUBJECTS):
            for j, name in enumerate(DEFAULT_MOTIONS):
                seed = args.seed + 10 * k + j
                folder = Path(args.out) / DEFAULT_DATE / subject / name
                seq = synthesize(_motion(args, name, height, seed), _config(args, seed), folder)
                n += seq.num_frames
                print(f"wrote {folder}: {seq.num_frames} frames, subject {subject} ({height:.2f} m)")
        dt = time.perf_counter() - t0
        n_seq = len(DEFAULT_SUBJECTS) * len(DEFAULT_MOTIONS)
        print(f"dataset {args.out}: {n_seq} sequences ({len(DEFAULT_SUBJECTS)} subjects x {len(DEFAULT_MOTIONS)} "
              f"motions; {DEFAULT_HELD_OUT} is the estimator's held-out subject), {n} frames in {dt:.1f} s "
              f"({n / dt:.1f} frames/s)")
        return 0
    if not args.motion:
        raise ValueError("give --motion NAME|PATH (or --default)")
    motion = _motion(args, args.motion, args.height, args.seed)
    seq = synthesize(motion, _config(args, args.seed), args.out)
    dt = time.perf_counter() - t0
    print(f"wrote {args.out}: {seq.num_frames} frames at {seq.fps:g} fps from {motion.source} "
          f"in {dt:.1f} s ({seq.num_frames / dt:.1f} frames/s)")
    return 0


def sequence_summary(folder) -> dict:
    """What a MotionPRO-style sequence folder holds (streams, shapes, contact and offset statistics)."""
    seq = read_sequence(folder)
    T = seq.num_frames
    s = {"folder": str(seq.folder), "frames": T, "fps": seq.fps, "duration_s": T / seq.fps,
         "mat": seq.mat.to_dict(), "rgb_frames": len(seq.rgb_paths),
         "streams": {"pressure": list(seq.pressure.shape),
                     **{k: list(np.shape(v)) for k, v in seq.smpl.items()},
                     "bbox": None if seq.bbox is None else list(seq.bbox.shape),
                     "features": None if seq.features is None else list(seq.features.shape),
                     "keypoints": None if seq.keypoints is None else list(seq.keypoints.shape),
                     "contact": None if seq.contact is None else list(seq.contact.shape)},
         "active_cells_mean": float((seq.pressure > 0).sum(axis=(1, 2)).mean()) if T else 0.0,
         "empty_map_fraction": float((seq.pressure.reshape(T, -1).max(axis=1) == 0).mean()) if T else 0.0}
    if seq.contact is not None:
        s["contact_fraction"] = float(seq.contact.any(axis=1).mean())
    if seq.keypoints is not None:
        o = matmod.human_pressure_offset(seq.pressure, seq.keypoints, seq.mat)
        s["pressure_offset"] = {"mean": float(o.mean()), "airborne_fraction": float((o >= 1.5).mean())}
    synth = Path(folder) / "synth.json"
    if synth.is_file():
        info = json.loads(synth.read_text())
        s["synthetic"] = {"source": info.get("source"), "subject_height_m": info.get("subject_height_m"),
                          "camera_K": info["camera"]["K"], "camera_drift_m": info["camera"]["drift_m"],
                          "occluded_frames": info["occlusion"]["occluded_frames"], **info.get("summary", {})}
    return s


def motion_summary(path, gender: Gender | None = None) -> dict:
    m = load_human(path, gender=gender)
    s = {"source": m.source, "frames": m.num_frames, "fps": m.fps, "duration_s": m.duration,
         "height_m": m.height, "contact_source": m.contact_source,
         "has_pressure": m.pressure is not None}
    if m.pressure_offset is not None:
        o = np.asarray(m.pressure_offset)
        s["pressure_offset"] = {"mean": float(o.mean()), "airborne_fraction": float((o >= 1.5).mean())}
    if m.contact is not None:
        s["foot_contact_fraction"] = float(m.contact.any(axis=1).mean())
    return s


def cmd_info(args) -> int:
    path = Path(args.path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file or directory")
    if path.is_dir() and not (path / "pressure.npz").is_file():
        seqs = list_sequences(path)
        if not seqs:
            raise ValueError(f"{path}: no sequence folders (none holds pressure.npz)")
        out = {"root": str(path), "sequences": [sequence_summary(p) for p in seqs]}
        if args.json:
            print(json.dumps(out, indent=1))
        else:
            for s in out["sequences"]:
                print(f"{s['folder']}: {s['frames']} frames, {s['fps']:g} fps, {s['rgb_frames']} rgb, "
                      f"features {s['streams']['features']}")
            print(f"{len(seqs)} sequences, {sum(s['frames'] for s in out['sequences'])} frames")
        return 0
    s = sequence_summary(path) if path.is_dir() else motion_summary(path, args.gender)
    if args.json:
        print(json.dumps(s, indent=1))
    else:
        for k, v in s.items():
            if isinstance(v, dict):
                print(f"{k}:")
                for kk, vv in v.items():
                    print(f"  {kk:22s} {vv}")
            else:
                print(f"{k:24s} {v}")
    return 0


def conversion_jobs(inputs, out) -> list[tuple[Path, Path]]:
    """(source, destination .npz) pairs for ``convert``: files as given; a folder holding
    ``pressure.npz`` is one MotionPRO sequence; any other folder is searched for sequence folders,
    ``*.bvh`` and ``*.npz`` (AMASS's per-subject ``shape.npz`` and the files inside sequence folders
    excluded), mirrored under ``out`` by their path relative to that folder."""
    out = Path(out)
    jobs = []
    for inp in inputs:
        inp = Path(inp)
        if not inp.exists():
            raise FileNotFoundError(f"{inp}: no such file or folder")
        if inp.is_file() or (inp / "pressure.npz").is_file():
            jobs.append((inp, out / f"{inp.stem if inp.is_file() else inp.name}.npz"))
            continue
        seqs = {p.parent for p in inp.rglob("pressure.npz")}
        found = sorted(seqs)
        for p in sorted(inp.rglob("*")):
            if (p.is_file() and p.suffix.lower() in (".bvh", ".npz") and p.name != "shape.npz"
                    and not any(q == p.parent or q in p.parents for q in seqs)):
                found.append(p)
        if not found:
            raise ValueError(f"{inp}: no MotionPRO sequence folders, .bvh or .npz motion files below it")
        for p in found:
            rel = p.relative_to(inp)
            jobs.append((p, out / inp.name / rel.parent / f"{rel.stem if p.is_file() else rel.name}.npz"))
    dests = [d for _, d in jobs]
    if len(set(dests)) != len(dests):
        dup = sorted({str(d) for d in dests if dests.count(d) > 1})
        raise ValueError(f"convert: several inputs would write {dup[:3]}; convert them into separate --out folders")
    return jobs


def cmd_convert(args) -> int:
    jobs = conversion_jobs(args.inputs, args.out)
    t0 = time.perf_counter()
    failed, frames = [], 0
    for src, dst in progress(jobs, desc="convert"):
        try:
            m = load_human(src, fps=args.fps, height=args.height, mat=args.mat, bvh_rest=args.bvh_rest,
                           gender=args.gender)
        except (ValueError, FileNotFoundError, OSError) as e:
            if not args.keep_going:
                raise
            failed.append(f"{src}: {e}" if str(src) not in str(e) else str(e))
            continue
        save_human(m, dst)
        frames += m.num_frames
    dt = time.perf_counter() - t0
    print(f"converted {len(jobs) - len(failed)}/{len(jobs)} motions ({frames} frames) into {args.out} in {dt:.1f} s")
    for f in failed:
        print(f"failed: {f}", file=sys.stderr)
    return 1 if failed else 0


def _default(fn, name: str):
    """The default of ``fn``'s parameter ``name``: a flag that passes a value to it defaults to it, written once."""
    return inspect.signature(fn).parameters[name].default


MatPreset = Literal[tuple(MAT_PRESETS)]


@dataclasses.dataclass(frozen=True)
class SynthArgs:
    """synthesize MotionPRO-style sequences (mat, RGB, keypoints, ...); defaults: pmx.data.synth.SynthConfig's"""
    out: str
    """sequence folder (or dataset root with --default)"""
    motion: str | None = None
    """a simple motion name or a motion file (BVH, AMASS npz, pmx human npz)"""
    default: bool = False
    """write the bundled dataset (4 subjects x 9 motions x 90 frames; S04 held out)"""
    frames: int | None = None
    """number of frames (default: the motion's own; 90 with --default)"""
    fps: PositiveFloat = SynthConfig.fps
    """frame rate"""
    occlusion: float = SynthConfig.occlusion
    """fraction of frames with an occluder"""
    camera_drift: float = SynthConfig.camera_drift_m
    """camera height change over the clip (m)"""
    seed: int = SynthConfig.seed
    """seed (with --default: the first sequence's; 10 x subject + motion index added)"""
    res: Size = (SynthConfig.width, SynthConfig.height)
    """image size"""
    height: float | None = None
    """subject height (m)"""
    mat: MatSpec = "motionpro"
    """mat cells ROWSxCOLS (rows along x) or a preset: motionpro (160x120, 12.5 mm), motionpro_cropped (37x110)"""
    cell_m: float | None = None
    """mat cell size (m; default the preset's, 0.0125 for ROWSxCOLS)"""
    feature_dim: int = SynthConfig.feature_dim
    """dimension of the per-frame image features"""
    rgb: bool = SynthConfig.write_rgb
    """color/ frames and features (--no-rgb: mat + labels only)"""
    jpg: bool = SynthConfig.image_format == "jpg"
    """write JPEG frames instead of PNG"""
    gender: Gender | None = _default(load_human, "gender")
    """an AMASS --motion's subject gender (needed when the file stores it as a pickled object)"""


@dataclasses.dataclass(frozen=True)
class ConvertArgs:
    """convert BVH / AMASS / MotionPRO motions to pmx human npz files"""
    inputs: Annotated[tyro.conf.Positional[tuple[str, ...]], tyro.conf.arg(metavar="IN [IN ...]")]
    """motion files, MotionPRO sequence folders or folders to search"""
    out: str
    """output folder (inputs' layout mirrored below it)"""
    fps: OptionalPositiveFloat = None
    """resample to this rate (default: keep the source's)"""
    height: float | None = None
    """built-in skeleton height (m) for AMASS / BVH"""
    mat: MatPreset | None = None
    """MotionPRO mat preset (default: motionpro)"""
    bvh_rest: BvhRest = _default(load_human, "bvh_rest")
    """BVH skeleton: built-in proportions, built-in directions with the clip's bone lengths, or the clip's rest pose"""
    keep_going: bool = False
    """report unreadable files at the end instead of stopping"""
    gender: Gender | None = _default(load_human, "gender")
    """AMASS inputs' subject gender (needed when a file stores it as a pickled object)"""


@dataclasses.dataclass(frozen=True)
class InfoArgs:
    """what a sequence folder, dataset root or motion file holds"""
    path: Annotated[tyro.conf.Positional[str], tyro.conf.arg(metavar="PATH")]
    """a sequence folder, a dataset root or a motion file"""
    json: bool = False
    """print JSON"""
    gender: Gender | None = _default(load_human, "gender")
    """an AMASS file's subject gender (needed when the file stores it as a pickled object)"""


COMMANDS = {SynthArgs: cmd_synth, ConvertArgs: cmd_convert, InfoArgs: cmd_info}


def parse(argv=None):
    """The subcommand's options; a bad value: tyro's message naming the flag, SystemExit(2)."""
    return parse_subcommands({"synth": SynthArgs, "convert": ConvertArgs, "info": InfoArgs}, argv,
                             "python -m pmx.data", __doc__)


def main(argv=None) -> int:
    args = parse(argv)
    try:
        return COMMANDS[type(args)](args)
    except (ValueError, FileNotFoundError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
