"""Fusion Cross-Attention Module (FCAM): pressure features query the image features.

``Q = W_q f_p``, ``K = W_k f_rgb``, ``V = W_v f_rgb`` over the L frames of a window (each pressure
frame attends to the window's image frames, invalid frames masked as keys);
``f_FCAM = Attention(Q, K, V)``, then a position-wise FFN with a residual connection, and the
result concatenated with ``f_p``: output (B, L, 2 W).

Where a query sits in time. The attention logits carry a learned relative-position bias per head,
``b_h(i - j)`` for pressure frame i and image frame j (T5 / ALiBi-style), initialised to
``-s_h |i - j|`` with slopes ``s_h = fcam_slope * 4^-h`` (2, 0.5, 0.125, ... frames^-1 by default:
the first head starts local, later heads see the whole window). Without it the attention is blind
to time: pressure frames that look alike -- a still stance while the arms move, the same foot
pattern through a squat -- give the same query and therefore *the same* fused feature for every
frame of the window, so the image's per-frame pose never reaches the regressor (measured in
docs/estimator.md: the fused feature varied 0.5 % as much within a window as the image feature).
A zero-initialised bias (``fcam_slope = 0``) does not break that symmetry within a CPU-sized budget:
Adam moves it by about the learning rate per step (0.1 after 100 steps), far from the few units a
frame-aligned softmax over 20 frames needs.
"""

from __future__ import annotations

import flax.linen as nn
import jax.numpy as jnp

from pmx.estimator.tcam import FFN


class WindowCrossAttention(nn.Module):
    """Multi-head cross-attention ``softmax(Q K^T / sqrt(d) + b(i - j)) V`` with a learned relative
    position bias; parameters ``query``, ``key``, ``value``, ``out`` as ``nn.MultiHeadDotProductAttention``
    names them, plus ``rel_bias`` (heads, Lq + Lk - 1)."""

    width: int
    heads: int
    slope: float = 2.0

    @nn.compact
    def __call__(self, x_q, x_kv, kv_valid):
        lq, lk = x_q.shape[-2], x_kv.shape[-2]
        hd = self.width // self.heads
        q = nn.DenseGeneral((self.heads, hd), name="query")(x_q)
        k = nn.DenseGeneral((self.heads, hd), name="key")(x_kv)
        v = nn.DenseGeneral((self.heads, hd), name="value")(x_kv)
        slopes = jnp.asarray([self.slope * 4.0 ** -h for h in range(self.heads)], jnp.float32)

        def init(key, shape):                       # column c holds offset i - j = c - (Lk - 1)
            return -slopes[:, None] * jnp.abs(jnp.arange(shape[1]) - (lk - 1))[None, :].astype(jnp.float32)

        table = self.param("rel_bias", init, (self.heads, lq + lk - 1))
        off = jnp.arange(lq)[:, None] - jnp.arange(lk)[None, :] + (lk - 1)
        bias = table[:, off][None]                                        # (1, heads, Lq, Lk)
        out = nn.dot_product_attention(q, k, v, bias=bias, mask=kv_valid[:, None, None, :])
        return nn.DenseGeneral(self.width, axis=(-2, -1), name="out")(out)


class FCAM(nn.Module):
    width: int
    heads: int
    slope: float = 2.0

    @nn.compact
    def __call__(self, f_p, f_rgb, valid):
        f = WindowCrossAttention(self.width, self.heads, self.slope, name="cross_attn")(
            nn.LayerNorm()(f_p), nn.LayerNorm()(f_rgb), valid)
        f = f + FFN(self.width)(f)
        return jnp.concatenate([nn.LayerNorm()(f), f_p], axis=-1)
