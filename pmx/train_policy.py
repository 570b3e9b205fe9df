"""``python -m pmx.train_policy``: train a PSP, BeyondMimic or PBHC tracking policy for the G1 in MJX.

    python -m pmx.train_policy --motion clip.npz --policy psp --num-envs 4096 --iterations 2000 --out runs/clip_psp
    python -m pmx.train_policy --motion ../shared/data/g1_moves --input-fps 30 ...   # a motion library
    python -m pmx.train_policy ... --resume          # continue bit-for-bit from the last checkpoint
    python -m pmx.train_policy ... --export-portable state.npz                     # also write the portable state
    python -m pmx.train_policy ... --resume-portable state.npz --out runs/next      # continue it elsewhere

``--motion`` takes one or more files, folders or globs: one policy is trained on all their clips
(docs/training.md, "Motion libraries"). Without ``--motion`` it trains on pmx's bundled synthetic
default motion (``pmx.motion.default_motion``). The run directory receives ``config.json``,
``metrics.jsonl`` (and ``clips.jsonl`` for a library), TensorBoard events (``tb/``), orbax
checkpoints (``checkpoints/``), the exported policy bundle (``policy/``) and PNG plots.
``--export-portable`` / ``--resume-portable``: the training state without the per-world arrays, a
file of a few MB that can move between machines (``pmx.rl.portable``; docs/training.md,
"Continuing on another machine").
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Annotated, Literal

import jax
import numpy as np
import tyro

from pmx.control_rate import CONTROL_FPS
from pmx.flag_types import OptionalPositiveFloat, PositiveInt, flag_value
from pmx.g1 import constants as g1
from pmx.motion import MotionFileError
from pmx.motion.library import DEFAULT_MOTION_SOURCE, MotionLibrary, load_library
from pmx.rl import curriculum as cur
from pmx.rl import portable
from pmx.rl.bundle import save_bundle
from pmx.rl.compare import load_rows
from pmx.rl.logging import PolicyLogger, write_plots
from pmx.rl.onnx_export import export_onnx
from pmx.rl import ppo_config
from pmx.rl.ppo_config import PPOConfig
from pmx.rl.train import (LIBRARY_FILE, Trainer, check_library, env_steps_per_iteration, resume,
    save_library_record)
from pmx.run.checkpoint import Checkpointer, CheckpointError
from pmx.run.stop import StopRequest
from pmx.sim import config as env_config, observations
from pmx.sim.commands import reference_bytes
from pmx.sim.tracking_env import TrackingEnv


@dataclasses.dataclass(frozen=True)
class TrainPolicyArgs:
    """The command's options: each field a flag (tyro; ``--help`` shows the docstrings), each default
    written once, here or in the config dataclass a field nests. ``iterations`` and
    ``checkpoint_every`` are not part of config.json: a resumed run may change them."""
    out: str
    """run directory"""
    motion: Annotated[tuple[str, ...], tyro.conf.arg(metavar="MOTION [MOTION ...]",
                                                     help_behavior_hint="(default: the bundled synthetic motion)")] = ()
    """motion files (.npz pmx/BeyondMimic, Unitree .csv), folders (searched recursively), globs: a clip or a library"""
    input_fps: OptionalPositiveFloat = None
    """frame rate of .csv motions"""
    policy: Literal["psp", "beyondmimic", "pbhc"] = "psp"
    """psp: BeyondMimic + pressure reward and curriculum; beyondmimic; pbhc: KungfuBot's (docs/pbhc.md)"""
    resume: bool = False
    """continue from the last checkpoint in --out"""
    export_portable: Annotated[str | None, tyro.conf.arg(metavar="FILE")] = None
    """also write the portable training state (a few MB) to FILE at the end and when a stop request ends the run"""
    resume_portable: Annotated[str | None, tyro.conf.arg(metavar="FILE")] = None
    """start a new run in --out from a portable training state (--export-portable), the worlds reset afresh"""
    iterations: PositiveInt = 1000
    """training iterations (a resumed run continues up to this number)"""
    checkpoint_every: PositiveInt = 50
    """save a checkpoint every this many iterations (and after the last)"""
    impl: env_config.Impl = env_config.EnvConfig.impl
    """MJX physics implementation: jax, warp (MJX-Warp: pip install -e '.[warp]') or auto (docs/environment.md)"""
    state_estimation: bool = env_config.EnvConfig.state_estimation
    """the policy observes the base linear velocity and the anchor position; --no-state-estimation drops both
    (BeyondMimic's variant for robots without a base-velocity estimate: 154 inputs instead of 160)"""
    """MJX physics implementation: jax, warp (MJX-Warp: pip install -e '.[warp]') or auto (docs/environment.md)"""
    pressure_weight: float = env_config.PressureRewardConfig.weight
    """psp: weight w of the pressure-offset reward (pmx.sim.config.PressureRewardConfig)"""
    pressure_std: float = env_config.PressureRewardConfig.std
    """psp: std of the pressure-offset reward"""
    tracking_alpha: Annotated[float | None, tyro.conf.arg(
        metavar="FLOAT", help_behavior_hint="(default: pmx.sim.config.AdaptiveTrackingConfig.alpha)")] = None
    """pbhc: EMA rate of the adaptive tracking factors in [0, 1]; 0 keeps them at their start values (ablation)"""
    ppo: tyro.conf.OmitArgPrefixes[PPOConfig] = PPOConfig()
    """PPO (pmx.rl.ppo_config.PPOConfig; under --policy pbhc its defaults are PBHC's, ppo_config.PBHC_PPO)"""
    curriculum: tyro.conf.OmitArgPrefixes[cur.CurriculumConfig] = cur.CurriculumConfig()
    """PSP curriculum (pmx.rl.curriculum.CurriculumConfig)"""


