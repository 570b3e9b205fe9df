"""The nine commands' options (tyro over the config dataclasses, each default written once): ``--help``,
a representative parse, defaults from one place, errors that name the flag; and the one control-rate
constant. Parsing only: nothing here builds an environment or compiles."""

from __future__ import annotations

import dataclasses
import importlib.util
import inspect
import json
import re
from pathlib import Path
from types import SimpleNamespace

import pytest

from pmx.control_rate import CONTROL_FPS, CTRL_DT
from pmx.rl.curriculum import CurriculumConfig
from pmx.rl.ppo_config import PPOConfig
from pmx.sim import config as env_config, physics
from pmx.train_policy import TrainPolicyArgs, configs, parse_args, resume_mismatch, run_config

ROOT = Path(__file__).resolve().parents[1]

# the nine commands: module -> its parse function's name (each returns the parsed dataclass)
COMMANDS = {"pmx.train_policy": "parse_args", "pmx.estimator.__main__": "parse", "pmx.retarget.__main__": "parse",
            "pmx.g1.__main__": "parse", "pmx.data.__main__": "parse", "pmx.eval.__main__": "parse",
            "pmx.motion.__main__": "parse", "pmx.rl.compare": "parse", "pmx.rl.onnx_export": "parse"}
SUBCOMMANDS = {"pmx.estimator.__main__": ("train", "infer"), "pmx.data.__main__": ("synth", "convert", "info"),
               "pmx.eval.__main__": ("policy", "table", "worst", "onnx", "mocap"),
               "pmx.motion.__main__": ("info", "convert", "default")}


def _parser(module: str):
    return getattr(importlib.import_module(module), COMMANDS[module])


def _help(parse, argv, capsys) -> str:
    with pytest.raises(SystemExit) as e:
        parse([*argv, "--help"])
    assert e.value.code == 0
    return " ".join(capsys.readouterr().out.split())


def _error(parse, argv, capsys) -> str:
    with pytest.raises(SystemExit) as e:
        parse(argv)
    assert e.value.code == 2
    return " ".join(capsys.readouterr().err.split())


def _field_default(cls, name):
    return next(f.default for f in dataclasses.fields(cls) if f.name == name)


# a flag's own entry in a --help text (``_help``): the flag (and its --no- form) and its metavar
_ENTRY = r"(?:^| ){flag}(?:, --no-[\w-]+| (?:\{{[^ }}]*\}}|[A-Z]+)(?:\|[A-Z]+)*(?: [A-Z]+)*(?: \[[A-Z]+ \.\.\.\])?) "


def _help_default(text: str, flag: str) -> str:
    """The default that ``--help`` shows in ``flag``'s own entry (not wherever the same value occurs)."""
    entry = re.search(_ENTRY.format(flag=re.escape(flag)), text[text.index("-h, --help"):])
    assert entry, f"{flag}: no entry in the help"
    rest = text[text.index("-h, --help") + entry.end():]
    start = rest.index("(default: ") + len("(default: ")
    return rest[start:rest.index(")", start)]


@pytest.mark.parametrize("module", sorted(COMMANDS))
def test_every_command_has_help_and_no_argparse(module, capsys):
    parse = _parser(module)
    text = _help(parse, [], capsys)
    assert text.startswith("usage: python -m " + module.removesuffix(".__main__")), text[:80]
    for sub in SUBCOMMANDS.get(module, ()):
        assert sub in text
        assert _help(parse, [sub], capsys).startswith(f"usage: python -m {module.removesuffix('.__main__')} {sub}")
    source = Path(importlib.util.find_spec(module).origin).read_text()
    assert "argparse" not in source and "add_argument" not in source


def test_the_home_made_generator_is_gone():
    assert not (ROOT / "pmx" / "cli.py").exists()


# ------------------------------------------------------------------------------ pmx.train_policy
# flag -> (where its default is written, attribute): the one place
TRAIN_FLAGS = {
    "--iterations": (TrainPolicyArgs, "iterations"),
    "--checkpoint-every": (TrainPolicyArgs, "checkpoint_every"),
    "--num-envs": (PPOConfig, "num_envs"), "--unroll-length": (PPOConfig, "unroll_length"),
    "--num-minibatches": (PPOConfig, "num_minibatches"), "--num-epochs": (PPOConfig, "num_epochs"),
    "--seed": (PPOConfig, "seed"), "--learning-rate": (PPOConfig, "learning_rate"),
    "--pressure-weight": (env_config.PressureRewardConfig, "weight"),
    "--pressure-std": (env_config.PressureRewardConfig, "std"),
    "--switch-threshold": (CurriculumConfig, "switch_threshold"),
    "--top-percentile": (CurriculumConfig, "top_percentile"), "--kappa": (CurriculumConfig, "kappa"),
    "--impl": (env_config.EnvConfig, "impl"), "--state-estimation": (env_config.EnvConfig, "state_estimation"),
}


