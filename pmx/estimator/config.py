"""Configuration of FRAPPE++ (model, loss, optimiser, data), as frozen dataclasses.

Defaults follow REFERENCE.md section 2 (FRAPPE, the predecessor, for calibration): window L = 20
frames, image features D = 2048, loss weights pose 1 / translation 1 / 3D joints 10 / 2D 5 /
contact 5, AdamW lr 5e-5 with weight decay 1e-3, batch 64, reduce-on-plateau x0.5 (here with a
floor of 1/16 of the rate). What the paper leaves open is chosen here and exposed: N = 1
neighbouring window per side, Hilbert order 8 (a 256 x 256 curve covering the 160 x 120 mat), at
most 256 active cells per frame.

Presets: ``paper_config()`` (the sizes above, for a GPU and a MotionPRO copy) and ``cpu_config()``
(small widths, fewer points, a larger learning rate; trains in minutes on a 2-core CPU).
Ablations (the paper's table): ``full``, ``no_pressure``, ``no_spe``, ``no_tcam`` and
``frappe_baseline`` -- see ``ModelConfig.ablation`` and ``with_ablation``.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from typing import Literal, get_args

Ablation = Literal["full", "no_pressure", "no_spe", "no_tcam", "frappe_baseline"]
ABLATIONS: tuple[str, ...] = get_args(Ablation)


@dataclass(frozen=True)
class ModelConfig:
    """Network sizes and switches.

    ``image_input``: "features" (precomputed per-frame vectors of ``feature_dim``, e.g. MotionPRO's
    2048-d CLIFF/HRNet features) or "crops" (RGB person crops of ``crop_size`` (H, W), cut from the
    sequence's ``color/`` frames around ``bbox.npy``'s boxes by ``pmx.estimator.data.load_crops``,
    fed in [0, 1] through the built-in convolutional encoder, trained with the rest).
    ``ablation``: "full" (SPE + TCAM + FCAM), "no_pressure" (image branch only), "no_spe" (a plain
    convolutional pressure encoder replaces SPE), "no_tcam" (per-frame MLP instead of TCAM),
    "frappe_baseline" (conv pressure encoder, GRU-only temporal model, fusion by concatenation).
    ``fcam_slope``: initial slope (per frame of distance) of FCAM's learned relative-position bias in
    its first head, each further head a quarter of the previous (``pmx.estimator.fcam``); 0 starts
    the attention blind to time, which leaves the fused feature constant within a window.
    """

    ablation: Ablation = "full"
    """the paper's ablation: full (SPE + TCAM + FCAM) or one part replaced (docs/estimator.md)"""
    image_input: Literal["features", "crops"] = "features"
    """per-frame features (features.npy) or person crops of color/ around bbox.npy's boxes through the built-in CNN"""
    feature_dim: int = 2048          # D of precomputed image features
    crop_size: tuple[int, int] = (64, 64)
    """crop size (H, W) of image_input crops"""
    width: int = 512                 # internal feature width of every branch
    heads: int = 8
    window: int = 20                 # L frames per window
    neighbours: int = 1              # N neighbouring windows on each side (TCAM)
    mat_rows: int = 160
    mat_cols: int = 120
    pressure_threshold: float = 0.02  # a cell is active above this normalised pressure
    max_points: int = 256            # fixed SPE point budget per frame (masking pads to it)
    hilbert_order: int = 8           # curve on a 2^order square grid covering the mat
    fourier_freqs: int = 6           # sin/cos at 2^0..2^(F-1) * pi per coordinate
    spe_layers: int = 2              # self-attention blocks among pressure points
    fcam_slope: float = 2.0          # FCAM relative-position bias starts at -slope 4^-h |i - j| for head h
    regressor_iters: int = 3         # iterative refinement steps from the mean parameters
    regressor_hidden: int = 1024
    dropout: float = 0.0
    # Each pass is recomputed in the backward pass (activation checkpointing, pmx.estimator.model): bounds
    # the training step's memory at about one more forward pass of compute; same result either way.
    spe_chunk: int = 0
    """frames per Sparse Pressure Encoder pass, which bounds the training step's memory (0: every frame at once)"""

    def __post_init__(self):
        if self.ablation not in ABLATIONS:
            raise ValueError(f"unknown ablation {self.ablation!r}; choose one of {ABLATIONS}")
        if self.image_input not in ("features", "crops"):
            raise ValueError(f"image_input must be 'features' or 'crops', got {self.image_input!r}")
        if self.width % self.heads:
            raise ValueError(f"width {self.width} is not divisible by heads {self.heads}")
        if self.spe_chunk < 0:
            raise ValueError(f"spe_chunk must be >= 0 (0: no chunking), got {self.spe_chunk}")
        if (1 << self.hilbert_order) < max(self.mat_rows, self.mat_cols):
            raise ValueError(f"Hilbert order {self.hilbert_order} covers {1 << self.hilbert_order} cells per "
                             f"side, the mat is {self.mat_rows} x {self.mat_cols}")

    @property
    def uses_pressure(self) -> bool:
        return self.ablation != "no_pressure"

    @property
    def uses_spe(self) -> bool:
        """The pressure branch is the Sparse Pressure Encoder (fed precomputed point sets in training)."""
        return self.ablation in ("full", "no_tcam")

    @property
    def context_frames(self) -> int:
        """Frames of one model input: the window and its N neighbours on each side."""
        return (2 * self.neighbours + 1) * self.window


