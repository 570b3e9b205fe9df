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

import argparse
import json
import os
import re
import sys
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")   # evaluation runs on the CPU

from pmx.control_rate import CONTROL_FPS, CTRL_DT  # noqa: E402
from pmx.motion import MotionFileError, load_motion  # noqa: E402
from pmx.eval import table  # noqa: E402
from pmx.eval.library_eval import AGGREGATE_LABEL, evaluate_library  # noqa: E402
from pmx.eval.onnx_rollout import AGREEMENT_TOL, OnnxEvaluator, action_agreement  # noqa: E402
from pmx.eval.rollout import EvalSettings, contact_label_source  # noqa: E402
from pmx.eval.table import load_result  # noqa: E402
from pmx.eval.video import check_video_path, render_frames, write_video  # noqa: E402
from pmx.eval.worst import plot_worst, worst_clips  # noqa: E402
from pmx.motion.kinematics import make_qpos  # noqa: E402
from pmx.motion.library import load_library  # noqa: E402
from pmx.rl.bundle import load_bundle  # noqa: E402

COLUMNS = ("SR", "MC", "FCA", "RPE", "RVE", "WMPJPE", "MJAE", "PMPJPE")
GT_COLUMNS = ("WMPJPE_gt", "FCA_gt")


def _fmt(v):
    return "  n/a " if v is None else f"{v:6.4f}"


def _default_json(run: str, label: str) -> Path | None:
    run = Path(run)
    if not (run / "policy").is_dir():
        return None
    slug = re.sub(r"[^A-Za-z0-9_.+-]+", "_", label).strip("_") or "reference"
    return run / "eval" / f"{slug}.json"


def cmd_policy(args) -> int:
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
    settings = EvalSettings(trials=args.trials, seed=args.seed, init_noise=not args.no_init_noise,
                            obs_noise=not args.no_obs_noise, pushes=args.pushes, fca_labels=args.fca_labels)
    try:
        library = load_library(args.motion, input_fps=args.input_fps, progress=not args.quiet)
    except (MotionFileError, ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    ground_truth = None
    if args.ground_truth:
        try:
            ground_truth = load_library(args.ground_truth, input_fps=args.input_fps, progress=False)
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
               "settings": {k: v for k, v in vars(args).items() if k != "func"}, **out,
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


def cmd_table(args) -> int:
    try:
        mode = "aggregate" if args.aggregate else "clips" if args.per_clip else "mean"
        rows = table.build_rows(args.runs, args.motions, args.labels, mode=mode)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(table.format_table(rows, args.format, args.group))
    return 0


def cmd_worst(args) -> int:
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


def cmd_onnx(args) -> int:
    settings = EvalSettings(trials=args.trials, seed=args.seed, init_noise=not args.no_init_noise,
                            obs_noise=not args.no_obs_noise, pushes=args.pushes, fca_labels=args.fca_labels)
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
                   "settings": {k: v for k, v in vars(args).items() if k != "func"},
                   "motions": {str(args.motion or args.onnx): out}}
        with open(dest, "w") as f:
            json.dump(results, f, indent=1, default=lambda o: o.item() if hasattr(o, "item") else str(o))
        print(f"[pmx.eval] results -> {dest}")
    return 1 if agreement is not None and agreement["max_abs"] > AGREEMENT_TOL else 0


