"""``python -m pmx.eval``: evaluation on the CPU.

    python -m pmx.eval policy --run runs/clip_psp [--motion clip.npz other.npz DIR 'glob*.csv' ...] \\
        [--allow-other-motion] [--input-fps 60] [--trials N] [--seed S] [--jobs N] [--pushes] [--no-obs-noise] \\
        [--no-init-noise] [--reference-label "Optical MoCap"] [--fca-labels human|any] [--ground-truth GT_DIR] \\
        [--json out.json] [--video trial0.mp4|.gif] [--video-still frame.png] [--reference-lag 0]
    python -m pmx.eval table --runs runs/a runs/b (or result JSON files) [--motions clip ...] \\
        [--aggregate | --per-clip] [--format text|markdown|latex] [--group reference|policy|none]
    python -m pmx.eval worst RESULT.json [--out FILE] [--n N] [--by SR|MC]
    python -m pmx.eval onnx --onnx runs/clip_psp/policy/policy_beyondmimic.onnx [--trials N] [--seed S] \\
        [--motion clip.csv --input-fps 60] [--align controller|none] [--base-velocity pelvis|imu] \\
        [--reset-action controller|zero] [--client pmx|holosoma] [--bundle RUN] [--env-config FILE|default] [--pushes] [--no-obs-noise] \\
        [--no-init-noise] [--fca-labels human|any] [--reference-label NAME] [--json out.json]

``policy`` runs a policy bundle in CPU MuJoCo (the C engine, not MJX) on motions (files, folders,
globs: a motion library, ``pmx.motion.library.load_library``; by default the run's own, and a clip
the run did not train on is an error without ``--allow-other-motion``: ``pmx.eval.trained_motion``),
each from its frame 0 under the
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
the same metrics; the clip is the run's own as the bundle beside the file records it, else the
file's own reference, unless ``--motion`` is given. It runs under
``--env-config``'s environment settings when given, else those the file records
(``pmx_env_config``), else the ``--bundle`` run's; a file without them and neither flag is refused. ``--bundle RUN``
first compares the file's actions with the run's policy bundle on the states of a noiseless bundle
rollout (``action_agreement``); the command exits with status 1 when they differ by more than
``AGREEMENT_TOL``. ``--client holosoma`` (the ``holosoma`` extra) runs a holosoma-layout file
(``--format holosoma``) through holosoma-inference's own ``WholeBodyTrackingPolicy`` instead
(``pmx.eval.holosoma_client``, docs/deployment.md): the same trials, pushes and metrics.
``policy --reference-lag N`` feeds the reference of frame t - N at step t (holosoma's client: 1).
"""

from __future__ import annotations

import dataclasses
import functools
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
from pmx.eval.onnx_rollout import (AGREEMENT_TOL, AlignMode, BaseVelocityPoint, Client, OnnxEvaluator,  # noqa: E402
    ResetAction, action_agreement, env_config_arg, read_metadata)
from pmx.eval.rollout import EvalSettings, contact_label_source  # noqa: E402
from pmx.eval.table import load_result  # noqa: E402
from pmx.eval.trained_motion import TrainedMotionError, check_clips, recorded_clips, trained_library  # noqa: E402
from pmx.eval.video import (VIDEO_STRIDE, Quality, check_video_path, highest_frame, render_frames,  # noqa: E402
    write_still, write_video)