@dataclass(frozen=True)
class LossConfig:
    """Weights of the training objective (paper Eq. frappe_loss; REFERENCE section 2)."""

    pose: float = 1.0
    transl: float = 1.0
    joints: float = 10.0
    joints_2d: float = 5.0
    contact: float = 5.0


@dataclass(frozen=True)
class OptimConfig:
    """AdamW with linear warm-up, then a learning-rate scale per epoch set by ``schedule``:

    * ``"cosine"`` (the default): a schedule of the epoch count alone. The full rate for the first
      ``decay_start`` of the run's epochs, then a cosine from 1 down to ``min_lr_scale`` at the last
      epoch (``train.cosine_scale``). Nothing it does depends on a measured loss, so float
      differences between processors (XLA's CPU code differs between an Intel and an AMD box) change
      the parameters a little but never the rates; the reduce-on-plateau rule turned such differences
      into halvings at other epochs (Table 3's seed spread, issue 29).
    * ``"plateau"``: the predecessor FRAPPE's (and the paper's) reduce-on-plateau, x ``plateau_factor``
      after ``plateau_patience`` epochs without a validation-loss improvement of ``plateau_threshold``
      relative, never below ``min_lr_scale`` (1/16: four halvings); the validation loss is that of the
      training subjects' validation split (``DataConfig.train_val_fraction``), never the held-out
      subject's. After k reductions the scale is max(min_lr_scale, plateau_factor^k)
      (``train.plateau_update``). It needs no horizon, so it suits runs stopped by a time budget.
    """

    def __post_init__(self):
        if self.schedule not in ("plateau", "cosine"):
            raise ValueError(f"unknown learning-rate schedule {self.schedule!r}; choose 'cosine' or 'plateau'")
        if not 0.0 <= self.decay_start < 1.0:
            raise ValueError(f"decay_start must be in [0, 1): the fraction of the epochs at the full rate, "
                             f"got {self.decay_start}")

    lr: float = 5e-5
    """peak AdamW learning rate"""
    weight_decay: float = 1e-3
    batch_size: int = 64
    """windows per optimiser step"""
    warmup_steps: int = 500
    plateau_factor: float = 0.5
    plateau_patience: int = 3
    plateau_threshold: float = 1e-3
    min_lr_scale: float = 1.0 / 16.0
    schedule: Literal["cosine", "plateau"] = "cosine"
    """learning-rate schedule: cosine (of the epoch count only) or plateau (reduce-on-plateau on the val split)"""
    decay_start: float = 0.75
    """cosine schedule: the fraction of the run's epochs at the full rate before the decay starts"""
    grad_clip: float = 1.0
    epochs: int = 50
    """training epochs"""


