"""Sparse Pressure Encoder (SPE): a pressure map as a Hilbert-ordered set of active points.

Per frame (``pressure`` (..., rows, cols), normalised to [0, 1]):

1. ``select_points``: the ``max_points`` strongest cells are taken (``lax.top_k``, a fixed count so
   the module jits once), those above ``pressure_threshold`` are *active* (mask); active points are
   put first, in the order of the mat's Hilbert curve (``pmx.estimator.hilbert``), inactive slots
   follow and are masked everywhere. When more than ``max_points`` cells are active the weakest are
   dropped (the budget is a config field).
2. Each point is ``(x, y, p)`` with x, y the cell centre scaled to [-1, 1] over the mat's rows and
   columns; Fourier features ``[v, sin(2^k pi v), cos(2^k pi v)]_{k<F}`` of each coordinate.
3. An MLP embeds the points; a depthwise 1-D convolution along the Hilbert sequence (``CurveConv``) mixes each point
   with its curve neighbours (which are mat neighbours); ``spe_layers`` masked self-attention blocks
   relate all points.
4. Attention pooling with a learned query gives the fixed-length vector (width); a frame without
   any active cell (flight, or nobody on the mat) yields a learned *empty* token instead.

Masking makes the result independent of what inactive cells hold and of the padding length.

Two equivalent inputs (same parameters, same output):

* dense maps (..., rows, cols): the selection runs in the graph (``select_points``, ``lax.top_k``
  over every cell); convenient for inference on raw maps;
* the precomputed point set ``{"points": (..., K, 3), "mask": (..., K)}`` from
  ``select_points_numpy`` (numpy, bit-identical to ``select_points``: ties broken towards the lower
  cell index as ``lax.top_k`` does, coordinates gathered from the same per-cell table). The
  training pipeline (``pmx.estimator.data``) selects each frame's points once per sequence and
  feeds these, so a train step no longer sorts 19,200 cells for every frame of every context window.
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


@functools.lru_cache(maxsize=8)
def cell_xy(rows: int, cols: int) -> np.ndarray:
    """(rows * cols, 2) float32 cell centres scaled to [-1, 1]: x over the rows, y over the columns."""
    r, c = np.meshgrid(np.arange(rows, dtype=np.float64), np.arange(cols, dtype=np.float64), indexing="ij")
    xy = np.stack([(r + 0.5) / rows * 2.0 - 1.0, (c + 0.5) / cols * 2.0 - 1.0], axis=-1)
    return xy.reshape(rows * cols, 2).astype(np.float32)


def _finish(xy_table, vals, idx, mask, xp):
    xy = xy_table[idx]                                               # (M, K, 2)
    pts = xp.concatenate([xy, vals[..., None]], axis=-1) * mask[..., None].astype(vals.dtype)
    return pts


def select_points(pressure, rank, max_points: int, threshold: float):
    """Active points of maps ``pressure`` (M, rows, cols) in Hilbert order (jax, in the graph).

    Args:
      pressure: (M, rows, cols) float in [0, 1].
      rank: (rows, cols) int Hilbert rank of each cell (``hilbert.mat_rank``).
    Returns:
      points (M, K, 3) ``(x, y, p)`` with x, y in [-1, 1] (zeros where masked), mask (M, K) bool,
      cell (M, K) int flat cell index (row * cols + col); K = min(max_points, rows * cols).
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
    pts = _finish(jnp.asarray(cell_xy(rows, cols)), vals, idx, mask, jnp)
    return pts, mask, idx


def select_points_numpy(pressure, rank, max_points: int, threshold: float, chunk: int = 256):
    """``select_points`` in numpy, bit-identical, for the data pipeline (once per frame).

    ``pressure`` (M, rows, cols) float32 in [0, 1] (e.g. ``counts.astype(float32) / 255``). Among
    equal values the lower cell index wins, as with ``lax.top_k``. Works in chunks of ``chunk``
    frames (a stable sort of every cell) so memory stays bounded for long sequences.
    Returns points (M, K, 3) float32, mask (M, K) bool, cell (M, K) int32.
    """
    p = np.asarray(pressure, dtype=np.float32)
    if p.ndim != 3:
        raise ValueError(f"pressure maps have shape {p.shape}; expected (frames, rows, cols)")
    m, rows, cols = p.shape
    n = rows * cols
    k = min(int(max_points), n)
    r_flat = np.asarray(rank, dtype=np.int64).reshape(-1)
    if r_flat.shape[0] != n:
        raise ValueError(f"Hilbert rank table has {r_flat.shape[0]} cells, the maps {rows} x {cols}")
    xy = cell_xy(rows, cols)
    pts = np.zeros((m, k, 3), np.float32)
    masks = np.zeros((m, k), bool)
    cells = np.zeros((m, k), np.int32)
    for s in range(0, m, chunk):
        flat = p[s:s + chunk].reshape(-1, n)
        idx = np.argsort(-flat, axis=-1, kind="stable")[:, :k]
        vals = np.take_along_axis(flat, idx, axis=-1)
        mask = vals > np.float32(threshold)
        key = np.where(mask, r_flat[idx], n + np.arange(k)[None, :])
        order = np.argsort(key, axis=-1, kind="stable")
        idx = np.take_along_axis(idx, order, axis=-1)
        vals = np.take_along_axis(vals, order, axis=-1)
        mask = np.take_along_axis(mask, order, axis=-1)
        pts[s:s + chunk] = _finish(xy, vals, idx, mask, np)
        masks[s:s + chunk] = mask
        cells[s:s + chunk] = idx
    return pts, masks, cells


