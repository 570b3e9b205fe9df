"""Temporal Context Aggregation Module (TCAM), and the temporal blocks of the ablations.

Input: the features of a window of L frames with its N neighbouring windows on each side, laid out
as one extended sequence ``x_ext`` (B, (2N+1) L, W) -- windows t-N .. t+N, the current one in the
middle -- and ``valid`` (B, (2N+1) L) bool (False for frames beyond the sequence's ends).

* Within the window: a GRU over the L frames, then masked self-attention (pre-norm, residual).
* Outside it: each neighbouring window is average-pooled over its valid frames to one vector
  ``e_{t+i}`` (paper Eq. e = 1/L sum_j x^j; a window with no valid frame is masked out), and the
  window (query) attends to ``f_t = [e_{t-N} .. e_{t-1}, h_t, e_{t+1} .. e_{t+N}]`` (keys/values)
  by cross-attention, followed by an FFN; residuals and LayerNorms around each.

``PerFrameBlock`` (w/o TCAM) is a per-frame residual MLP with no temporal context;
``GRUBlock`` (FRAPPE baseline) is the in-window GRU only.
"""

from __future__ import annotations

import flax.linen as nn
import jax.numpy as jnp


def pool_neighbours(x_ext, valid, window: int, neighbours: int):
    """Split an extended sequence into the current window and the pooled neighbours.

    Args:
      x_ext: (B, (2N+1) L, W) features; valid: (B, (2N+1) L) bool.
    Returns:
      x (B, L, W) the current window, x_valid (B, L), e (B, 2N, W) the mean of each neighbouring
      window's valid frames (order t-N .. t-1, t+1 .. t+N; zeros when none is valid), e_valid (B, 2N).
    """
    b, n_frames, w = x_ext.shape
    n_win = 2 * neighbours + 1
    if n_frames != n_win * window:
        raise ValueError(f"extended sequence has {n_frames} frames, expected (2N+1)L = {n_win * window}")
    xs = x_ext.reshape(b, n_win, window, w)
    vs = valid.reshape(b, n_win, window).astype(x_ext.dtype)
    count = vs.sum(axis=-1)                                           # (B, 2N+1)
    mean = (xs * vs[..., None]).sum(axis=2) / jnp.maximum(count, 1.0)[..., None]
    others = [i for i in range(n_win) if i != neighbours]
    e = mean[:, others]
    e_valid = count[:, others] > 0
    return xs[:, neighbours], valid.reshape(b, n_win, window)[:, neighbours], e, e_valid


class FFN(nn.Module):
    width: int
    mult: int = 2

    @nn.compact
    def __call__(self, x):
        h = nn.Dense(self.mult * self.width)(nn.LayerNorm()(x))
        return nn.Dense(self.width)(nn.gelu(h))


class TCAM(nn.Module):
    width: int
    heads: int
    window: int
    neighbours: int

    @nn.compact
    def __call__(self, x_ext, valid):
        x, x_valid, e, e_valid = pool_neighbours(x_ext, valid, self.window, self.neighbours)
        h = x + nn.RNN(nn.GRUCell(self.width), name="gru")(nn.LayerNorm()(x))
        self_mask = x_valid[:, None, None, :]
        h = h + nn.MultiHeadDotProductAttention(num_heads=self.heads, name="self_attn")(
            nn.LayerNorm()(h), mask=self_mask)
        n = self.neighbours
        f = jnp.concatenate([e[:, :n], h, e[:, n:]], axis=1)               # (B, L + 2N, W)
        f_valid = jnp.concatenate([e_valid[:, :n], x_valid, e_valid[:, n:]], axis=1)
        h = h + nn.MultiHeadDotProductAttention(num_heads=self.heads, name="cross_attn")(
            nn.LayerNorm()(h), nn.LayerNorm()(f), mask=f_valid[:, None, None, :])
        h = h + FFN(self.width)(h)
        return nn.LayerNorm()(h), x_valid


class PerFrameBlock(nn.Module):
    """w/o TCAM: the current window, frame by frame (no temporal context)."""

    width: int
    window: int
    neighbours: int

    @nn.compact
    def __call__(self, x_ext, valid):
        x, x_valid, _, _ = pool_neighbours(x_ext, valid, self.window, self.neighbours)
        h = x + FFN(self.width)(x)
        return nn.LayerNorm()(h), x_valid


class GRUBlock(nn.Module):
    """FRAPPE baseline: a GRU inside the window, no attention, no neighbouring windows."""

    width: int
    window: int
    neighbours: int

    @nn.compact
    def __call__(self, x_ext, valid):
        x, x_valid, _, _ = pool_neighbours(x_ext, valid, self.window, self.neighbours)
        h = x + nn.RNN(nn.GRUCell(self.width), name="gru")(nn.LayerNorm()(x))
        return nn.LayerNorm()(h), x_valid
