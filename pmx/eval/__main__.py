"""``python -m pmx.eval``: evaluation on the CPU.

    python -m pmx.eval policy --run runs/clip_psp --motion clip.npz [other.npz DIR 'glob*.csv' ...] \\
        [--input-fps 60] --trials 20 [--seed 0] [--jobs N] [--pushes] [--no-obs-noise] [--no-init-noise] \\
        [--reference-label "Optical MoCap"] [--fca-labels human|any] [--ground-truth GT_DIR] [--json out.json] \\
        [--video trial0.mp4|.gif]
    python -m pmx.eval table --runs runs/a runs/b (or result JSON files) [--motions clip ...] \\
        [--aggregate | --per-clip] [--format text|markdown|latex] [--group reference|policy|none]
    python -m pmx.eval worst RESULT.json [--out worst.png] [--n 10] [--by SR|MC]
    python -m pmx.eval onnx --onnx runs/clip_psp/policy/policy_beyondmimic.onnx --trials 20 [--seed 0] \\
        [--motion clip.csv --input-fps 60] [--align controller|none] [--base-velocity pelvis|imu] \\
        [--reset-action controller|zero] [--bundle RUN] [--pushes] [--no-obs-noise] [--no-init-noise] [--fca-labels human|any] \\
        [--reference-label NAME] [--json out.json]

``policy`` runs a policy bundle in CPU MuJoCo (the C engine, not MJX) on motions (files, folders,
globs: a motion library, ``pmx.motion.library.load_library``), each from its frame 0 under the
environment settings the bundle records of its run (``policy.json["env_config"]``: scene, noise,
pushes, terminations; an older bundle without them warns, naming its file, and gets pmx's defaults),
and reports the paper's imitation metrics (SR, MC, FCA, RPE, RVE, WMPJPE,
MJAE, PMPJPE; errors divided by MC, the raw values beside them in the JSON) per clip and, over the
clips, weighted by clip duration (``pmx.eval.library_eval``); ``--jobs`` spreads the clips over
processes. Its JSON goes to ``--json`` or, for a run folder, to
``RUN/eval/<reference-label>.json``, where ``table`` finds it.

``onnx`` drives the robot through a BeyondMimic-layout ONNX file alone (pmx's ``python -m
pmx.rl.onnx_export RUN --format beyondmimic``, BeyondMimic's or mjlab's), in onnxruntime, as
motion_tracking_controller does (``pmx.eval.onnx_rollout``: its own observation, joints mapped by
name, the base velocity at the pelvis or with ``--base-velocity imu`` at the IMU site, the first
step's last action the reset run's output or with ``--reset-action zero`` 0), and reports
the same metrics; the clip is the file's own reference unless ``--motion`` is given. ``--bundle RUN``
first compares the file's actions with the run's policy bundle on the states of a noiseless bundle
rollout (``action_agreement``); the command exits with status 1 when they differ by more than
``AGREEMENT_TOL``.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import os
import re
import sys
from pathlib import Path
from typing import Annotated

os.environ.setdefault("JAX_PLATFORMS", "cpu")   # evaluation runs on the CPU

import tyro  # noqa: E402

from pmx.control_rate import CONTROL_FPS, CTRL_DT  # noqa: E402
from pmx.flag_types import parse_subcommands, subcommand  # noqa: E402
from pmx.motion import MotionFileError, load_motion  # noqa: E402
from pmx.eval import table  # noqa: E402
from pmx.eval.library_eval import AGGREGATE_LABEL, evaluate_library  # noqa: E402
from pmx.eval.onnx_rollout import (AGREEMENT_TOL, AlignMode, BaseVelocityPoint, OnnxEvaluator,  # noqa: E402
    ResetAction, action_agreement)
from pmx.eval.rollout import EvalSettings, contact_label_source  # noqa: E402
from pmx.eval.table import load_result  # noqa: E402
from pmx.eval.video import Quality, check_video_path, render_frames, write_video  # noqa: E402
from pmx.eval.worst import Metric, plot_worst, worst_clips  # noqa: E402
from pmx.motion.kinematics import make_qpos  # noqa: E402
from pmx.motion.library import load_library  # noqa: E402
from pmx.rl.bundle import load_bundle  # noqa: E402

COLUMNS = ("SR", "CR", "MC", "FCA", "RPE", "RVE", "WMPJPE", "MJAE", "PMPJPE")   # CR: PBHC's completion ratio
GT_COLUMNS = ("WMPJPE_gt", "FCA_gt")
ROWS = tyro.conf.create_mutex_group(required=False)   # table: --aggregate or --per-clip (default: the mean)


def _fmt(v):
    return "  n/a " if v is None else f"{v:6.4f}"


def _default_json(run: str, label: str) -> Path | None:
    run = Path(run)
    if not (run / "policy").is_dir():
        return None
    slug = re.sub(r"[^A-Za-z0-9_.+-]+", "_", label).strip("_") or "reference"
    return run / "eval" / f"{slug}.json"


def cmd_policy(args: PolicyArgs) -> int:
    if args.video:
        try:
            check_video_path(args.video)
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    if args.jobs < 1:
        print(f"error: --jobs must be at least 1, got {args.jobs}", file=sys.stderr)
        return 2
    try:
        bundle = load_bundle(args.run)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    settings = args.trial
    try:
        library = load_library(_flat(args.motion), input_fps=args.input_fps, progress=not args.quiet)
    except (MotionFileError, ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    ground_truth = None
    if args.ground_truth:
        try:
            ground_truth = load_library(_flat(args.ground_truth), input_fps=args.input_fps, progress=False)
        except (MotionFileError, ValueError, FileNotFoundError) as e:
            print(f"error: --ground-truth: {e}", file=sys.stderr)
            return 2
    print(f"[pmx.eval] {args.run}: policy {bundle.meta.get('policy')}, {library.num_clips} clip(s), "
          f"{settings.trials} trials per clip, seed {settings.seed}, init noise {settings.init_noise}, obs noise "
          f"{settings.obs_noise}, pushes {settings.pushes}, FCA labels {settings.fca_labels}, {args.jobs} job(s)",
          flush=True)
    for name, motion in zip(library.names, library.motions):
        src, human = contact_label_source(motion)
        fca = src if (human or settings.fca_labels == "any") else f"unavailable for FCA ({src}-derived; --fca-labels any uses them)"
        print(f"[pmx.eval] {name}: {motion.num_frames} frames; contact labels {fca}", flush=True)
    try:
        out = evaluate_library(bundle, library, settings, jobs=args.jobs,
                               trial_progress=not args.quiet and args.jobs == 1, keep_first_trial=bool(args.video),
                               report=lambda line: print(line, flush=True), ground_truth=ground_truth)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    results = {"run": str(args.run), "policy": bundle.meta.get("policy"), "reference": args.reference_label,
               "settings": _settings(args), **out,
               "library": library.record()}
    first = next(iter(results["motions"].values()))
    if "rollout" in first:
        roll = first.pop("rollout")
        m0 = library.motions[0]
        ref_qpos = make_qpos(m0.body_pos_w[:, 0], m0.body_quat_w[:, 0], m0.joint_pos)
        contact = roll["foot_contact"]
        frames = render_frames(roll["qpos"], ref_qpos, width=args.video_width,
                               height=args.video_height, quality=args.video_quality,
                               stride=args.video_stride,
                               caption=lambda t: f"t {t * CTRL_DT:5.2f} s   contact L{int(contact[t][0])} R{int(contact[t][1])}")
        write_video(frames, args.video, fps=CONTROL_FPS / args.video_stride)
        print(f"[pmx.eval] video of trial 0 of {first['name']} ({'fell' if roll['fell'] else 'completed'}, "
              f"{frames.shape[0]} frames) -> {args.video}", flush=True)
    print(f"[pmx.eval] environment settings: {out['env_config_source']}", flush=True)
    cols = COLUMNS + (GT_COLUMNS if ground_truth is not None else ())
    print("\n" + f"{'clip':40s} " + " ".join(f"{c:>9s}" for c in cols))
    for r in results["motions"].values():
        print(f"{r['name'][-40:]:40s} " + " ".join(f"{_fmt(r['summary'].get(c)):>9s}" for c in cols))
    if library.num_clips > 1:
        s = results["aggregate"]["summary"]
        print(f"{AGGREGATE_LABEL:40s} " + " ".join(f"{_fmt(s.get(c)):>9s}" for c in cols))
    if ground_truth is not None:
        print("(*_gt: the same trials judged against the --ground-truth clip of the same name: WMPJPE to its "
              "robot motion, FCA against its contact labels)")
    print("(errors divided by MC as in the paper; raw values in the JSON as <name>_raw; the aggregate weights "
          "each clip's value by its duration)")
    dest = Path(args.json) if args.json else _default_json(args.run, args.reference_label)
    if dest is not None:
        dest.parent.mkdir(parents=True, exist_ok=True)
        with open(dest, "w") as f:
            json.dump(results, f, indent=1, default=lambda o: o.item() if hasattr(o, "item") else str(o))
        print(f"[pmx.eval] results -> {dest}")
    return 0


def cmd_table(args: TableArgs) -> int:
    try:
        mode = "aggregate" if args.aggregate else "clips" if args.per_clip else "mean"
        rows = table.build_rows(args.runs, args.motions, args.labels, mode=mode)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(table.format_table(rows, args.format, args.group))
    return 0


def cmd_worst(args: WorstArgs) -> int:
    try:
        clips = worst_clips(load_result(args.result), args.n, args.by)
        out = plot_worst(args.result, args.out, args.n, args.by)
    except (FileNotFoundError, ValueError, KeyError) as e:
        print(f"error: {args.result}: {e}", file=sys.stderr)
        return 2
    for name, sr, mc in clips:
        print(f"{name[-40:]:40s} SR {sr:.3f}  MC {mc:.3f}")
    print(f"[pmx.eval] {len(clips)} worst clips by {args.by} -> {out}")
    return 0


def cmd_onnx(args: OnnxArgs) -> int:
    settings = args.trial
    try:
        motion = load_motion(args.motion, fps=args.input_fps, target_fps=CONTROL_FPS) if args.motion else None
        ev = OnnxEvaluator(args.onnx, motion, settings, align=args.align, base_velocity=args.base_velocity,
                           reset_action=args.reset_action)
        agreement = None
        if args.bundle:
            agreement = action_agreement(args.onnx, load_bundle(Path(args.bundle)), ev.motion)
            agreement = {k: v for k, v in agreement.items() if k != "per_step"}
    except (MotionFileError, ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except ImportError as e:
        print(f"error: {e} (pmx.eval onnx needs onnx and onnxruntime)", file=sys.stderr)
        return 2
    clip = args.motion or f"the file's own reference ({ev.policy.num_frames} frames)"
    print(f"[pmx.eval] {args.onnx}: policy {ev.policy.meta.get('pmx_policy', '?')} through onnxruntime only, "
          f"clip {clip}, alignment {args.align}, base velocity at the {args.base_velocity}, first last action "
          f"{args.reset_action}, {settings.trials} trials, "
          f"seed {settings.seed}, init noise "
          f"{settings.init_noise}, obs noise {settings.obs_noise}, pushes {settings.pushes}, FCA labels "
          f"{settings.fca_labels} ({ev.label_source})", flush=True)
    if agreement is not None:
        print(f"[pmx.eval] actions against the bundle {args.bundle} on {agreement['steps']} states of its noiseless "
              f"rollout (base velocity at the IMU site, as trained): max |difference| {agreement['max_abs']:.3g}, "
              f"rms {agreement['rms']:.3g}" + ("" if agreement["max_abs"] <= AGREEMENT_TOL else
                                               f": FAILED (more than {AGREEMENT_TOL:g}; the file's observation layout "
                                               f"or metadata is not the bundle's)"), flush=True)
    out = ev.evaluate(progress=not args.quiet)
    s = out["summary"]
    print("\n" + f"{'file':40s} " + " ".join(f"{c:>7s}" for c in COLUMNS))
    print(f"{os.path.basename(args.onnx)[:40]:40s} " + " ".join(f"{_fmt(s.get(c)):>7s}" for c in COLUMNS))
    print("(errors divided by MC as in the paper; raw values in the JSON as <name>_raw)")
    print(f"base_lin_vel at the pelvis vs at the IMU site along the trials' states: max |difference| "
          f"{s['base_lin_vel_gap_max']:.3f} m/s, rms {s['base_lin_vel_gap_rms']:.3f} m/s (means over the trials)")
    if args.json:
        dest = Path(args.json)
        dest.parent.mkdir(parents=True, exist_ok=True)
        results = {"onnx": str(args.onnx), "policy": ev.policy.meta.get("pmx_policy"), "align": args.align,
                   "base_velocity": args.base_velocity, "reset_action": args.reset_action,
                   "action_agreement": agreement,
                   "reference": args.reference_label,
                   "settings": _settings(args),
                   "motions": {str(args.motion or args.onnx): out}}
        with open(dest, "w") as f:
            json.dump(results, f, indent=1, default=lambda o: o.item() if hasattr(o, "item") else str(o))
        print(f"[pmx.eval] results -> {dest}")
    return 1 if agreement is not None and agreement["max_abs"] > AGREEMENT_TOL else 0


def _default(fn, name: str):
    """The default of ``fn``'s parameter ``name``: a flag that passes a value to it defaults to it, written once."""
    return inspect.signature(fn).parameters[name].default


