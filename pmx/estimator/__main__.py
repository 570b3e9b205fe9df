"""``python -m pmx.estimator``: train FRAPPE++ and run it on sequences.

    python -m pmx.estimator train --data DIR --out RUN [--config cpu|paper] [--ablation full|no_pressure|
        no_spe|no_tcam|frappe_baseline] [--image-input features|crops] [--crop-size H W] [--epochs E]
        [--batch-size B] [--lr LR] [--schedule cosine|plateau] [--decay-start F] [--max-minutes M] [--resume]
    python -m pmx.estimator infer --ckpt RUN --seq SEQ_DIR --out OUT.npz [--smpl SMPL.pkl]
    python -m pmx.estimator infer --ckpt RUN --seq ROOT --out OUT_DIR      # every sequence under ROOT

``DIR`` holds MotionPRO-layout sequences (``root/<date>/<subject>/<motion>/``, real or from
``python -m pmx.data synth``). See docs/estimator.md.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import tyro

from pmx.body.model import BodyModel
from pmx.data.motionpro import list_sequences
from pmx.estimator.config import (PRESETS, Config, DataConfig, LossConfig, ModelConfig, OptimConfig, Preset,
    get_config)
from pmx.estimator.data import DatasetError
from pmx.estimator.infer import infer_sequence, load_predictor
from pmx.estimator.train import summary_line, train_and_evaluate
from pmx.flag_types import flag_value, parse_subcommands, subcommand
from pmx.run.checkpoint import CheckpointError
from pmx.run.stop import TrainingStopped

PROG = "python -m pmx.estimator"
DEFAULT_PRESET: Preset = "cpu"


@dataclasses.dataclass(frozen=True)
class TrainArgs:
    """train FRAPPE++ on MotionPRO-layout folders (every config field is a flag; its default: the --config preset's)"""
    data: str
    """MotionPRO-layout root (root/<date>/<subject>/<motion>/)"""
    out: str
    """run directory"""
    config: Preset = DEFAULT_PRESET
    """preset (pmx.estimator.config.PRESETS): the other flags' defaults (``--config paper --help`` shows its)"""
    max_minutes: float | None = None
    """stop after the epoch in which this budget runs out (the result then depends on the machine's speed)"""
    smpl: str | None = None
    """SMPL model file (.pkl/.npz); default the built-in skeleton"""
    resume: bool = False
    """continue the run in --out (its saved config; a new --epochs, a new optimiser)"""
    model: tyro.conf.OmitArgPrefixes[ModelConfig] = ModelConfig()
    """model (pmx.estimator.config.ModelConfig)"""
    optim: tyro.conf.OmitArgPrefixes[OptimConfig] = OptimConfig()
    """optimiser (pmx.estimator.config.OptimConfig)"""
    split: tyro.conf.OmitArgPrefixes[DataConfig] = DataConfig()
    """windows and split (pmx.estimator.config.DataConfig)"""
    loss: LossConfig = LossConfig()
    """loss weights (pmx.estimator.config.LossConfig)"""


@dataclasses.dataclass(frozen=True)
class InferArgs:
    """estimate SMPL motion of a sequence with a trained run"""
    ckpt: str
    """training run directory"""
    seq: str
    """sequence folder, or a root of sequences"""
    out: str
    """output .npz (or a folder for a root)"""
    smpl: str | None = None
    """SMPL model file, to also write vertices"""


def preset_args(preset: str) -> TrainArgs:
    """``train``'s defaults for a preset: its config's fields (``--data`` and ``--out`` still required)."""
    cfg = get_config(preset)
    return TrainArgs(data=tyro.MISSING, out=tyro.MISSING, config=preset, model=cfg.model, optim=cfg.optim,
                     split=cfg.data, loss=cfg.loss)


def _preset(argv) -> str:
    """The ``--config`` value among ``argv`` (``pmx.flag_types.flag_value``), else the default; an
    unknown name is left for tyro to refuse, naming the flag."""
    return flag_value(argv, "--config", DEFAULT_PRESET, PRESETS)


def parse(argv=None):
    """``train`` (a ``TrainArgs``, its defaults those of the ``--config`` preset) or ``infer`` (an
    ``InferArgs``); a bad value: tyro's message naming the flag, SystemExit(2)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    defaults = preset_args(_preset(argv[1:] if argv[:1] == ["train"] else []))
    return parse_subcommands([subcommand("train", TrainArgs, default=defaults), subcommand("infer", InferArgs)],
                             argv, PROG, __doc__)


def train_config(args: TrainArgs) -> Config:
    """The estimator config of ``train``'s parsed ``args``: the preset ``--config`` with the flags' values."""
    return Config(model=args.model, loss=args.loss, optim=args.optim, data=args.split, preset=args.config)


def cmd_train(args: TrainArgs) -> int:
    cfg = train_config(args)
    # a resume keeps the run's saved optimiser settings unless --epochs asks for others than the preset's
    epochs = None if cfg.optim.epochs == get_config(args.config).optim.epochs else cfg.optim.epochs
    body = None
    if args.smpl:
        try:
            body = BodyModel.from_file(args.smpl)
        except (FileNotFoundError, ValueError) as e:
            print(f"error: --smpl: {e}", file=sys.stderr)
            return 2
    try:
        last = train_and_evaluate(cfg, args.data, args.out, epochs=epochs, resume=args.resume, body=body,
                                  max_seconds=None if args.max_minutes is None else 60.0 * args.max_minutes)
    except (CheckpointError, FileNotFoundError, ValueError) as e:   # DatasetError, readers: ValueErrors naming the file
        print(f"error: {e}", file=sys.stderr)
        return 2
    except TrainingStopped as e:   # SIGTERM / Ctrl-C: the message names the final checkpoint
        print(f"\n[pmx.estimator] {e}", file=sys.stderr)
        return 130
    import json
    print("[pmx.estimator] " + summary_line(last, json.loads((Path(args.out) / "split.json").read_text()),
                                            schedule=cfg.optim.schedule))
    return 0


def cmd_infer(args: InferArgs) -> int:
    try:
        pr = load_predictor(args.ckpt)
        seq = Path(args.seq)
        if (seq / "pressure.npz").is_file():
            jobs = [(seq, Path(args.out))]
        else:
            folders = list_sequences(seq)
            if not folders:
                raise DatasetError(f"{seq}: neither a sequence folder (pressure.npz) nor a root of sequences")
            jobs = [(Path(f), Path(args.out) / (str(Path(f).relative_to(seq)) + ".npz")) for f in folders]
        for f, out in jobs:
            info = infer_sequence(args.ckpt, f, out, smpl_path=args.smpl, predictor=pr)
            print(f"[pmx.estimator] {f} -> {out}: {info['frames']} frames, {info['fps']:.1f} frames/s", flush=True)
    except (DatasetError, CheckpointError, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


def main(argv=None) -> int:
    args = parse(argv)
    return cmd_train(args) if isinstance(args, TrainArgs) else cmd_infer(args)


if __name__ == "__main__":
    sys.exit(main())
