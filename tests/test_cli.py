"""pmx.cli: command-line flags generated from the config dataclasses (each default written once), and
the one control-rate constant."""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import json
from pathlib import Path
from types import SimpleNamespace
from typing import Literal

import pytest

from pmx.cli import add_dataclass_args, dataclass_from_args, option
from pmx.control_rate import CONTROL_FPS, CTRL_DT
from pmx.rl.curriculum import CurriculumConfig
from pmx.rl.ppo_config import PPOConfig
from pmx.sim import config as env_config, physics
from pmx.train_policy import RunSettings, configs, parse_args, parser, resume_mismatch, run_config

ROOT = Path(__file__).resolve().parents[1]

# today's flags of `python -m pmx.train_policy` generated from a config field: flag -> (class, field)
TRAIN_FLAGS = {
    "--iterations": (RunSettings, "iterations"),
    "--checkpoint-every": (RunSettings, "checkpoint_every"),
    "--num-envs": (PPOConfig, "num_envs"),
    "--unroll-length": (PPOConfig, "unroll_length"),
    "--num-minibatches": (PPOConfig, "num_minibatches"),
    "--num-epochs": (PPOConfig, "num_epochs"),
    "--seed": (PPOConfig, "seed"),
    "--pressure-weight": (env_config.PressureRewardConfig, "weight"),
    "--pressure-std": (env_config.PressureRewardConfig, "std"),
    "--switch-threshold": (CurriculumConfig, "switch_threshold"),
    "--top-percentile": (CurriculumConfig, "top_percentile"),
    "--kappa": (CurriculumConfig, "kappa"),
    "--tracking-alpha": (env_config.AdaptiveTrackingConfig, "alpha"),
}


def _default(cls, name):
    return next(f.default for f in dataclasses.fields(cls) if f.name == name)


def _options(p: argparse.ArgumentParser) -> dict:
    return {s: a for a in p._actions for s in a.option_strings}


def test_train_policy_flags_are_the_config_fields_with_their_defaults(capsys):
    opts = _options(parser())
    assert set(TRAIN_FLAGS) <= set(opts), sorted(set(TRAIN_FLAGS) - set(opts))
    args = parse_args(["--out", "unused"])
    for flag, (cls, name) in TRAIN_FLAGS.items():
        if flag == "--tracking-alpha":    # pbhc only: unset keeps pbhc()'s value
            assert opts[flag].default is None and args.tracking_alpha is None
        else:
            assert opts[flag].default == _default(cls, name), flag
            assert getattr(args, opts[flag].dest) == _default(cls, name), flag
    # the dataclass defaults are the values psp() and the curriculum use: written once
    assert (env_config.PressureRewardConfig.weight, env_config.PressureRewardConfig.std) == (0.5, 0.4)
    assert env_config.default().rewards.stds["foot_pressure_offset"] == env_config.PressureRewardConfig.std
    env_cfg, ppo, ccfg = configs(args)
    assert ppo == PPOConfig() and ccfg == CurriculumConfig() and env_cfg == env_config.psp()
    # --help lists every flag with its default
    with pytest.raises(SystemExit) as e:
        parse_args(["--help"])
    assert e.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for flag, (cls, name) in TRAIN_FLAGS.items():
        assert flag in text, flag
        shown = _default(cls, name)
        assert f"(default: {shown:g})" in text or f"(default: {shown})" in text, (flag, shown)


def test_train_policy_flags_reach_the_configs():
    args = parse_args(["--out", "unused", "--num-envs", "12", "--unroll-length", "7", "--num-minibatches", "3",
                       "--num-epochs", "2", "--seed", "9", "--pressure-weight", "0.25", "--pressure-std", "0.8",
                       "--switch-threshold", "0.07", "--top-percentile", "35", "--kappa", "0.5",
                       "--iterations", "11", "--checkpoint-every", "4"])
    env_cfg, ppo, ccfg = configs(args)
    assert ppo == PPOConfig(num_envs=12, unroll_length=7, num_minibatches=3, num_epochs=2, seed=9)
    assert ccfg == CurriculumConfig(switch_threshold=0.07, top_percentile=35.0, kappa=0.5)
    assert env_cfg == env_config.psp(0.25, 0.8)
    assert (args.iterations, args.checkpoint_every) == (11, 4)
    # the dataclasses' own checks still run on flag values
    with pytest.raises(ValueError, match="divisible by num_minibatches"):
        configs(parse_args(["--out", "unused", "--num-envs", "10", "--num-minibatches", "4"]))
    # beyondmimic: no curriculum, no pressure reward (its flags do not apply)
    env_cfg, _, ccfg = configs(parse_args(["--out", "unused", "--policy", "beyondmimic", "--pressure-weight", "3"]))
    assert not ccfg.enabled and env_cfg == env_config.beyondmimic()
    # pbhc: --tracking-alpha replaces only the rate of pbhc()'s adaptive tracking
    env_cfg, _, _ = configs(parse_args(["--out", "unused", "--policy", "pbhc", "--tracking-alpha", "0.25"]))
    assert env_cfg == dataclasses.replace(env_config.pbhc(), tracking=dataclasses.replace(
        env_config.pbhc().tracking, alpha=0.25))
    assert configs(parse_args(["--out", "unused", "--policy", "pbhc"]))[0] == env_config.pbhc()


