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

import argparse
import dataclasses
import sys
from pathlib import Path

from pmx.body.model import BodyModel
from pmx.cli import add_dataclass_args, dataclass_from_args
from pmx.data.motionpro import list_sequences
from pmx.estimator.config import ABLATIONS, DataConfig, ModelConfig, OptimConfig, get_config
from pmx.estimator.data import DatasetError
from pmx.estimator.infer import infer_sequence, load_predictor
from pmx.estimator.train import summary_line, train_and_evaluate
from pmx.run.checkpoint import CheckpointError
from pmx.run.stop import TrainingStopped


# the config fields that are `train` flags (pmx.cli; default: the preset's value)
MODEL_FLAGS = ("image_input", "crop_size", "spe_chunk")
OPTIM_FLAGS = ("epochs", "batch_size", "lr", "schedule", "decay_start")
DATA_FLAGS = ("seed",)


def train_config(args):
    """The estimator config of ``train``'s parsed ``args``: the preset ``--config`` with ``--ablation``,
    the given flags replacing its fields. ValueError for an unknown ablation."""

    cfg = get_config(args.config, args.ablation)
    return dataclasses.replace(
        cfg, model=dataclass_from_args(ModelConfig, args, include=MODEL_FLAGS, base=cfg.model),
        optim=dataclass_from_args(OptimConfig, args, include=OPTIM_FLAGS, base=cfg.optim),
        data=dataclass_from_args(DataConfig, args, include=DATA_FLAGS, base=cfg.data))


def cmd_train(args) -> int:

    if args.ablation not in ABLATIONS:
        print(f"error: unknown ablation {args.ablation!r} ({', '.join(ABLATIONS)})", file=sys.stderr)
        return 2
    cfg = train_config(args)
    body = None
    if args.smpl:
        body = BodyModel.from_file(args.smpl)
    try:
        last = train_and_evaluate(cfg, args.data, args.out, epochs=args.epochs, resume=args.resume, body=body,
                                  max_seconds=None if args.max_minutes is None else 60.0 * args.max_minutes)
    except (DatasetError, CheckpointError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except TrainingStopped as e:   # SIGTERM / Ctrl-C: the message names the final checkpoint
        print(f"\n[pmx.estimator] {e}", file=sys.stderr)
        return 130
    import json
    print("[pmx.estimator] " + summary_line(last, json.loads((Path(args.out) / "split.json").read_text()),
                                            schedule=cfg.optim.schedule))
    return 0


def cmd_infer(args) -> int:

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


def parser() -> argparse.ArgumentParser:

    p = argparse.ArgumentParser(prog="python -m pmx.estimator", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="train FRAPPE++ on MotionPRO-layout folders")
    t.add_argument("--data", required=True)
    t.add_argument("--out", required=True)
    t.add_argument("--config", default="cpu", choices=("cpu", "paper", "tiny"))
    t.add_argument("--ablation", default="full")
    add_dataclass_args(t, ModelConfig, include=MODEL_FLAGS, override="the preset's")
    add_dataclass_args(t, OptimConfig, include=OPTIM_FLAGS, override="the preset's")
    add_dataclass_args(t, DataConfig, include=DATA_FLAGS, override="the preset's")
    t.add_argument("--max-minutes", type=float, help="stop after the epoch in which this budget runs out (the result "
                   "then depends on the machine's speed; with the cosine schedule the run has not annealed)")
    t.add_argument("--smpl", help="SMPL model file (.pkl/.npz); default the built-in skeleton")
    t.add_argument("--resume", action="store_true")
    i = sub.add_parser("infer", help="estimate SMPL motion of a sequence with a trained run")
    i.add_argument("--ckpt", required=True, help="training run directory")
    i.add_argument("--seq", required=True, help="sequence folder, or a root of sequences")
    i.add_argument("--out", required=True, help="output .npz (or a folder for a root)")
    i.add_argument("--smpl", help="SMPL model file, to also write vertices")
    return p


def main(argv=None) -> int:
    p = parser()
    args = p.parse_args(argv)
    return cmd_train(args) if args.command == "train" else cmd_infer(args)


if __name__ == "__main__":
    sys.exit(main())
