"""FRAPPE++: RGB + pressure -> SMPL, assembled from the branch modules with the ablation switches.

    image (B, C, D) or (B, C, H, W, 3) --ImageEncoder--> f_rgb --TCAM--> (B, L, W)
    pressure (B, C, rows, cols) --SPE | ConvPressureEncoder--> f_p --TCAM--> (B, L, W)
    FCAM(f_p query, f_rgb key/value) ++ f_p --> (B, L, 2W) --Regressor--> theta (B, L, 158)

``C = (2N+1) L`` frames: the window and N neighbouring windows each side; ``valid`` (B, C) marks
frames inside the sequence. ``encode`` is per frame (so inference can encode a whole sequence once)
and ``decode`` per window; ``__call__`` is both.

Ablations (``ModelConfig.ablation``): ``full``; ``no_pressure`` (image branch + TCAM + regressor);
``no_spe`` (``ConvPressureEncoder`` instead of SPE); ``no_tcam`` (``PerFrameBlock`` in both branches);
``frappe_baseline`` (the predecessor as pmx reads it: convolutional pressure encoder, in-window GRU
only, fusion by concatenation instead of FCAM).
"""

from __future__ import annotations

import flax.linen as nn
import jax.numpy as jnp

from pmx.estimator.config import ModelConfig
from pmx.estimator.conv_pressure import ConvPressureEncoder
from pmx.estimator.fcam import FCAM
from pmx.estimator.image_encoder import ImageEncoder
from pmx.estimator.regressor import Regressor
from pmx.estimator.spe import SparsePressureEncoder
from pmx.estimator.tcam import TCAM, GRUBlock, PerFrameBlock


class FrappePP(nn.Module):
    cfg: ModelConfig

    def setup(self):
        cfg = self.cfg
        self.image_encoder = ImageEncoder(cfg)
        if cfg.uses_pressure:
            if cfg.ablation in ("no_spe", "frappe_baseline"):
                self.pressure_encoder = ConvPressureEncoder(cfg.width)
            else:
                self.pressure_encoder = SparsePressureEncoder(cfg)
        self.image_temporal = self._temporal()
        if cfg.uses_pressure:
            self.pressure_temporal = self._temporal()
            if cfg.ablation != "frappe_baseline":
                self.fcam = FCAM(cfg.width, cfg.heads, cfg.fcam_slope)
        self.regressor = Regressor(cfg.regressor_iters, cfg.regressor_hidden)

    def _temporal(self):
        cfg = self.cfg
        if cfg.ablation == "no_tcam":
            return PerFrameBlock(cfg.width, cfg.window, cfg.neighbours)
        if cfg.ablation == "frappe_baseline":
            return GRUBlock(cfg.width, cfg.window, cfg.neighbours)
        return TCAM(cfg.width, cfg.heads, cfg.window, cfg.neighbours)

    def encode(self, image, pressure=None):
        """Per-frame encodings: image (..., D) or (..., H, W, 3); pressure (..., rows, cols) maps, or for
        SPE the precomputed point set ``{"points": (..., K, 3), "mask": (..., K)}`` (what training
        batches carry, ``pmx.estimator.data``), or None.
        Returns (f_rgb, f_p) of shape (..., W) (f_p None without pressure)."""
        f_rgb = self.image_encoder(image)
        f_p = None
        if self.cfg.uses_pressure:
            if pressure is None:
                raise ValueError(f"ablation {self.cfg.ablation!r} needs pressure maps")
            f_p = self.pressure_encoder(pressure)
        return f_rgb, f_p

    def decode(self, f_rgb, f_p, valid):
        """Window decoding: f_rgb, f_p (B, C, W) over the extended window, valid (B, C) bool ->
        theta (B, L, PARAM_DIM)."""
        h_rgb, x_valid = self.image_temporal(f_rgb, valid)
        if not self.cfg.uses_pressure:
            feat = h_rgb
        else:
            h_p, _ = self.pressure_temporal(f_p, valid)
            if self.cfg.ablation == "frappe_baseline":
                feat = jnp.concatenate([h_p, h_rgb], axis=-1)
            else:
                feat = self.fcam(h_p, h_rgb, x_valid)
        return self.regressor(feat)

    def __call__(self, image, pressure, valid):
        f_rgb, f_p = self.encode(image, pressure)
        return self.decode(f_rgb, f_p, valid)