@pytest.mark.parametrize("run", sorted(p.parent.name for p in (ROOT / "experiments/results/psp_vs_beyondmimic_gpu")
                                       .glob("*/config.json")))
def test_committed_run_configs_still_resume(run):
    """The config.json of the committed runs equals what the same command writes today in every entry
    --resume compares, and a changed flag is caught."""
    old = json.loads((ROOT / "experiments/results/psp_vs_beyondmimic_gpu" / run / "config.json").read_text())
    argv = ["--out", "unused", "--policy", old["policy"], "--num-envs", str(old["ppo"]["num_envs"])]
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
        # a pbhc run from before PBHC as PBHC (issue 30): no termination term, BeyondMimic's actor and one
        # value head, which today's pbhc is not; it cannot resume, and the named entries say why
        assert resume_mismatch(old, new) == "rewards"
        assert resume_mismatch(dict(old, rewards=new["rewards"]), new) == "actor"
        return
    assert resume_mismatch(old, new) is None
    if "adaptive_tracking" in old:
        assert new["adaptive_tracking"] == old["adaptive_tracking"]
    assert resume_mismatch(old, written(argv + ["--seed", "1"])) == "ppo"
    assert resume_mismatch(old, written(argv + ["--kappa", "0.5"])) == "curriculum"
    if old["policy"] == "psp":
        assert resume_mismatch(old, written(argv + ["--pressure-std", "0.5"])) == "rewards"


@dataclasses.dataclass(frozen=True)
class Sample:
    count: int = option(3, "how many")
    rate: float = option(0.125, "a rate in %")            # a % in the help must not break argparse
    name: str = option("a", "one of a / b", choices=("a", "b"))
    mode: Literal["x", "y", "z"] = option("x", "a literal")
    flag: bool = option(True, "on or off")
    limit: float | None = option(None, "optional bound")
    sizes: tuple[int, ...] = option((4, 5), "any number of sizes")
    span: tuple[float, float] = option((0.0, 1.0), "two bounds", metavar=("LO", "HI"))
    hidden: dict = dataclasses.field(default_factory=dict)   # not a flag (excluded below)


FLAGGED = tuple(f.name for f in dataclasses.fields(Sample) if f.name != "hidden")


def _argv(obj, prefix=""):
    """Command-line arguments that spell out ``obj``'s flagged fields."""
    out = []
    for name in FLAGGED:
        v = getattr(obj, name)
        flag = "--" + (f"{prefix}-{name}" if prefix else name).replace("_", "-")
        if isinstance(v, bool):
            out.append(flag if v else "--no-" + flag[2:])
        elif isinstance(v, tuple):
            out += [flag, *map(repr, v)]
        elif v is not None:
            out += [flag, repr(v) if isinstance(v, float) else str(v)]
    return out


@pytest.mark.parametrize("prefix", ["", "sample"])
def test_round_trip_args_to_dataclass(prefix):
    p = argparse.ArgumentParser()
    flags = add_dataclass_args(p, Sample, prefix=prefix, include=FLAGGED)
    assert flags == ["--" + (f"{prefix}-{n}" if prefix else n).replace("_", "-") for n in FLAGGED]
    text = " ".join(p.format_help().split())
    assert "a rate in % (default: 0.125)" in text and "two bounds (default: 0 1)" in text
    assert dataclass_from_args(Sample, p.parse_args([]), prefix=prefix, include=FLAGGED) == Sample()
    want = Sample(count=-2, rate=1 / 3, name="b", mode="z", flag=False, limit=2.5, sizes=(7, 8, 9), span=(-0.5, 0.1))
    got = dataclass_from_args(Sample, p.parse_args(_argv(want, prefix)), prefix=prefix, include=FLAGGED)
    assert got == want and isinstance(got.sizes, tuple) and isinstance(got.span, tuple)
    assert dataclass_from_args(Sample, p.parse_args(_argv(want, prefix)), prefix=prefix) == want  # all flags found
    assert dataclass_from_args(Sample, p.parse_args(_argv(want, prefix)), prefix=prefix, include=FLAGGED,
                               hidden={"k": 1}) == dataclasses.replace(want, hidden={"k": 1})
    for bad in (["name", "c"], ["mode", "w"], ["span", "1"], ["count", "1.5"]):
        with pytest.raises(SystemExit):
            p.parse_args(["--" + (f"{prefix}-{bad[0]}" if prefix else bad[0]), *bad[1:]])