# where training reads each flag's value: (args, env config, PPO config, curriculum config) -> value
TRAIN_USES = {
    "--iterations": lambda a, e, p, c: a.iterations, "--checkpoint-every": lambda a, e, p, c: a.checkpoint_every,
    "--pressure-weight": lambda a, e, p, c: e.rewards.weights["foot_pressure_offset"],
    "--pressure-std": lambda a, e, p, c: e.rewards.stds["foot_pressure_offset"],
    "--impl": lambda a, e, p, c: e.impl, "--state-estimation": lambda a, e, p, c: e.state_estimation,
}


def test_train_policy_defaults_are_the_config_fields(capsys):
    """Without flags, every value training uses is its owner field's default (PPOConfig's,
    CurriculumConfig's, the pressure term's in psp()'s reward tables, the adaptive tracking rate of
    pbhc()), and --help shows that default in the flag's own entry."""
    args = parse_args(["--out", "unused"])
    env_cfg, ppo, ccfg = configs(args)
    for flag, (cls, name) in TRAIN_FLAGS.items():
        owner = _field_default(cls, name)
        use = TRAIN_USES.get(flag) or (lambda a, e, p, c, n=name, k=cls: getattr(p if k is PPOConfig else c, n))
        assert use(args, env_cfg, ppo, ccfg) == owner, flag
    assert ccfg.enabled and dataclasses.replace(ccfg, enabled=CurriculumConfig().enabled) == CurriculumConfig()
    assert args.tracking_alpha is None   # None: pbhc()'s own rate
    pbhc_cfg, _, _ = configs(parse_args(["--out", "unused", "--policy", "pbhc"]))
    assert pbhc_cfg.tracking.alpha == env_config.AdaptiveTrackingConfig.alpha
    # the RewardConfig default and psp()'s arguments name the pressure term's owner too
    assert env_config.default().rewards.stds["foot_pressure_offset"] == env_config.PressureRewardConfig.std
    assert env_config.psp().rewards.weights["foot_pressure_offset"] == env_config.PressureRewardConfig.weight
    # --help shows, in each flag's entry, the default of its field
    text = _help(parse_args, [], capsys)
    for flag, (cls, name) in TRAIN_FLAGS.items():
        assert _help_default(text, flag) == str(_field_default(cls, name)), flag
    assert _help_default(text, "--lr-bounds") == " ".join(map(str, PPOConfig.lr_bounds))
    assert "--impl {auto,jax,warp}" in text and "--policy {psp,beyondmimic,pbhc}" in text
    assert "--enabled" not in text   # CurriculumConfig.enabled: --policy sets it


def test_train_policy_flags_reach_the_configs():
    args = parse_args(["--out", "unused", "--num-envs", "12", "--unroll-length", "7", "--num-minibatches", "3",
                       "--num-epochs", "2", "--seed", "9", "--pressure-weight", "0.25", "--pressure-std", "0.8",
                       "--switch-threshold", "0.07", "--top-percentile", "35", "--kappa", "0.5",
                       "--iterations", "11", "--checkpoint-every", "4", "--policy-hidden", "64", "32",
                       "--motion", "a.npz", "b.csv", "--input-fps", "60", "--no-normalize-advantage"])
    env_cfg, ppo, ccfg = configs(args)
    assert ppo == PPOConfig(num_envs=12, unroll_length=7, num_minibatches=3, num_epochs=2, seed=9,
                            policy_hidden=(64, 32), normalize_advantage=False)
    assert ccfg == CurriculumConfig(switch_threshold=0.07, top_percentile=35.0, kappa=0.5)
    assert env_cfg == env_config.psp(0.25, 0.8)
    assert (args.iterations, args.checkpoint_every, args.motion, args.input_fps) == (11, 4, ("a.npz", "b.csv"), 60.0)
    # beyondmimic: no curriculum, no pressure reward (its flags do not apply)
    env_cfg, _, ccfg = configs(parse_args(["--out", "unused", "--policy", "beyondmimic", "--pressure-weight", "3"]))
    assert not ccfg.enabled and env_cfg == env_config.beyondmimic()
    # pbhc: --tracking-alpha replaces only the rate of pbhc()'s adaptive tracking
    env_cfg, _, _ = configs(parse_args(["--out", "unused", "--policy", "pbhc", "--tracking-alpha", "0.25"]))
    assert env_cfg == dataclasses.replace(env_config.pbhc(), tracking=dataclasses.replace(
        env_config.pbhc().tracking, alpha=0.25))
    assert configs(parse_args(["--out", "unused", "--policy", "pbhc"]))[0] == env_config.pbhc()