PROG = "python -m pmx.train_policy"


def usage_error(message: str) -> SystemExit:
    """``error: <message>`` on stderr and the exit status of a usage error (2), as tyro's own errors."""
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return SystemExit(2)


def policy_defaults(argv) -> TrainPolicyArgs:
    """The command's defaults for the ``--policy`` among ``argv``: the PPO settings of that policy
    (``pmx.rl.ppo_config.for_policy``: PBHC's under pbhc), so ``--help`` shows them and a flag given
    overrides them."""
    policy = flag_value(argv, "--policy", TrainPolicyArgs.policy, ppo_config.POLICY_PPO)
    return TrainPolicyArgs(out=tyro.MISSING, ppo=ppo_config.for_policy(policy))


def parse_args(argv=None) -> TrainPolicyArgs:
    """The command's options (``--help``: print them and exit 0); a bad value or a rule between flags
    broken: a message naming the flag on stderr and SystemExit(2)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = tyro.cli(TrainPolicyArgs, args=argv, prog=PROG, description=__doc__, default=policy_defaults(argv))
    if args.tracking_alpha is not None and (args.policy != "pbhc" or not 0.0 <= args.tracking_alpha <= 1.0):
        raise usage_error(f"--tracking-alpha {args.tracking_alpha:g} needs --policy pbhc and a value in [0, 1]")
    if not args.state_estimation and args.policy == "pbhc":
        raise usage_error("--no-state-estimation is for psp and beyondmimic: pbhc's actor observes neither the base "
                          "linear velocity nor the anchor position (docs/pbhc.md)")
    if args.resume and args.resume_portable:
        raise usage_error("--resume continues the run in --out, --resume-portable starts a new one: give one of them")
    return args


def configs(args: TrainPolicyArgs):
    """The environment, PPO and curriculum configs of the parsed ``args`` (no motion, no env built)."""
    if args.policy == "psp":
        env_cfg = env_config.psp(args.pressure_weight, args.pressure_std)
    else:
        env_cfg = {"beyondmimic": env_config.beyondmimic, "pbhc": env_config.pbhc}[args.policy]()
    if args.tracking_alpha is not None:
        env_cfg = dataclasses.replace(env_cfg, tracking=dataclasses.replace(env_cfg.tracking,
                                                                            alpha=args.tracking_alpha))
    env_cfg = dataclasses.replace(env_cfg, impl=args.impl, state_estimation=args.state_estimation)
    ccfg = dataclasses.replace(args.curriculum, enabled=args.policy == "psp")
    return env_cfg, args.ppo, ccfg


def build(args):
    """``(library, motion_src, env, ppo, ccfg)``: ``motion_src`` names what ``--motion`` gave (one
    resolved path for one file, as runs before motion libraries recorded it; else the list)."""
    if args.motion:
        library = load_library(args.motion, input_fps=args.input_fps)
        srcs = [str(Path(m).resolve()) for m in args.motion]
        motion_src = srcs[0] if len(srcs) == 1 else srcs
    else:
        motion_src = DEFAULT_MOTION_SOURCE
        library = MotionLibrary.default()
    if abs(library.fps - CONTROL_FPS) > 1e-6:
        raise ValueError(f"motion library at {library.fps:g} fps, the control rate is {CONTROL_FPS:g}")
    env_cfg, ppo, ccfg = configs(args)
    env = TrackingEnv(library, env_cfg)
    return library, motion_src, env, ppo, ccfg


# the config.json entries that --resume requires to be unchanged (the library is compared clip by
# clip first, pmx.rl.train.check_library); "impl": a checkpoint holds the worlds' physics data of
# one implementation; "adaptive_tracking": PBHC's factors continue under the rule they followed
RESUME_KEYS = ("motion", "policy", "num_frames", "ppo", "curriculum", "rewards", "scene", "impl", "actor",
               "vector_reward", "state_estimation", "adaptive_tracking")
# what a config.json written before an entry existed stands for: every run before --impl ran MJX-JAX;
# before PBHC's actor and reward vectorisation (issue 30) every run had BeyondMimic's actor and one
# value head, so a pbhc run of then cannot continue as today's pbhc
LEGACY_CONFIG = {"impl": "jax", "actor": dataclasses.asdict(env_config.ProprioObsConfig()), "vector_reward": False,
                 "state_estimation": True,   # (before --state-estimation every run observed both terms)
                 "adaptive_tracking": dataclasses.asdict(env_config.AdaptiveTrackingConfig())}   # (off before PBHC)


# --resume-portable: the same but the motion's paths, which differ between machines (the library
# record, clip names, frame counts, content hashes, stands for the motion), and the physics
# implementation: a portable state holds no per-world physics data, so a run trained under one
# implementation continues under the other
PORTABLE_RESUME_KEYS = tuple(k for k in RESUME_KEYS if k not in ("motion", "impl"))


# what a config.json entry written before one of its fields existed stands for: before issue 36
# every run trained with Brax's PPO loss, one gradient clip and a normaliser that never froze
# (pmx.rl.ppo_config.PPOConfig)
LEGACY_FIELDS = {"ppo": {"advantage": "brax", "grad_clip": "global", "normalizer_until": None}}


def resume_mismatch(old: dict, new: dict, keys=RESUME_KEYS) -> str | None:
    """The first of ``keys`` in which a run's saved config.json ``old`` (an entry it lacks: its
    ``LEGACY_CONFIG`` value; a field an entry lacks: its ``LEGACY_FIELDS`` value) and the config of
    the resuming command ``new`` (``run_config``) differ (compared as JSON), else None."""
    for key in keys:
        was = old.get(key, LEGACY_CONFIG.get(key))
        if isinstance(was, dict) and key in LEGACY_FIELDS:
            was = {**LEGACY_FIELDS[key], **was}
        if json.dumps(was, sort_keys=True) != json.dumps(json.loads(json.dumps(new[key])), sort_keys=True):
            return key
    return None


def check_portable(meta: dict, config: dict, where: Path) -> None:
    """A ``CheckpointError`` naming the portable state file ``where`` unless its run (``meta``,
    ``pmx.rl.portable.load``) had this command's library and ``PORTABLE_RESUME_KEYS`` (``config``,
    ``run_config``): the library clip by clip first."""
    check_library(meta.get("library") or {}, config["library"], where)
    key = resume_mismatch(meta.get("config") or {}, config, PORTABLE_RESUME_KEYS)
    if key is not None:
        raise portable.PortableError(f"{where}: --resume-portable with a different {key!r} than the exported run's")


def run_config(args, motion_src, env, ppo, ccfg) -> dict:
    return {"motion": motion_src, "library": env.library.record(), "input_fps": args.input_fps,
            "policy": args.policy, "num_frames": env.num_frames, "fps": env.fps,
            "ppo": dataclasses.asdict(ppo), "curriculum": dataclasses.asdict(ccfg),
            "rewards": {"weights": env.cfg.rewards.weights, "stds": env.cfg.rewards.stds},
            "adaptive_tracking": dataclasses.asdict(env.cfg.tracking), "critic_terms": list(env.critic_terms),
            "scene": dataclasses.asdict(env.cfg.scene), "friction": list(env.cfg.randomization.friction),
            "impl": env.impl, "actor": dataclasses.asdict(env.cfg.actor), "vector_reward": env.cfg.vector_reward,
            "state_estimation": env.cfg.state_estimation}


def bundle_metadata(env: TrackingEnv, ppo: PPOConfig, policy: str, motion_src, input_fps: float | None = None) -> dict:
    return {
        "robot": "unitree_g1_29dof", "policy": policy, "motion": motion_src,
        "library": env.library.record(), "input_fps": input_fps,
        "joint_names": list(g1.JOINT_NAMES), "body_names": list(g1.BODY_NAMES),
        "default_joint_pos": [float(x) for x in np.asarray(env.default_joint_pos)],
        "action_scale": [float(x) for x in np.asarray(env.action_scale)],
        "kp": [g1.kp(j) for j in g1.JOINT_NAMES], "kd": [g1.kd(j) for j in g1.JOINT_NAMES],
        "effort_limit": [g1.effort_limit(j) for j in g1.JOINT_NAMES],
        "ctrl_dt": env.cfg.ctrl_dt, "sim_dt": env.cfg.scene.timestep, "n_substeps": env.n_substeps,
        "observation_terms": list(env.policy_terms),
        "observation_layout": env.policy_layout(),
        # PBHC's actor: observation_terms are one frame's, the policy sees it and this many frames before
        "observation_history": env.cfg.actor.history if env.proprio is not None else 0,
        "state_estimation": env.cfg.state_estimation,
        "activation": ppo.activation, "policy_hidden": list(ppo.policy_hidden),
        "advantage": ppo.advantage,   # the PPO update it trained under (PPOConfig.advantage)
        # the run's whole environment config (scene, pressure, noise, reset, randomisation and pushes,
        # terminations): what pmx.eval rebuilds its evaluation from (pmx.eval.rollout.bundle_env_config)
        "env_config": env_config.to_record(env.cfg),
        "impl": env.impl,   # the physics implementation the policy trained under (env_config's impl resolved)
    }


def main(argv=None) -> int:
    args = parse_args(argv)
    run_dir = Path(args.out)
    try:
        library, motion_src, env, ppo, ccfg = build(args)
    except (MotionFileError, ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    cfg_dict = run_config(args, motion_src, env, ppo, ccfg)
    cfg_file = run_dir / "config.json"
    if args.resume_portable:   # read and checked before anything compiles
        try:
            portable_arrays, portable_meta = portable.load(args.resume_portable)
            check_portable(portable_meta, cfg_dict, Path(args.resume_portable))
        except CheckpointError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    if args.resume:
        if not cfg_file.is_file():
            print(f"error: {cfg_file}: no run to resume", file=sys.stderr)
            return 2
        old_cfg = json.loads(cfg_file.read_text())
        try:   # the clips first: a named error saying which differ
            stored = run_dir / "checkpoints" / LIBRARY_FILE
            if stored.is_file():
                check_library(json.loads(stored.read_text()), cfg_dict["library"], stored)
            if "library" in old_cfg:
                check_library(old_cfg["library"], cfg_dict["library"], cfg_file)
        except CheckpointError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        key = resume_mismatch(old_cfg, cfg_dict)
        if key is not None:
            print(f"error: {cfg_file}: --resume with a different {key!r} than the run was started with", file=sys.stderr)
            return 2
    elif cfg_file.is_file() and (run_dir / "checkpoints").exists():
        print(f"error: {run_dir} already holds a run; pass --resume to continue it or choose another --out",
              file=sys.stderr)
        return 2
    dev = jax.devices()[0]
    n_dev = len(jax.local_devices())
    mem = reference_bytes(env.ref)
    what = (f"{motion_src}: {env.num_frames} frames at {env.fps:g} fps" if library.num_clips == 1 else
            f"a library of {library.num_clips} clips ({library.durations.sum():.1f} s in all, {library.frame_counts.min()}"
            f"-{library.max_frames} frames at {env.fps:g} fps)")
    print(f"[pmx] {args.policy} on {what}; reference on device {mem / 2 ** 20:.1f} MiB, "
          f"{ppo.num_envs} envs on {n_dev} x {dev.device_kind} (MJX-{env.impl}); compiling the training iteration ...",
          flush=True)
    t0 = time.perf_counter()
    try:
        trainer = Trainer(env, ppo, ccfg)
    except ValueError as e:   # settings this machine cannot train (e.g. MJX-Warp on several devices)
        print(f"error: {e}", file=sys.stderr)
        return 2
    start = 0
    if args.resume_portable:
        try:
            ts = portable.restore(trainer, portable_arrays, Path(args.resume_portable))
        except CheckpointError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        start = int(ts.iteration)
        print(f"[pmx] started from the portable state {args.resume_portable} ({portable.describe(portable_meta)}): "
              f"the learning state as exported, every world reset afresh", flush=True)
    else:
        ts = trainer.init()
    # the run folder is made once every check before training has passed: a refused command leaves none
    run_dir.mkdir(parents=True, exist_ok=True)
    written_cfg = dict(cfg_dict)
    if args.resume_portable:
        written_cfg["resumed_from_portable"] = {"file": str(Path(args.resume_portable).resolve()),
                                                "iteration": portable_meta["iteration"]}
    cfg_file.write_text(json.dumps(written_cfg, indent=1, default=str))
    ckpt = Checkpointer(run_dir / "checkpoints", mismatch_hint="different --num-envs or motion?")
    save_library_record(ckpt.directory, cfg_dict["library"])
    if args.resume:
        try:   # the newest intact checkpoint, of this or the older layout (pmx.rl.train.migrate_checkpoint)
            ts, start, damaged = resume(ckpt, ts, report=lambda msg: print(f"warning: {msg}", file=sys.stderr,
                                                                             flush=True))
            ts = trainer.place(ts)
        except CheckpointError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        print(f"[pmx] resumed from iteration {start}" + (f", the newest intact checkpoint (damaged: "
              f"{', '.join(map(str, damaged))})" if damaged else ""), flush=True)
        for p in ckpt.remove_unfinished():
            print(f"[pmx] removed {p}: a checkpoint whose save was cut short", flush=True)
    carried_logs = []
    if args.resume_portable:   # the exported run's learning curves, up to the state's iteration
        carried_logs = portable.restore_logs(portable_meta, run_dir, start)
        if carried_logs:
            print(f"[pmx] {', '.join(carried_logs)}: the exported run's rows up to iteration {start}, "
                  f"continued here", flush=True)
    cont = args.resume or bool(carried_logs)
    logger = PolicyLogger(run_dir, append=cont, resume_from=start if cont else None,
                          clip_names=library.names)
    if "metrics.jsonl" in carried_logs:   # tb/ is this machine's: give it the carried rows too
        logger.replay_tensorboard(load_rows(run_dir / "metrics.jsonl"))

    per_iter = env_steps_per_iteration(ppo)
    it = start
    # SIGTERM / Ctrl-C: finish the iteration and any checkpoint being written, save, export, exit 130;
    # a second one stops at once (see pmx.run.stop)
    stop = StopRequest("iteration").install()
    where = f"iteration {it + 1}"
    try:
        # the next iteration is dispatched before this one's metrics are read, so that the device computes
        # it while the host logs and checkpoints (no idle device between iterations, no host sync inside
        # one); a stop request ends the run after the iteration being read, logged and saved, and the
        # one dispatched ahead of it is dropped (as if it had not started)
        pending = trainer.iteration(ts) if it < args.iterations and not stop else None
        while pending is not None:
            where = f"iteration {it + 1}"
            ts, metrics = pending
            it += 1
            pending = trainer.iteration(ts) if it < args.iterations and not stop else None
            metrics = jax.device_get(metrics)
            if it == start + 1:
                print(f"[pmx] first iteration (compile + run) took {time.perf_counter() - t0:.1f} s", flush=True)
            msg = ""
            if metrics["curriculum/switched"] > 0:
                msg = (f"curriculum: stage 2 from iteration {it} ({ccfg.switch_metric} "
                       f"{metrics['curriculum/switch_metric']:.4f} > {ccfg.switch_threshold})")
            logger.log(it, it * per_iter, per_iter, metrics, msg)
            if it % args.checkpoint_every == 0 or it == args.iterations:
                where = f"the checkpoint of iteration {it}"
                ckpt.save(it, ts)
            if stop:
                pending = None
        logger.close()
        if stop and it == start:
            print(f"\n[pmx] {stop.name}: stopped before iteration {it + 1} finished, nothing new to save; "
                  f"{ckpt.final_note()}", file=sys.stderr)
            return 130
        if stop and it != ckpt.latest_step():
            where = f"the checkpoint of iteration {it}"
            ckpt.save(it, ts)   # the state after the last completed iteration is consistent
        final = ckpt.final_note()
        where = f"the export of iteration {it}"
        plots = export(run_dir, ts, env, ppo, args.policy, motion_src, args.input_fps)
        if args.export_portable:
            where = f"the portable export of iteration {it}"
            written = portable.save(args.export_portable, ts, written_cfg, run_dir=run_dir)
            print(f"[pmx] portable training state of iteration {it}: {written} ({portable.size_note(written)}; "
                  f"continue elsewhere with --resume-portable)", flush=True)
    except KeyboardInterrupt:   # a second request (or one from outside the handlers): stop now
        logger.close()
        print(f"\n[pmx] stopped at once during {where}; {ckpt.final_note()}", file=sys.stderr)
        return 130
    finally:
        stop.restore()
    ckpt.close()
    if it < args.iterations:
        print(f"\n[pmx] {stop.name}: stopped after iteration {it}; {final}; policy bundle of iteration {it} in "
              f"{run_dir / 'policy'}{', plots ' + ', '.join(p.name for p in plots) if plots else ''}", file=sys.stderr)
        return 130
    print(f"[pmx] done: {it} iterations, {it * per_iter:,} env steps")
    for line in next_steps(run_dir):
        print(line)
    return 0


def _python() -> str:
    """This interpreter as a user would type it here: relative to the current folder when inside it."""
    exe = Path(sys.executable)
    return str(exe.relative_to(Path.cwd())) if exe.is_relative_to(Path.cwd()) else str(exe)


def next_steps(run_dir: Path) -> list[str]:
    """The end of a finished run's output: what the run folder holds, and the commands that
    evaluate the policy on its own motion and render a video of it."""
    made = sorted(p.name + ("/" if p.is_dir() else "") for p in run_dir.iterdir())
    bundle = sorted(p.name for p in (run_dir / "policy").iterdir())
    py = _python()
    return [f"[pmx] made {run_dir}: {', '.join(made)} (policy/: {', '.join(bundle)})",
            "[pmx] next, evaluate it in CPU MuJoCo on the motion it was trained on, then render trial 0 beside "
            "its reference:",
            f"    {py} -m pmx.eval policy --run {run_dir} --trials 4",
            f"    {py} -m pmx.eval policy --run {run_dir} --trials 1 --video {run_dir / 'trial0.mp4'}"]


def export(run_dir: Path, ts, env, ppo, policy: str, motion_src, input_fps: float | None = None) -> list[Path]:
    """The policy bundle and the PNG plots of a training state (at the end and on interruption).
    The bundle records the library's first clip (``reference/*``, what the BeyondMimic-layout ONNX
    bakes in by default; ``--clip`` exports another, ``pmx.rl.onnx_export``)."""
    cur_state = jax.device_get(ts.curriculum)
    meta = dict(bundle_metadata(env, ppo, policy, motion_src, input_fps), reference_clip=env.library.names[0])
    save_bundle(run_dir / "policy", jax.device_get(ts.params.policy), jax.device_get(ts.normalizer),
                meta, cur_state.o_human, cur_state.o_ref, reference=env.library.motions[0], reference_fps=env.fps)
    try:
        export_onnx(run_dir)
        if env.proprio is None:   # PBHC's actor observation is not BeyondMimic's: no controller-layout file
            export_onnx(run_dir, fmt="beyondmimic")   # policy_beyondmimic.onnx: motion_tracking_controller's layout
            if not env.cfg.state_estimation:   # what holosoma-inference's client can feed (docs/deployment.md)
                export_onnx(run_dir, fmt="holosoma")   # policy_holosoma.onnx
    except ImportError:
        print("[pmx] the onnx package is not installed: no policy.onnx / policy_beyondmimic.onnx "
              "(python -m pmx.rl.onnx_export RUN [--format beyondmimic|holosoma] later)")
    return write_plots(run_dir, np.asarray(cur_state.o_human), np.asarray(cur_state.o_ref), env.fps,
                       env.library.names, env.clip_frames)


if __name__ == "__main__":
    sys.exit(main())
