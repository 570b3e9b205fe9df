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
import numpy as np

from pmx.estimator.config import ModelConfig
from pmx.estimator.conv_pressure import ConvPressureEncoder
from pmx.estimator.fcam import FCAM
from pmx.estimator.image_encoder import ImageEncoder
from pmx.estimator.regressor import Regressor
from pmx.estimator.spe import SparsePressureEncoder, check_point_input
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
            f_p = self._encode_pressure(pressure)
        return f_rgb, f_p

    def _encode_pressure(self, pressure):
        """``pressure_encoder`` over every frame; with ``spe_chunk`` (SPE only) the frames are cut into
        chunks of that many, encoded one after another by ``nn.scan`` with the parameters broadcast
        (the same parameter tree as one pass) and ``nn.remat`` (each chunk's activations recomputed
        in the backward pass): a step's memory then grows with the chunk, not with batch x frames.
        Padded frames (no active point) are cut off again."""
        chunk = self.cfg.spe_chunk
        if not chunk or not isinstance(self.pressure_encoder, SparsePressureEncoder):
            return self.pressure_encoder(pressure)
        # per-frame trailing dims: dense maps (..., rows, cols); a point set (..., K, 3) and (..., K)
        if isinstance(pressure, dict):
            check_point_input(pressure)
        inputs, tails = (pressure, {"points": 2, "mask": 1}) if isinstance(pressure, dict) else \
            ({"maps": pressure}, {"maps": 2})
        first = next(iter(tails))
        lead = inputs[first].shape[:inputs[first].ndim - tails[first]]
        m = int(np.prod(lead, dtype=np.int64))
        n = -(-m // chunk)

        def cut(name, x):
            x = x.reshape((m,) + x.shape[x.ndim - tails[name]:])
            x = jnp.pad(x, [(0, n * chunk - m)] + [(0, 0)] * (x.ndim - 1))
            return x.reshape((n, chunk) + x.shape[1:])

        def body(encoder, carry, x):
            return carry, encoder(x["maps"] if "maps" in x else x)

        scan = nn.scan(nn.remat(body), variable_broadcast="params", split_rngs={"params": False})
        _, out = scan(self.pressure_encoder, None, {k: cut(k, v) for k, v in inputs.items()})   # (n, chunk, W)
        return out.reshape((n * chunk, -1))[:m].reshape(lead + (self.cfg.width,))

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