def test_train_policy_errors_name_the_flag(capsys):
    assert "--num-envs" in _error(parse_args, ["--out", "x", "--num-envs", "1.5"], capsys)
    assert "invalid choice 'cuda' for argument '--impl'" in _error(parse_args, ["--out", "x", "--impl", "cuda"], capsys)
    assert "--out" in _error(parse_args, [], capsys)                                       # required
    # the dataclasses' own checks run on flag values, and name the flags
    assert "--num-envs, --num-minibatches" in _error(parse_args, ["--out", "x", "--num-envs", "10"], capsys)
    assert "kappa must be in [0, 1]" in _error(parse_args, ["--out", "x", "--kappa", "2"], capsys)
    # pmx's rules between flags
    assert "--tracking-alpha 0 needs --policy pbhc" in _error(parse_args, ["--out", "x", "--tracking-alpha", "0"],
                                                              capsys)
    assert "give one of them" in _error(parse_args, ["--out", "x", "--resume", "--resume-portable", "f"], capsys)


@pytest.mark.parametrize("run", sorted(p.parent.name for p in (ROOT / "experiments/results/psp_vs_beyondmimic_gpu")
                                       .glob("*/config.json")))
def test_committed_run_configs_still_resume(run):
    """The config.json of the committed runs equals what the same command writes today in every entry
    --resume compares, and a changed flag is caught."""
    old = json.loads((ROOT / "experiments/results/psp_vs_beyondmimic_gpu" / run / "config.json").read_text())
    # a run from before issue 36 trained with Brax's loss and a normaliser that never froze (its ppo entry has no
    # "advantage", no "normalizer_until"), so it continues with them
    argv = ["--out", "unused", "--policy", old["policy"], "--num-envs", str(old["ppo"]["num_envs"]),
            "--advantage", old["ppo"].get("advantage", "brax"),
            "--normalizer-until", str(old["ppo"].get("normalizer_until", None))]
    alpha = old.get("adaptive_tracking", {}).get("alpha", env_config.AdaptiveTrackingConfig.alpha)
    if alpha != env_config.AdaptiveTrackingConfig.alpha:
        argv += ["--tracking-alpha", str(alpha)]

    def written(argv):
        args = parse_args(argv)
        env_cfg, ppo, ccfg = configs(args)
        library = SimpleNamespace(record=lambda: {"clips": []})   # compared clip by clip before these keys
        env = SimpleNamespace(cfg=env_cfg, num_frames=old["num_frames"], fps=old["fps"], critic_terms=(),
                              library=library, impl=physics.resolve(env_cfg.impl))
        return json.loads(json.dumps(run_config(args, old["motion"], env, ppo, ccfg), default=str))

    new = written(argv)
    if old["policy"] == "pbhc" and "actor" not in old:
        # a pbhc run from before PBHC as PBHC (issues 30, 36): rsl_rl's PPO values, no termination term,
        # BeyondMimic's actor and one value head, which today's pbhc is not; it cannot resume, and the
        # named entries say why
        assert resume_mismatch(old, new) == "ppo"
        assert resume_mismatch(dict(old, ppo=new["ppo"]), new) == "rewards"
        assert resume_mismatch(dict(old, ppo=new["ppo"], rewards=new["rewards"]), new) == "actor"
        return
    assert resume_mismatch(old, new) is None
    if "adaptive_tracking" in old:
        assert new["adaptive_tracking"] == old["adaptive_tracking"]
    assert resume_mismatch(old, written(argv + ["--seed", "1"])) == "ppo"
    if "advantage" not in old["ppo"]:   # today's default, rsl_rl's update, is not the run's
        assert resume_mismatch(old, written(argv + ["--advantage", "gae"])) == "ppo"
    assert resume_mismatch(old, written(argv + ["--kappa", "0.5"])) == "curriculum"
    if old["policy"] == "psp":
        assert resume_mismatch(old, written(argv + ["--pressure-std", "0.5"])) == "rewards"