def _flat(groups) -> list[str]:
    """A repeatable multi-value flag's values (``--motion a b --motion c``: one tuple per use) in order."""
    return [m for group in groups for m in group]


def _settings(args) -> dict:
    """The evaluation's options as its result JSON records them (the trial settings inline)."""
    out = {k: v for k, v in dataclasses.asdict(args).items() if k != "trial"}
    for k in ("motion", "ground_truth"):
        if isinstance(args, PolicyArgs):
            out[k] = _flat(out[k])
    return {**out, **dataclasses.asdict(args.trial)}


Motions = Annotated[tyro.conf.UseAppendAction[tuple[tuple[str, ...], ...]], tyro.conf.arg(metavar="MOTION [MOTION ...]")]
Trials = tyro.conf.OmitArgPrefixes[EvalSettings]


@dataclasses.dataclass(frozen=True)
class PolicyArgs:
    """evaluate a policy bundle in CPU MuJoCo"""
    run: str
    """run directory (with policy/) or a policy bundle folder"""
    motion: Motions = ()
    """motion files, folders (searched recursively for .csv/.npz) or globs; repeatable (required)"""
    jobs: int = 1
    """worker processes over the clips (results identical to --jobs 1)"""
    input_fps: float | None = None
    """frame rate of .csv motions"""
    trial: Trials = EvalSettings()
    """trial settings (pmx.eval.rollout.EvalSettings)"""
    ground_truth: Motions = ()
    """also judge every trial against these motions (matched by clip name): WMPJPE_gt and FCA_gt; repeatable"""
    reference_label: str = "reference"
    """name of the reference source in tables (e.g. 'Optical MoCap', 'FRAPPE++')"""
    json: str | None = None
    """result file (default RUN/eval/<reference-label>.json for a run folder)"""
    video: str | None = None
    """render trial 0 of the first clip, policy beside reference (.mp4 or .gif)"""
    video_width: int = _default(render_frames, "width")
    """width of each side of the video"""
    video_height: int = _default(render_frames, "height")
    """height of the video"""
    video_stride: int = 2
    """render every k-th control step (2: a 25 fps video)"""
    video_quality: Quality = _default(render_frames, "quality")
    """fast: no shadows/reflections/multisampling (software rendering); high: the scene's own"""
    quiet: bool = False
    """no progress bars"""


