"""Fusion Cross-Attention Module (FCAM): pressure features query the image features.

``Q = W_q f_p``, ``K = W_k f_rgb``, ``V = W_v f_rgb`` over the L frames of a window (each pressure
frame attends to the window's image frames, invalid frames masked as keys);
``f_FCAM = Attention(Q, K, V)``, then a position-wise FFN with a residual connection, and the
result concatenated with ``f_p``: output (B, L, 2 W).
"""

from __future__ import annotations

import flax.linen as nn
import jax.numpy as jnp

from pmx.estimator.tcam import FFN


class FCAM(nn.Module):
    width: int
    heads: int

    @nn.compact
    def __call__(self, f_p, f_rgb, valid):
        f = nn.MultiHeadDotProductAttention(num_heads=self.heads, name="cross_attn")(
            nn.LayerNorm()(f_p), nn.LayerNorm()(f_rgb), mask=valid[:, None, None, :])
        f = f + FFN(self.width)(f)
        return jnp.concatenate([nn.LayerNorm()(f), f_p], axis=-1)