# ------------------------------------------------------------------------------ pmx.estimator
def test_estimator_train_flags_default_to_the_preset(capsys):
    from pmx.estimator.__main__ import InferArgs, parse, train_config
    from pmx.estimator.config import PRESETS, get_config

    base = ["train", "--data", "d", "--out", "o"]
    assert train_config(parse(base)) == get_config("cpu", "full")               # --config cpu, the default
    for preset in PRESETS:                                                      # every field: the preset's
        assert train_config(parse(base + ["--config", preset])) == get_config(preset)
        assert train_config(parse(base + [f"--config={preset}"])) == get_config(preset)
    args = parse(base + ["--config", "tiny", "--ablation", "no_spe", "--image-input", "crops", "--crop-size", "8",
                         "12", "--epochs", "7", "--batch-size", "2", "--lr", "0.5", "--schedule", "cosine",
                         "--seed", "3", "--max-minutes", "1.5", "--resume"])
    tiny = get_config("tiny", "no_spe")
    assert train_config(args) == dataclasses.replace(
        tiny, model=dataclasses.replace(tiny.model, image_input="crops", crop_size=(8, 12)),
        optim=dataclasses.replace(tiny.optim, epochs=7, batch_size=2, lr=0.5, schedule="cosine"),
        data=dataclasses.replace(tiny.data, seed=3))
    assert (args.max_minutes, args.resume, args.smpl) == (1.5, True, None)
    assert parse(["infer", "--ckpt", "r", "--seq", "s", "--out", "o.npz"]) == InferArgs("r", "s", "o.npz")
    # --help shows the chosen preset's values
    assert "--width INT internal feature width of every branch (default: 64)" in _help(parse, base[:1], capsys)
    assert "(default: 512)" in _help(parse, ["train", "--config", "paper"], capsys)
    assert "invalid choice 'linear' for argument '--schedule'" in _error(parse, base + ["--schedule", "linear"], capsys)
    assert "invalid choice 'x' for argument '--ablation'" in _error(parse, base + ["--ablation", "x"], capsys)
    assert "invalid choice 'big' for argument '--config'" in _error(parse, base + ["--config", "big"], capsys)
    assert "width 10 is not divisible by heads 8" in _error(parse, base + ["--config", "paper", "--width", "10"], capsys)


# ------------------------------------------------------------------------------ pmx.eval
def test_eval_options(capsys):
    from pmx.eval import table
    from pmx.eval.__main__ import OnnxArgs, PolicyArgs, TableArgs, WorstArgs, _settings, parse
    from pmx.eval.mocap import MocapArgs
    from pmx.eval.onnx_rollout import OnnxEvaluator
    from pmx.eval.rollout import EvalSettings
    from pmx.eval.video import render_frames
    from pmx.eval.worst import plot_worst

    args = parse(["policy", "--run", "r", "--motion", "a", "b", "--motion", "c"])
    assert isinstance(args, PolicyArgs) and args.trial == EvalSettings()
    sig = inspect.signature(render_frames).parameters
    assert (args.video_width, args.video_height, args.video_quality) == tuple(
        sig[k].default for k in ("width", "height", "quality"))
    args = parse(["policy", "--run", "r", "--motion", "a", "--trials", "3", "--seed", "4", "--pushes",
                  "--no-obs-noise", "--no-init-noise", "--fca-labels", "any", "--jobs", "2"])
    assert args.trial == EvalSettings(trials=3, seed=4, pushes=True, obs_noise=False, init_noise=False,
                                      fca_labels="any") and args.jobs == 2
    assert _settings(parse(["policy", "--run", "r", "--motion", "a", "b", "--motion", "c"]))["motion"] == ["a", "b", "c"]
    args = parse(["table", "--runs", "a", "b", "--per-clip", "--format", "latex"])
    assert args == TableArgs(runs=("a", "b"), per_clip=True, format="latex")
    assert args.group == inspect.signature(table.format_table).parameters["group"].default
    assert parse(["worst", "r.json", "--by", "MC"]) == WorstArgs("r.json", by="MC", n=inspect.signature(
        plot_worst).parameters["n"].default)
    args = parse(["onnx", "--onnx", "f.onnx", "--base-velocity", "imu", "--trials", "2"])
    sig = inspect.signature(OnnxEvaluator).parameters
    assert args == OnnxArgs("f.onnx", base_velocity="imu", trial=EvalSettings(trials=2))
    assert (args.align, args.reset_action) == (sig["align"].default, sig["reset_action"].default)
    assert parse(["mocap", "--pred", "p1", "--label", "A", "--pred", "p2", "--gt", "g"]) == MocapArgs(
        pred=("p1", "p2"), gt="g", label=("A",))
    args = parse(["policy", "--run", "r"])   # --motion defaults to the run's own (pmx.eval.trained_motion)
    assert (args.motion, args.allow_other_motion, args.input_fps) == ((), False, None)
    assert parse(["policy", "--run", "r", "--motion", "a", "--allow-other-motion"]).allow_other_motion
    assert "--run" in _error(parse, ["policy"], capsys)
    assert "--pred" in _error(parse, ["mocap", "--gt", "g"], capsys)
    assert "--aggregate and --per-clip" in _error(parse, ["table", "--runs", "a", "--aggregate", "--per-clip"], capsys)
    assert "invalid choice 'x' for argument '--fca-labels'" in _error(
        parse, ["policy", "--run", "r", "--motion", "a", "--fca-labels", "x"], capsys)
    assert "--trials" in _error(parse, ["onnx", "--onnx", "f", "--trials", "many"], capsys)