@dataclasses.dataclass(frozen=True)
class TableArgs:
    """the paper's Reference x Control Policy table from saved results"""
    runs: tuple[str, ...]
    """run folders (their eval/*.json) or result JSON files"""
    motions: tuple[str, ...] = ()
    """only these motions (path, file name or stem)"""
    labels: tuple[str, ...] | None = None
    """one Control Policy name per --runs entry (default: the policy of each result)"""
    aggregate: Annotated[bool, ROWS] = False
    """each result's duration-weighted aggregate over its clips (library evaluation)"""
    per_clip: Annotated[bool, ROWS] = False
    """one row per result and clip"""
    format: table.Format = _default(table.format_table, "fmt")
    """output format"""
    group: table.Group = _default(table.format_table, "group")
    """rows compared within (best/second marks): same reference, same policy, or all"""


@dataclasses.dataclass(frozen=True)
class WorstArgs:
    """bar chart of the clips with the lowest SR/MC in a library evaluation"""
    result: Annotated[tyro.conf.Positional[str], tyro.conf.arg(metavar="RESULT")]
    """a `python -m pmx.eval policy` result JSON"""
    out: str = "worst.png"
    """image file (png, pdf, svg)"""
    n: int = _default(plot_worst, "n")
    """how many clips"""
    by: Metric = _default(plot_worst, "by")
    """rank by this metric (ties by the other)"""


