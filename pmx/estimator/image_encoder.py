"""Image branch of FRAPPE++: per-frame visual features ``f_rgb`` of width ``cfg.width``.

Two inputs (``ModelConfig.image_input``):

* ``"features"``: precomputed per-frame vectors (..., D) -- MotionPRO ships 2048-d CLIFF/HRNet-W48
  features, pmx's synthetic data a documented stand-in -- normalised by the dataset statistics
  (see ``pmx.estimator.data``) and projected to the model width (LayerNorm, Dense, GELU, Dense).
* ``"crops"``: raw RGB person crops (..., H, W, 3) in [0, 1] through a small convolutional encoder
  (four stride-2 3x3 convolutions, global average pooling), trained with the rest. No weights are
  downloaded. The crops are cut from ``color/`` around the person boxes by
  ``pmx.estimator.data.load_crops`` (stored uint8, divided by 255 per batch).
"""

from __future__ import annotations

import flax.linen as nn
import jax.numpy as jnp

from pmx.estimator.config import ModelConfig


class ConvImageEncoder(nn.Module):
    """Small CNN for raw crops: (..., H, W, 3) -> (..., width)."""

    width: int
    channels: tuple[int, ...] = (32, 64, 128, 256)

    @nn.compact
    def __call__(self, crops):
        lead = crops.shape[:-3]
        x = crops.reshape((-1,) + crops.shape[-3:]) * 2.0 - 1.0
        for c in self.channels:
            x = nn.Conv(c, (3, 3), strides=(2, 2), padding="SAME")(x)
            x = nn.GroupNorm(num_groups=min(8, c))(x)
            x = nn.gelu(x)
        x = jnp.mean(x, axis=(1, 2))
        x = nn.Dense(self.width)(x)
        return x.reshape(lead + (self.width,))


class ImageEncoder(nn.Module):
    """(..., D) features or (..., H, W, 3) crops -> (..., width)."""

    cfg: ModelConfig

    @nn.compact
    def __call__(self, image):
        cfg = self.cfg
        if cfg.image_input == "crops":
            h = ConvImageEncoder(cfg.width)(image)
        else:
            if image.shape[-1] != cfg.feature_dim:
                raise ValueError(f"image features have dimension {image.shape[-1]}, the model expects "
                                 f"{cfg.feature_dim} (ModelConfig.feature_dim)")
            h = nn.LayerNorm()(image)
            h = nn.Dense(cfg.width)(h)
            h = nn.gelu(h)
            h = nn.Dense(cfg.width)(h)
        return nn.LayerNorm()(h)