# ------------------------------------------------------------------------------ pmx.data, pmx.motion
def test_data_options(capsys):
    from pmx.data.__main__ import ConvertArgs, InfoArgs, SynthArgs, _config, parse
    from pmx.data.human import MatGeometry
    from pmx.data.synth import SynthConfig

    args = parse(["synth", "--out", "o"])
    assert args == SynthArgs(out="o") and _config(args, SynthConfig.seed) == SynthConfig()   # defaults: SynthConfig's
    args = parse(["synth", "--motion", "hop", "--out", "o", "--frames", "6", "--res", "32x24", "--mat",
                  "motionpro_cropped", "--no-rgb", "--jpg", "--occlusion", "0.3", "--camera-drift", "0.2"])
    cfg = _config(args, 0)
    assert (cfg.width, cfg.height, cfg.write_rgb, cfg.image_format, cfg.occlusion, cfg.camera_drift_m) == (
        32, 24, False, "jpg", 0.3, 0.2)
    assert cfg.mat == MatGeometry.preset("motionpro_cropped")
    assert _config(parse(["synth", "--out", "o", "--mat", "20x30"]), 0).mat == MatGeometry.centred(
        20, 30, MatGeometry().cell_m)
    assert parse(["convert", "a", "b", "--out", "o", "--bvh-rest", "scaled", "--keep-going"]) == ConvertArgs(
        inputs=("a", "b"), out="o", bvh_rest="scaled", keep_going=True)
    assert parse(["info", "p", "--json"]) == InfoArgs("p", json=True)
    assert "Error parsing --res: expected WxH" in _error(parse, ["synth", "--out", "o", "--res", "160"], capsys)
    assert "Error parsing --mat" in _error(parse, ["synth", "--out", "o", "--mat", "big"], capsys)
    assert "'--bvh-rest'" in _error(parse, ["convert", "a", "--out", "o", "--bvh-rest", "x"], capsys)


def test_motion_options(capsys):
    from pmx.motion import library, synthetic
    from pmx.motion.__main__ import ConvertArgs, DefaultArgs, InfoArgs, parse

    sig = inspect.signature(synthetic.default_motion).parameters
    assert parse(["default", "--out", "o"]) == DefaultArgs("o", sig["duration"].default, sig["fps"].default)
    assert parse(["convert", "a", "--out", "o"]).fps == inspect.signature(library.load_clip).parameters[
        "target_fps"].default == CONTROL_FPS
    assert parse(["convert", "a", "b", "--out", "o", "--input-fps", "60"]) == ConvertArgs(
        ("a", "b"), "o", input_fps=60.0)
    assert parse(["info", "f.csv", "--json", "--input-fps", "30"]) == InfoArgs("f.csv", True, 30.0)
    assert "--duration" in _error(parse, ["default", "--out", "o", "--duration", "long"], capsys)