@dataclasses.dataclass(frozen=True)
class OnnxArgs:
    """drive the robot through a BeyondMimic-layout ONNX file alone (onnxruntime)"""
    onnx: str
    """policy_beyondmimic.onnx (python -m pmx.rl.onnx_export RUN --format beyondmimic)"""
    motion: str | None = None
    """motion file to judge against (default: the clip baked into the file)"""
    input_fps: float | None = None
    """frame rate of a .csv --motion"""
    align: AlignMode = _default(OnnxEvaluator, "align")
    """controller: the clip aligned to the robot by the anchor's position and yaw at reset; none: its own frame"""
    base_velocity: BaseVelocityPoint = _default(OnnxEvaluator, "base_velocity")
    """where base_lin_vel/base_ang_vel are read: pelvis (the controller's estimate) or imu (pmx's training)"""
    reset_action: ResetAction = _default(OnnxEvaluator, "reset_action")
    """the first step's last action: controller (the reset run's output) or zero (as in training)"""
    bundle: str | None = None
    """the run the file was exported from: first compare their actions on the same states (status 1 if they differ)"""
    trial: Trials = EvalSettings()
    """trial settings (pmx.eval.rollout.EvalSettings)"""
    reference_label: str = "ONNX file"
    """name of this evaluation in `pmx.eval table` (its reference column)"""
    json: str | None = None
    """result file (readable by `pmx.eval table`)"""
    quiet: bool = False
    """no progress bars"""