def make_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m pmx.eval", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    pp = sub.add_parser("policy", help="evaluate a policy bundle in CPU MuJoCo")
    pp.add_argument("--run", required=True, help="run directory (with policy/) or a policy bundle folder")
    pp.add_argument("--motion", action="extend", nargs="+", required=True,
                    help="motion files, folders (searched recursively for .csv/.npz) or globs; repeatable")
    pp.add_argument("--jobs", type=int, default=1,
                    help="worker processes over the clips (results identical to --jobs 1)")
    pp.add_argument("--input-fps", type=float, help="frame rate of .csv motions")
    _add_trial_args(pp)
    pp.add_argument("--ground-truth", action="extend", nargs="+", metavar="MOTION",
                    help="also judge every trial against these motions (files, folders, globs; matched to "
                         "the --motion clips by clip name, same frame count): WMPJPE_gt to their robot "
                         "motion and FCA_gt against their contact labels, e.g. the ground-truth retarget "
                         "of a policy trained on an estimate")
    pp.add_argument("--reference-label", default="reference",
                    help="name of the reference source in tables (e.g. 'Optical MoCap', 'FRAPPE++')")
    pp.add_argument("--json", help="result file (default RUN/eval/<reference-label>.json for a run folder)")
    pp.add_argument("--video", help="render trial 0 of the first clip, policy beside reference (.mp4 or .gif)")
    pp.add_argument("--video-width", type=int, default=480)
    pp.add_argument("--video-height", type=int, default=360)
    pp.add_argument("--video-stride", type=int, default=2, help="render every k-th control step (2: a 25 fps video)")
    pp.add_argument("--video-quality", choices=("fast", "high"), default="fast",
                    help="fast: no shadows/reflections/multisampling (software rendering); high: the scene's own")
    pp.add_argument("--quiet", action="store_true")
    pp.set_defaults(func=cmd_policy)
    pt = sub.add_parser("table", help="the paper's Reference x Control Policy table from saved results")
    pt.add_argument("--runs", nargs="+", required=True, help="run folders (their eval/*.json) or result JSON files")
    pt.add_argument("--motions", nargs="*", help="only these motions (path, file name or stem)")
    pt.add_argument("--labels", nargs="+", help="one Control Policy name per --runs entry (default: the policy of each result)")
    rows = pt.add_mutually_exclusive_group()
    rows.add_argument("--aggregate", action="store_true",
                      help="each result's duration-weighted aggregate over its clips (library evaluation)")
    rows.add_argument("--per-clip", action="store_true", help="one row per result and clip")
    pt.add_argument("--format", choices=("text", "markdown", "latex"), default="text")
    pt.add_argument("--group", choices=("reference", "policy", "none"), default="reference",
                    help="rows compared within (best/second marks): same reference, same policy, or all")
    pt.set_defaults(func=cmd_table)
    pw = sub.add_parser("worst", help="bar chart of the clips with the lowest SR/MC in a library evaluation")
    pw.add_argument("result", help="a `python -m pmx.eval policy` result JSON")
    pw.add_argument("--out", default="worst.png", help="image file (png, pdf, svg)")
    pw.add_argument("--n", type=int, default=10, help="how many clips")
    pw.add_argument("--by", choices=("SR", "MC"), default="SR", help="rank by this metric (ties by the other)")
    pw.set_defaults(func=cmd_worst)
    po = sub.add_parser("onnx", help="drive the robot through a BeyondMimic-layout ONNX file alone (onnxruntime)")
    po.add_argument("--onnx", required=True, help="policy_beyondmimic.onnx (python -m pmx.rl.onnx_export RUN --format beyondmimic)")
    po.add_argument("--motion", help="motion file to judge against (default: the clip baked into the file)")
    po.add_argument("--input-fps", type=float, help="frame rate of a .csv --motion")
    po.add_argument("--align", choices=("controller", "none"), default="controller",
                    help="controller: align the clip to the robot by the anchor's position and yaw at reset, "
                         "as motion_tracking_controller does; none: the clip in its own frame (as pmx.eval policy)")
    po.add_argument("--base-velocity", choices=("pelvis", "imu"), default="pelvis",
                    help="where base_lin_vel/base_ang_vel are read: pelvis (the controller's state estimate, "
                         "BeyondMimic's training) or imu (the pelvis IMU site, pmx's training)")
    po.add_argument("--reset-action", choices=("controller", "zero"), default="controller",
                    help="the first step's last action: controller (the reset run's actions output, as "
                         "motion_tracking_controller) or zero (as in training)")
    po.add_argument("--bundle", help="the run (or policy folder) the file was exported from: first compare the "
                                     "file's actions with the bundle's on the same states (exit status 1 "
                                     "when they disagree)")
    _add_trial_args(po, fca_note=" (for a file's own clip: labels from its foot geometry)")
    po.add_argument("--reference-label", default="ONNX file",
                    help="name of this evaluation in `pmx.eval table` (its reference column)")
    po.add_argument("--json", help="result file (readable by `pmx.eval table`)")
    po.add_argument("--quiet", action="store_true")
    po.set_defaults(func=cmd_onnx)
    try:
        from pmx.eval import mocap
    except ImportError as e:   # a broken install: the subcommand stays listed and says what is missing
        _unavailable_mocap(sub, e)
    else:
        mocap.add_parser(sub)
        sub.choices["mocap"].set_defaults(func=mocap.run)
    return p


def _unavailable_mocap(sub, error: ImportError) -> None:
    """``mocap`` when ``pmx.eval.mocap`` cannot be imported: running it fails naming the package."""
    missing = error.name or str(error)

    def fail(args) -> int:
        print(f"error: python -m pmx.eval mocap needs the package {missing!r}, which cannot be imported "
              f"({error}); install it (pip install -e .) and try again", file=sys.stderr)
        return 2

    # no option prefix: whatever follows ``mocap`` is taken as is, so the error names the package
    pm = sub.add_parser("mocap", help=f"unavailable: cannot import {missing!r}", prefix_chars="\0", add_help=False)
    pm.add_argument("args", nargs="*")
    pm.set_defaults(func=fail)


def _add_trial_args(parser, fca_note: str = "") -> None:
    """The trial settings shared by ``policy`` and ``onnx`` (``EvalSettings``)."""
    d = EvalSettings()   # the defaults are EvalSettings' own, written once
    parser.add_argument("--trials", type=int, default=d.trials, help=f"noisy trials (default {d.trials})")
    parser.add_argument("--seed", type=int, default=d.seed, help=f"seed of the first trial (default {d.seed})")
    parser.add_argument("--pushes", action="store_true",
                        help="kick the robot as training does (pmx.sim.randomize: linear and angular root-velocity "
                             "kicks at the run's ranges and intervals)")
    parser.add_argument("--no-obs-noise", action="store_true", help="no observation noise")
    parser.add_argument("--no-init-noise", action="store_true", help="start exactly at the reference's first frame")
    parser.add_argument("--fca-labels", choices=("human", "any"), default=d.fca_labels,
                        help="human: FCA only against labels from the human demonstration (the paper); "
                             "any: also against labels pmx derived from the reference's foot geometry" + fca_note)


def main(argv=None) -> int:
    args = make_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