# ------------------------------------------------------------------------------ pmx.retarget, pmx.g1
def test_retarget_and_g1_options(capsys):
    from pmx.data.load import load_human
    from pmx.g1.__main__ import G1Args, parse as g1_parse
    from pmx.retarget.__main__ import RetargetArgs, parse
    from pmx.retarget.config import RetargetConfig

    args = parse(["clip.bvh", "--out", "g1.npz"])
    cfg = RetargetConfig()
    assert (args.fps, args.scale_mode, args.velocity_limit, args.smooth) == (
        cfg.fps, cfg.scale_mode, cfg.velocity_limit, cfg.smooth_window_s)
    sig = inspect.signature(load_human).parameters
    assert (args.format, args.bvh_rest, args.amc_fps) == tuple(sig[k].default for k in ("format", "bvh_rest", "amc_fps"))
    args = parse(["01.asf", "01_01.amc", "--out", "o.npz", "--video-size", "64x48", "--start", "1", "--duration",
                  "2", "--format", "amc"])
    assert args == RetargetArgs("01.asf", "01_01.amc", out="o.npz", video_size=(64, 48), start=1.0, duration=2.0,
                                format="amc")
    assert "--out" in _error(parse, ["clip.bvh"], capsys)
    assert "Error parsing --video-size" in _error(parse, ["c.bvh", "--out", "o", "--video-size", "big"], capsys)
    assert "'--scale-mode'" in _error(parse, ["c.bvh", "--out", "o", "--scale-mode", "fixed"], capsys)
    assert g1_parse(["build", "--wheel", "w.whl"]) == G1Args("build", "w.whl")
    assert "invalid choice 'make'" in _error(g1_parse, ["make"], capsys)


# ------------------------------------------------------------------------------ pmx.rl.compare, pmx.rl.onnx_export
def test_compare_and_onnx_export_options(capsys):
    from pmx.rl import compare, onnx_export

    args = compare.parse(["a", "b", "--out", "c.png", "--labels", "A", "B"])
    assert args == compare.CompareArgs(runs=("a", "b"), out="c.png", labels=("A", "B"))
    assert args.tail == compare.TAIL == inspect.signature(compare.summary).parameters["tail"].default == \
        inspect.signature(compare.throughput_and_tail).parameters["tail"].default
    assert args.title == inspect.signature(compare.plot).parameters["title"].default
    text = _help(compare.parse, [], capsys)
    assert _help_default(text, "--tail") == str(compare.TAIL) and _help_default(text, "--window") == "20"
    assert "--out" in _error(compare.parse, ["a"], capsys)                                   # required
    assert "--window" in _error(compare.parse, ["a", "--out", "o", "--window", "wide"], capsys)
    assert compare.main(["--out", "o.png"]) == 2 and "required: RUN" in capsys.readouterr().err

    args = onnx_export.parse(["runs/a", "--format", "beyondmimic", "--joint-order", "x,y", "--clip", "c"])
    assert args == onnx_export.ExportArgs("runs/a", format="beyondmimic", joint_order="x,y", clip="c")
    assert onnx_export.parse(["r"]).format == inspect.signature(onnx_export.export_onnx).parameters["fmt"].default
    assert onnx_export.FORMATS == ("pmx", "beyondmimic", "holosoma")
    assert "invalid choice 'tflite' for argument '--format'" in _error(onnx_export.parse, ["r", "--format", "tflite"],
                                                                        capsys)
    assert "Error parsing --input-fps: expected a positive number, got '0'" in _error(
        onnx_export.parse, ["r", "--input-fps", "0"], capsys)
    assert "Error parsing --tail: expected a positive integer" in _error(compare.parse, ["a", "--out", "o", "--tail", "0"],
                                                                         capsys)


def test_one_control_rate():
    import pmx.resample as resample
    from pmx.motion import build, default_motion
    from pmx.retarget.config import RetargetConfig

    assert CTRL_DT * CONTROL_FPS == 1.0 and CTRL_DT == 0.02
    cfg = env_config.EnvConfig()
    assert cfg.ctrl_dt == CTRL_DT and cfg.n_substeps * cfg.scene.timestep == pytest.approx(CTRL_DT)
    assert resample.CONTROL_FPS is CONTROL_FPS and RetargetConfig().fps == CONTROL_FPS
    for fn, arg in ((default_motion, "fps"), (build.motion_from_trajectory, "target_fps"), (build.resample_motion, "target_fps"),
                    (resample.resample_trajectory, "target_fps")):
        assert inspect.signature(fn).parameters[arg].default == CONTROL_FPS, fn.__name__