def points_of_maps(pressure, cfg: ModelConfig, chunk: int = 256) -> dict:
    """SPE's precomputed input for maps (..., rows, cols) with ``cfg``'s budget, threshold and curve:
    ``{"points": (..., K, 3) float32, "mask": (..., K) bool}`` (numpy)."""
    p = np.asarray(pressure, dtype=np.float32)
    if p.shape[-2:] != (cfg.mat_rows, cfg.mat_cols):
        raise ValueError(f"pressure maps are {p.shape[-2:]}, the model expects {(cfg.mat_rows, cfg.mat_cols)}")
    lead = p.shape[:-2]
    pts, mask, _ = select_points_numpy(p.reshape((-1, cfg.mat_rows, cfg.mat_cols)),
                                       _rank(cfg.mat_rows, cfg.mat_cols, cfg.hilbert_order),
                                       cfg.max_points, cfg.pressure_threshold, chunk)
    k = pts.shape[1]
    return {"points": pts.reshape(lead + (k, 3)), "mask": mask.reshape(lead + (k,))}


def check_point_input(pressure: dict) -> None:
    """A precomputed point set must hold exactly ``points`` and ``mask`` (a ``ValueError`` otherwise)."""
    if set(pressure) != {"points", "mask"}:
        raise ValueError(f"SPE point input needs keys 'points' and 'mask', got {sorted(pressure)}")


def fourier_features(points, num_freqs: int):
    """(..., C) -> (..., C * (1 + 2F)): the raw value and sin/cos at frequencies 2^k * pi."""
    freqs = (2.0 ** jnp.arange(num_freqs)) * jnp.pi
    ang = points[..., None] * freqs                               # (..., C, F)
    feats = jnp.concatenate([points[..., None], jnp.sin(ang), jnp.cos(ang)], axis=-1)
    return feats.reshape(points.shape[:-1] + (-1,))


class CurveConv(nn.Module):
    """Depthwise 1-D convolution of width 3 along the point sequence (SAME zero padding):
    ``out[i] = k[0] x[i-1] + k[1] x[i] + k[2] x[i+1] + b`` per channel.

    The same function and parameters (``kernel`` (3, 1, W), ``bias`` (W,)) as
    ``nn.Conv(W, (3,), padding="SAME", feature_group_count=W)``, written as three shifted products:
    XLA's CPU grouped convolution is about 8x slower to train (measured, see docs/estimator.md).
    """

    width: int

    @nn.compact
    def __call__(self, h):
        k = self.param("kernel", nn.initializers.lecun_normal(), (3, 1, self.width))[:, 0]
        b = self.param("bias", nn.initializers.zeros_init(), (self.width,))
        hp = jnp.pad(h, ((0, 0), (1, 1), (0, 0)))
        return hp[:, :-2] * k[0] + hp[:, 1:-1] * k[1] + hp[:, 2:] * k[2] + b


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
        """``pressure``: dense maps (..., rows, cols) in [0, 1], or the precomputed point set
        ``{"points": (..., K, 3), "mask": (..., K)}`` (``points_of_maps``); same result."""
        cfg = self.cfg
        if isinstance(pressure, dict):
            check_point_input(pressure)
            pts, mask = pressure["points"], pressure["mask"]
            k = min(cfg.max_points, cfg.mat_rows * cfg.mat_cols)
            if pts.shape[-2:] != (k, 3) or mask.shape != pts.shape[:-1]:
                raise ValueError(f"SPE points are {pts.shape} with mask {mask.shape}; expected (..., {k}, 3) "
                                 f"and (..., {k}) (ModelConfig.max_points)")
            lead = pts.shape[:-2]
            pts = pts.reshape((-1, k, 3))
            mask = mask.reshape((-1, k)).astype(bool)
        else:
            if pressure.shape[-2:] != (cfg.mat_rows, cfg.mat_cols):
                raise ValueError(f"pressure maps are {pressure.shape[-2:]}, the model expects "
                                 f"{(cfg.mat_rows, cfg.mat_cols)} (ModelConfig.mat_rows/mat_cols)")
            lead = pressure.shape[:-2]
            maps = pressure.reshape((-1, cfg.mat_rows, cfg.mat_cols))
            pts, mask, _ = select_points(maps, _rank(cfg.mat_rows, cfg.mat_cols, cfg.hilbert_order),
                                         cfg.max_points, cfg.pressure_threshold)
        h = fourier_features(pts, cfg.fourier_freqs)
        h = nn.Dense(cfg.width)(h)
        h = nn.Dense(cfg.width)(nn.gelu(h))
        h = h * mask[..., None]
        local = CurveConv(cfg.width, name="curve_conv")(h)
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
