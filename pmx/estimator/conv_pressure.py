"""The w/o-SPE ablation: a plain convolutional encoder of the dense pressure map.

(..., rows, cols) normalised pressure in [0, 1] -> (..., width): four stride-2 3x3 convolutions
(16, 32, 64, 128 channels) with GroupNorm and GELU, global average pooling, Dense. It sees every
cell (active or not), which is what SPE's sparse serialisation is compared against.
"""

from __future__ import annotations

import flax.linen as nn
import jax.numpy as jnp


class ConvPressureEncoder(nn.Module):
    width: int
    channels: tuple[int, ...] = (16, 32, 64, 128)

    @nn.compact
    def __call__(self, pressure):
        lead = pressure.shape[:-2]
        x = pressure.reshape((-1,) + pressure.shape[-2:] + (1,))
        for c in self.channels:
            x = nn.Conv(c, (3, 3), strides=(2, 2), padding="SAME")(x)
            x = nn.GroupNorm(num_groups=min(8, c))(x)
            x = nn.gelu(x)
        x = jnp.concatenate([jnp.mean(x, axis=(1, 2)), jnp.max(x, axis=(1, 2))], axis=-1)
        x = nn.Dense(self.width)(x)
        x = nn.LayerNorm()(x)
        return x.reshape(lead + (self.width,))
