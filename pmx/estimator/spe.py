"""Sparse Pressure Encoder (SPE): a pressure map as a Hilbert-ordered set of active points.

Per frame (``pressure`` (..., rows, cols), normalised to [0, 1]):

1. ``select_points``: the ``max_points`` strongest cells are taken (``lax.top_k``, a fixed count so
   the module jits once), those above ``pressure_threshold`` are *active* (mask); active points are
   put first, in the order of the mat's Hilbert curve (``pmx.estimator.hilbert``), inactive slots
   follow and are masked everywhere. When more than ``max_points`` cells are active the weakest are
   dropped (the budget is a config field).
2. Each point is ``(x, y, p)`` with x, y the cell centre scaled to [-1, 1] over the mat's rows and
   columns; Fourier features ``[v, sin(2^k pi v), cos(2^k pi v)]_{k<F}`` of each coordinate.
3. An MLP embeds the points; a depthwise 1-D convolution along the Hilbert sequence mixes each point
   with its curve neighbours (which are mat neighbours); ``spe_layers`` masked self-attention blocks
   relate all points.
4. Attention pooling with a learned query gives the fixed-length vector (width); a frame without
   any active cell (flight, or nobody on the mat) yields a learned *empty* token instead.

Masking makes the result independent of what inactive cells hold and of the padding length.
"""

from __future__ import annotations

import functools

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from pmx.estimator.config import ModelConfig
from pmx.estimator.hilbert import mat_rank



@functools.lru_cache(maxsize=8)
def _rank(rows: int, cols: int, order: int) -> np.ndarray:
    return mat_rank(rows, cols, order)


def select_points(pressure, rank, max_points: int, threshold: float):
    """Active points of maps ``pressure`` (M, rows, cols) in Hilbert order.

    Args:
      pressure: (M, rows, cols) float in [0, 1].
      rank: (rows, cols) int Hilbert rank of each cell (``hilbert.mat_rank``).
    Returns:
      points (M, K, 3) ``(x, y, p)`` with x, y in [-1, 1] (zeros where masked), mask (M, K) bool,
      cell (M, K) int flat cell index (row * cols + col).
    """
    m, rows, cols = pressure.shape
    flat = pressure.reshape(m, rows * cols)
    k = min(int(max_points), rows * cols)
    vals, idx = jax.lax.top_k(flat, k)
    mask = vals > threshold
    r_flat = jnp.asarray(rank.reshape(-1), dtype=jnp.int32)
    key = jnp.where(mask, r_flat[idx], rows * cols + jnp.arange(k, dtype=jnp.int32)[None, :])
    order = jnp.argsort(key, axis=-1)
    idx = jnp.take_along_axis(idx, order, axis=-1)
    vals = jnp.take_along_axis(vals, order, axis=-1)
    mask = jnp.take_along_axis(mask, order, axis=-1)
    r = (idx // cols).astype(pressure.dtype)
    c = (idx % cols).astype(pressure.dtype)
    x = (r + 0.5) / rows * 2.0 - 1.0
    y = (c + 0.5) / cols * 2.0 - 1.0
    pts = jnp.stack([x, y, vals], axis=-1) * mask[..., None]
    return pts, mask, idx


def fourier_features(points, num_freqs: int):
    """(..., C) -> (..., C * (1 + 2F)): the raw value and sin/cos at frequencies 2^k * pi."""
    freqs = (2.0 ** jnp.arange(num_freqs)) * jnp.pi
    ang = points[..., None] * freqs                               # (..., C, F)
    feats = jnp.concatenate([points[..., None], jnp.sin(ang), jnp.cos(ang)], axis=-1)
    return feats.reshape(points.shape[:-1] + (-1,))


class PointBlock(nn.Module):
    """Pre-norm masked self-attention + MLP over the points."""

    width: int
    heads: int

    @nn.compact
    def __call__(self, h, mask):
        pair = mask[:, None, :, None] & mask[:, None, None, :]
        a = nn.MultiHeadDotProductAttention(num_heads=self.heads)(nn.LayerNorm()(h), mask=pair)
        h = (h + a) * mask[..., None]
        f = nn.Dense(2 * self.width)(nn.LayerNorm()(h))
        f = nn.Dense(self.width)(nn.gelu(f))
        return (h + f) * mask[..., None]


class SparsePressureEncoder(nn.Module):
    """(..., rows, cols) pressure -> (..., width) pressure feature ``f_p``."""

    cfg: ModelConfig

    @nn.compact
    def __call__(self, pressure):
        cfg = self.cfg
        if pressure.shape[-2:] != (cfg.mat_rows, cfg.mat_cols):
            raise ValueError(f"pressure maps are {pressure.shape[-2:]}, the model expects "
                             f"{(cfg.mat_rows, cfg.mat_cols)} (ModelConfig.mat_rows/mat_cols)")
        lead = pressure.shape[:-2]
        maps = pressure.reshape((-1, cfg.mat_rows, cfg.mat_cols))
        pts, mask, _ = select_points(maps, _rank(cfg.mat_rows, cfg.mat_cols, cfg.hilbert_order), cfg.max_points, cfg.pressure_threshold)
        h = fourier_features(pts, cfg.fourier_freqs)
        h = nn.Dense(cfg.width)(h)
        h = nn.Dense(cfg.width)(nn.gelu(h))
        h = h * mask[..., None]
        local = nn.Conv(cfg.width, (3,), padding="SAME", feature_group_count=cfg.width, name="curve_conv")(h)
        h = (h + local) * mask[..., None]
        for i in range(cfg.spe_layers):
            h = PointBlock(cfg.width, cfg.heads, name=f"block{i}")(h, mask)
        h = nn.LayerNorm()(h)
        query = self.param("pool_query", nn.initializers.normal(0.02), (1, 1, cfg.width))
        query = jnp.broadcast_to(query, (h.shape[0], 1, cfg.width))
        pooled = nn.MultiHeadDotProductAttention(num_heads=cfg.heads, name="pool")(
            query, h, mask=mask[:, None, None, :])[:, 0]
        empty = self.param("empty_token", nn.initializers.normal(0.02), (cfg.width,))
        any_active = jnp.any(mask, axis=-1, keepdims=True)
        out = jnp.where(any_active, pooled, empty[None, :])
        out = nn.Dense(cfg.width)(out)
        out = nn.LayerNorm()(out)
        return out.reshape(lead + (cfg.width,))