def test_override_mode_keeps_the_base_values():
    p = argparse.ArgumentParser()
    add_dataclass_args(p, Sample, include=("count", "sizes", "flag"), override="the preset's")
    assert all(a.default is None for a in p._actions if a.dest in ("count", "sizes", "flag"))
    assert "(default: the preset's)" in " ".join(p.format_help().split())
    base = Sample(count=10, sizes=(1,), flag=False, rate=2.0)
    assert dataclass_from_args(Sample, p.parse_args([]), include=("count", "sizes", "flag"), base=base) == base
    got = dataclass_from_args(Sample, p.parse_args(["--count", "0", "--flag"]), include=("count", "sizes", "flag"),
                              base=base)
    assert got == dataclasses.replace(base, count=0, flag=True)   # 0 is a value, not "unset"


def test_unknown_type_or_field_is_a_clear_error():
    @dataclasses.dataclass(frozen=True)
    class Bad:
        table: dict = dataclasses.field(default_factory=dict)
        items: list[int] = dataclasses.field(default_factory=list)
        bare: tuple = ()
        mixed: tuple[int, str] = (1, "a")

    for name, shown in (("table", "dict"), ("items", "list"), ("bare", "tuple"), ("mixed", "tuple")):
        with pytest.raises(TypeError, match=rf"Bad\.{name}: no command-line flag for a field of type .*{shown}"):
            add_dataclass_args(argparse.ArgumentParser(), Bad, include=(name,))
    with pytest.raises(ValueError, match=r"PPOConfig has no field\(s\) \['num_env'\]"):
        add_dataclass_args(argparse.ArgumentParser(), PPOConfig, include=("num_env",))
    with pytest.raises(ValueError, match=r"help for field\(s\) \['seed'\]"):
        add_dataclass_args(argparse.ArgumentParser(), PPOConfig, include=("num_envs",), help={"seed": "x"})
    with pytest.raises(TypeError, match="not a dataclass"):
        add_dataclass_args(argparse.ArgumentParser(), dict)
    with pytest.raises(ValueError, match=r"no parsed flag --num-envs for PPOConfig\.num_envs"):
        dataclass_from_args(PPOConfig, argparse.Namespace(), include=("num_envs",))
    with pytest.raises(ValueError, match=r"\['seed'\] given both as flags and as fixed values"):
        dataclass_from_args(PPOConfig, argparse.Namespace(seed=1), include=("seed",), seed=2)
    p = argparse.ArgumentParser()
    add_dataclass_args(p, PPOConfig, include=("seed",))
    with pytest.raises(argparse.ArgumentError, match="--seed"):   # a flag generated twice: argparse's conflict
        add_dataclass_args(p, Sample, include=("count",), prefix="seed")  # --seed-count is fine ...
        add_dataclass_args(p, PPOConfig, include=("seed",))               # ... --seed again is not


def test_estimator_train_flags_override_the_preset():
    from pmx.estimator.__main__ import parser as est_parser, train_config
    from pmx.estimator.config import get_config

    p = est_parser()
    train = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction)).choices["train"]
    for flag in ("--image-input", "--crop-size", "--epochs", "--batch-size", "--lr", "--schedule", "--seed",
                 "--config", "--ablation", "--max-minutes", "--smpl", "--resume", "--data", "--out"):
        assert flag in _options(train), flag
    base = ["train", "--data", "d", "--out", "o"]
    assert train_config(p.parse_args(base)) == get_config("cpu", "full")
    args = p.parse_args(base + ["--config", "tiny", "--ablation", "no_spe", "--image-input", "crops", "--crop-size",
                                "8", "12", "--epochs", "7", "--batch-size", "2", "--lr", "0.5", "--schedule",
                                "cosine", "--seed", "3"])
    tiny = get_config("tiny", "no_spe")
    assert train_config(args) == dataclasses.replace(
        tiny, model=dataclasses.replace(tiny.model, image_input="crops", crop_size=(8, 12)),
        optim=dataclasses.replace(tiny.optim, epochs=7, batch_size=2, lr=0.5, schedule="cosine"),
        data=dataclasses.replace(tiny.data, seed=3))
    with pytest.raises(SystemExit):
        p.parse_args(base + ["--schedule", "linear"])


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