from pmx.eval.worst import Metric, plot_worst, worst_clips  # noqa: E402
from pmx.motion.kinematics import make_qpos  # noqa: E402
from pmx.motion.library import load_library  # noqa: E402
from pmx.rl.bundle import load_bundle  # noqa: E402
from pmx.sim import config as env_config  # noqa: E402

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
    try:
        if args.video:
            check_video_path(args.video)
        if args.video_still:
            check_video_path(args.video_still, (".png",), "--video-still")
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
    input_fps = args.input_fps if args.input_fps is not None else bundle.meta.get("input_fps")
    try:
        library, took, notes = _policy_motion(args, bundle, input_fps)
    except (MotionFileError, ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    ground_truth = None
    if args.ground_truth:
        try:
            ground_truth = load_library(_flat(args.ground_truth), input_fps=input_fps, progress=False)
        except (MotionFileError, ValueError, FileNotFoundError) as e:
            print(f"error: --ground-truth: {e}", file=sys.stderr)
            return 2
    print(f"[pmx.eval] {args.run}: policy {bundle.meta.get('policy')}, {library.num_clips} clip(s), "
          f"{settings.trials} trials per clip, seed {settings.seed}, init noise {settings.init_noise}, obs noise "
          f"{settings.obs_noise}, pushes {settings.pushes}, FCA labels {settings.fca_labels}, {args.jobs} job(s)",
          flush=True)
    csv = any(str(src).lower().endswith(".csv") for src in library.sources)
    print(f"[pmx.eval] motion: {took}" + (f"; .csv read at {input_fps:g} fps, the bundle's input_fps"
                                           if csv and args.input_fps is None else ""), flush=True)
    for note in notes:
        print(f"[pmx.eval] note: {note}", flush=True)
    for name, motion in zip(library.names, library.motions):
        src, human = contact_label_source(motion)
        fca = src if (human or settings.fca_labels == "any") else f"unavailable for FCA ({src}-derived; --fca-labels any uses them)"
        print(f"[pmx.eval] {name}: {motion.num_frames} frames; contact labels {fca}", flush=True)
    try:
        out = evaluate_library(bundle, library, settings, jobs=args.jobs,
                               trial_progress=not args.quiet and args.jobs == 1,
                               keep_first_trial=bool(args.video or args.video_still),
                               report=lambda line: print(line, flush=True), ground_truth=ground_truth)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    results = {"run": str(args.run), "policy": bundle.meta.get("policy"), "reference": args.reference_label,
               "settings": _settings(args), "motion_taken": took, "motion_notes": notes, **out,
               "library": library.record()}
    first = next(iter(results["motions"].values()))
    if "rollout" in first:
        roll = first.pop("rollout")
        m0 = library.motions[0]
        ref_qpos = make_qpos(m0.body_pos_w[:, 0], m0.body_quat_w[:, 0], m0.joint_pos)
        contact = roll["foot_contact"]
        render = functools.partial(render_frames, roll["qpos"], ref_qpos, width=args.video_width,
                                   height=args.video_height, quality=args.video_quality,
                                   caption=lambda t: f"t {t * CTRL_DT:5.2f} s   contact L{int(contact[t][0])} "
                                                     f"R{int(contact[t][1])}")
        what = f"trial 0 of {first['name']} ({'fell' if roll['fell'] else 'completed'}"
        if args.video:
            frames = render(stride=args.video_stride)
            write_video(frames, args.video, fps=CONTROL_FPS / args.video_stride)
            print(f"[pmx.eval] video of {what}, {frames.shape[0]} frames) -> {args.video}", flush=True)
        if args.video_still:
            t, last = highest_frame(ref_qpos), roll["qpos"].shape[0] - 1
            why = "where the reference reaches highest" if t <= last else "its last frame, before the reference's highest"
            t = min(t, last)
            write_still(render(frames=[t])[0], args.video_still)
            print(f"[pmx.eval] still of {what}) at t {t * CTRL_DT:.2f} s, {why} -> {args.video_still}", flush=True)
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


def _policy_motion(args: PolicyArgs, bundle, input_fps):
    """``(library, what was taken, notes)``: the ``--motion`` clips, checked against the run's
    (``pmx.eval.trained_motion.check_clips``), or by default the run's own
    (``trained_motion.trained_library``)."""
    if not args.motion:
        library, took = trained_library(bundle, input_fps)
        return library, took, []
    library = load_library(_flat(args.motion), input_fps=input_fps, progress=not args.quiet)
    notes = check_clips(bundle, library, args.allow_other_motion)
    return library, f"--motion {' '.join(_flat(args.motion))} ({library.num_clips} clip(s))", notes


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


def _onnx_evaluator(args: OnnxArgs, motion, cfg=None, bundle=None):
    """The evaluator of ``--client``; holosoma's needs the optional extra (an ImportError naming it)."""
    if args.client == "pmx":
        return OnnxEvaluator(args.onnx, motion, args.trial, align=args.align, base_velocity=args.base_velocity,
                             reset_action=args.reset_action, cfg=cfg, bundle=bundle)
    fixed = [f"--{k.replace('_', '-')}" for k in ("base_velocity", "reset_action")
             if getattr(args, k) != _default(OnnxEvaluator, k)]
    if fixed:
        raise ValueError(f"{' and '.join(fixed)} belong{'s' if len(fixed) == 1 else ''} to --client pmx (holosoma's "
                         f"client feeds no base linear "
                         f"velocity and starts from the last action 0)")
    try:
        from pmx.eval.holosoma_client import HolosomaEvaluator
    except ImportError as e:
        raise ImportError(f"--client holosoma needs holosoma-inference, which cannot be imported ({e}): "
                          f"pip install -e '.[holosoma]'") from None
    return HolosomaEvaluator(args.onnx, motion, args.trial, align=args.align, cfg=cfg, bundle=bundle)


def cmd_onnx(args: OnnxArgs) -> int:
    settings = args.trial
    try:
        if args.motion:
            motion = load_motion(args.motion, fps=args.input_fps, target_fps=CONTROL_FPS)
            took = f"--motion {args.motion}"
        else:
            motion, took = _onnx_trained_motion(args)
        bundle = load_bundle(Path(args.bundle)) if args.bundle else None
        cfg = env_config_arg(args.env_config) if args.env_config else None
        ev = _onnx_evaluator(args, motion, cfg, bundle)
        agreement = None
        if bundle is not None:
            agreement = action_agreement(args.onnx, bundle, ev.motion, client=args.client)
            agreement = {k: v for k, v in agreement.items() if k != "per_step"}
    except (MotionFileError, ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except ImportError as e:
        print(f"error: {e}" + ("" if args.client == "holosoma" else " (pmx.eval onnx needs onnx and onnxruntime)"),
              file=sys.stderr)
        return 2
    client = ("through onnxruntime only, base velocity at the "
              f"{args.base_velocity}, first last action {args.reset_action}" if args.client == "pmx" else
              "through holosoma-inference's WholeBodyTrackingPolicy (its observation, the reference of its previous "
              "run, first last action 0)")
    print(f"[pmx.eval] {args.onnx}: policy {ev.policy.meta.get('pmx_policy', '?')} {client}, "
          f"clip {ev.policy.num_frames} frames, alignment {args.align}, {settings.trials} trials, "
          f"seed {settings.seed}, init noise "
          f"{settings.init_noise}, obs noise {settings.obs_noise}, pushes {settings.pushes}, FCA labels "
          f"{settings.fca_labels} ({ev.label_source}); environment settings: {ev.cfg_source}", flush=True)
    print(f"[pmx.eval] motion: {took}", flush=True)
    if agreement is not None:
        fed = ("base velocity at the IMU site, as trained" if args.client == "pmx" else
               "holosoma's client against the bundle fed the reference one step late, as holosoma feeds it")
        print(f"[pmx.eval] actions against the bundle {args.bundle} on {agreement['steps']} states of its noiseless "
              f"rollout ({fed}): max |difference| {agreement['max_abs']:.3g}, "
              f"rms {agreement['rms']:.3g}" + ("" if agreement["max_abs"] <= AGREEMENT_TOL else
                                               f": FAILED (more than {AGREEMENT_TOL:g}; the file's observation layout "
                                               f"or metadata is not the bundle's)"), flush=True)
    out = ev.evaluate(progress=not args.quiet)
    s = out["summary"]
    print("\n" + f"{'file':40s} " + " ".join(f"{c:>7s}" for c in COLUMNS))
    print(f"{os.path.basename(args.onnx)[:40]:40s} " + " ".join(f"{_fmt(s.get(c)):>7s}" for c in COLUMNS))
    print("(errors divided by MC as in the paper; raw values in the JSON as <name>_raw)")
    if "base_lin_vel_gap_max" in s:
        print(f"base_lin_vel at the pelvis vs at the IMU site along the trials' states: max |difference| "
              f"{s['base_lin_vel_gap_max']:.3f} m/s, rms {s['base_lin_vel_gap_rms']:.3f} m/s (means over the trials)")
    if args.json:
        dest = Path(args.json)
        dest.parent.mkdir(parents=True, exist_ok=True)
        results = {"onnx": str(args.onnx), "policy": ev.policy.meta.get("pmx_policy"), "align": args.align,
                   "client": args.client, "base_velocity": args.base_velocity, "reset_action": args.reset_action,
                   "action_agreement": agreement,
                   "reference": args.reference_label,
                   "settings": _settings(args), "env_config_source": ev.cfg_source,
                   "env_config": env_config.to_record(ev.run_cfg),
                   "motions": {str(args.motion or args.onnx): out}}
        with open(dest, "w") as f:
            json.dump(results, f, indent=1, default=lambda o: o.item() if hasattr(o, "item") else str(o))
        print(f"[pmx.eval] results -> {dest}")
    return 1 if agreement is not None and agreement["max_abs"] > AGREEMENT_TOL else 0


def _onnx_trained_motion(args: OnnxArgs):
    """``(motion or None, what was taken)`` for ``onnx`` without ``--motion``: the clip the file was
    exported with, as its policy bundle (``--bundle`` or the policy.json beside the file) records it
    (``pmx.eval.trained_motion.trained_library``: the bundled default, or its file when still there
    with the recorded content hash); else the file's own reference (None), which it carries, saying why."""
    folder = Path(args.bundle) if args.bundle else Path(args.onnx).parent
    if not args.bundle and not (folder / "policy.json").is_file():
        return None, "the file's own reference (no policy bundle beside the file)"
    bundle = load_bundle(folder)
    clips = recorded_clips(bundle)
    exported = read_metadata(args.onnx).get("pmx_motion")
    chosen = [c for c in clips if c.source == exported] or (clips if len(clips) == 1 else [])
    if not chosen:
        return None, f"the file's own reference (its clip {exported!r} is none of the clips {bundle.source} records)"
    try:
        library, took = trained_library(bundle, args.input_fps, chosen)
    except TrainedMotionError as e:
        return None, f"the file's own reference ({e})"
    return library.motions[0], took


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
    """motion files, folders (searched recursively for .csv/.npz) or globs; repeatable (default: the run's own)"""
    allow_other_motion: bool = False
    """evaluate on clips the run was not trained on (without it, such a clip is an error)"""
    jobs: int = 1
    """worker processes over the clips (results identical to --jobs 1)"""
    input_fps: float | None = None
    """frame rate of .csv motions (default: the bundle's recorded one)"""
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
    video_still: str | None = None
    """write one frame of that video as a PNG: the instant the reference reaches highest (or trial 0's last)"""
    video_width: int = _default(render_frames, "width")
    """width of each side of the video"""
    video_height: int = _default(render_frames, "height")
    """height of the video"""
    video_stride: int = VIDEO_STRIDE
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
    """motion file to judge against (default: the run's own clip, from the bundle beside the file, else the file's)"""
    input_fps: float | None = None
    """frame rate of a .csv motion (default: the bundle's recorded one)"""
    align: AlignMode = _default(OnnxEvaluator, "align")
    """controller: the clip aligned to the robot by the anchor's position and yaw at reset; none: its own frame"""
    base_velocity: BaseVelocityPoint = _default(OnnxEvaluator, "base_velocity")
    """where base_lin_vel/base_ang_vel are read: pelvis (the controller's estimate) or imu (pmx's training)"""
    reset_action: ResetAction = _default(OnnxEvaluator, "reset_action")
    """the first step's last action: controller (the reset run's output) or zero (as in training)"""
    client: Client = "pmx"
    """who feeds the file: pmx (motion_tracking_controller's loop, this evaluator's own observation) or holosoma
    (holosoma-inference's WholeBodyTrackingPolicy on a --format holosoma file; pip install -e '.[holosoma]')"""
    bundle: str | None = None
    """the run the file was exported from: first compare their actions on the same states (status 1 if they differ); its environment settings serve a file that records none"""
    env_config: Annotated[str | None, tyro.conf.arg(metavar="FILE|default")] = None
    """the environment settings (scene, noise, pushes, terminations) to run under, in place of the file's pmx_env_config or the --bundle run's: a JSON file of an EnvConfig record (a policy.json, a pmx.eval result) or 'default' (pmx's defaults)"""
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