@dataclass(frozen=True)
class DataConfig:
    """Windows and split. ``stride`` frames between training windows (L: the paper's non-overlapping
    windows); validation always uses non-overlapping windows. ``val_fraction`` of the subjects (at
    least one when there are two or more), the last by sorted name, are held out as the *test*
    subjects that the tables and the final summary report (``data.split_by_subject``; the name is
    kept for saved configs). ``train_val_fraction`` of each training subject's sequences form the
    *validation* split that steers the learning-rate schedule (``data.split_within_subjects``; 0,
    or too few sequences per subject: the schedule follows the training loss).
    ``crop_scale``: person crops (``image_input="crops"``) cover this many times the detection box
    (CLIFF/WHAM-style), see ``pmx.estimator.data.crop_windows``."""

    stride: int = 20
    val_fraction: float = 0.2
    train_val_fraction: float = 0.1
    features_name: str = "features.npy"
    crop_scale: float = 1.2
    fps: float = 30.0
    seed: int = 0
    """seed of the initial weights and of the training windows' order"""


@dataclass(frozen=True)
class Config:
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    data: DataConfig = field(default_factory=DataConfig)
    preset: str = "paper"

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1)

    @staticmethod
    def from_dict(d: dict) -> "Config":
        m = dict(d["model"])
        m["crop_size"] = tuple(m["crop_size"])
        return Config(model=ModelConfig(**m), loss=LossConfig(**d["loss"]), optim=OptimConfig(**d["optim"]),
                      data=DataConfig(**d["data"]), preset=d.get("preset", "custom"))


def paper_config() -> Config:
    """The paper's sizes; the SPE in chunks of 512 frames (``ModelConfig.spe_chunk``): one training step
    at batch 64 then asks XLA for about 15 GB instead of 111 (``python -m bench.estimator_speed --memory``)."""
    return Config(model=ModelConfig(spe_chunk=512))


def cpu_config() -> Config:
    """Small widths for a 2-core CPU: width 64, 64 points, 2 heads, 1 SPE block, lr 1e-3, batch 16."""
    return Config(
        model=ModelConfig(width=64, heads=2, max_points=64, spe_layers=1, fourier_freqs=4,
                          regressor_hidden=128, window=20, neighbours=1),
        optim=OptimConfig(lr=1e-3, batch_size=16, warmup_steps=20, plateau_patience=2, epochs=20),
        data=DataConfig(stride=10),
        preset="cpu",
    )


def tiny_config() -> Config:
    """Test-sized: width 16, window 4, 16 points, a 32 x 24 mat."""
    return Config(
        model=ModelConfig(feature_dim=12, width=16, heads=2, window=4, neighbours=1, mat_rows=32, mat_cols=24,
                          max_points=16, hilbert_order=5, fourier_freqs=2, spe_layers=1, regressor_iters=2,
                          regressor_hidden=32, crop_size=(16, 16)),
        optim=OptimConfig(lr=3e-3, batch_size=4, warmup_steps=1, epochs=2),
        data=DataConfig(stride=4),
        preset="tiny",
    )


Preset = Literal["paper", "cpu", "tiny"]
PRESETS = {"paper": paper_config, "cpu": cpu_config, "tiny": tiny_config}


def get_config(preset: str = "paper", ablation: str = "full", **model_overrides) -> Config:
    if preset not in PRESETS:
        raise ValueError(f"unknown config preset {preset!r}; choose one of {sorted(PRESETS)}")
    cfg = PRESETS[preset]()
    return with_ablation(cfg, ablation, **model_overrides)


def with_ablation(cfg: Config, ablation: str, **model_overrides) -> Config:
    return dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, ablation=ablation, **model_overrides))