@dataclasses.dataclass(frozen=True)
class MocapUnavailable:
    """``mocap`` when ``pmx.eval.mocap`` cannot be imported: listed, and running it fails naming the package."""


def _mocap():
    """``(pmx.eval.mocap, None)``, or ``(None, the ImportError)`` of a broken install."""
    try:
        from pmx.eval import mocap
    except ImportError as e:
        return None, e
    return mocap, None


PROG = "python -m pmx.eval"


def usage_error(message: str) -> SystemExit:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return SystemExit(2)


def parse(argv=None):
    """The subcommand's options (a ``PolicyArgs``, ``TableArgs``, ``WorstArgs``, ``OnnxArgs`` or
    ``pmx.eval.mocap.MocapArgs``); a bad value: a message naming the flag, SystemExit(2)."""
    mocap, error = _mocap()
    if mocap is None:
        missing = error.name or str(error)
        mocap_cmd = subcommand("mocap", MocapUnavailable, description=f"unavailable: cannot import {missing!r}")
    else:
        mocap_cmd = subcommand("mocap", mocap.MocapArgs)
    args = parse_subcommands([subcommand("policy", PolicyArgs), subcommand("table", TableArgs),
                              subcommand("worst", WorstArgs), subcommand("onnx", OnnxArgs), mocap_cmd],
                             argv, PROG, __doc__)
    if isinstance(args, PolicyArgs) and not args.motion:
        raise usage_error("policy: the following arguments are required: --motion")
    if mocap is not None and isinstance(args, mocap.MocapArgs) and not args.pred:
        raise usage_error("mocap: the following arguments are required: --pred")
    return args


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    mocap, error = _mocap()
    if argv[:1] == ["mocap"] and mocap is None:   # whatever follows: the error names the package
        print(f"error: python -m pmx.eval mocap needs the package {error.name or str(error)!r}, which cannot be "
              f"imported ({error}); install it (pip install -e .) and try again", file=sys.stderr)
        return 2
    args = parse(argv)
    if mocap is not None and isinstance(args, mocap.MocapArgs):
        return mocap.run(args)
    return {PolicyArgs: cmd_policy, TableArgs: cmd_table, WorstArgs: cmd_worst, OnnxArgs: cmd_onnx}[type(args)](args)


if __name__ == "__main__":
    sys.exit(main())
