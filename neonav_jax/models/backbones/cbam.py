"""CBAM (Woo et al. 2018), as in the official code (Jongchan/attention-module).

Channel gate: ``sigmoid(MLP(avgpool(x)) + MLP(maxpool(x)))`` with one shared MLP
``C -> C/16 -> C`` (biases, ReLU between). Spatial gate: ``sigmoid(BN(conv7x7([max_c, mean_c])))``,
2 -> 1 channels, no conv bias. Channel first, then spatial; the bottlenecks apply it to the
residual branch before the addition. Per block it adds ``2*C*C/16 + C/16 + C + 98 + 2``
parameters (ResNet-50 + CBAM: 28,089,624 with the 1000-class head).
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from neonav_jax.models.backbones.common import Dtype, batch_norm, conv

__all__ = ["CBAM"]


class CBAM(nn.Module):
    """Convolutional block attention on ``[B, H, W, C]``; returns the same shape and dtype."""

    reduction: int = 16
    spatial_kernel: int = 7
    dtype: Dtype = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array, train: bool) -> jax.Array:
        c = x.shape[-1]
        hidden = max(1, c // self.reduction)
        fc1 = nn.Dense(hidden, dtype=self.dtype, param_dtype=jnp.float32, name="mlp_fc1")
        fc2 = nn.Dense(c, dtype=self.dtype, param_dtype=jnp.float32, name="mlp_fc2")
        mlp = lambda v: fc2(nn.relu(fc1(v)))
        avg = jnp.mean(x.astype(jnp.float32), axis=(1, 2)).astype(self.dtype)
        mx = jnp.max(x, axis=(1, 2))
        channel = nn.sigmoid(mlp(avg) + mlp(mx))  # [B, C]
        x = x * channel[:, None, None, :].astype(x.dtype)

        pooled = jnp.concatenate(
            [
                jnp.max(x, axis=-1, keepdims=True),
                jnp.mean(x.astype(jnp.float32), axis=-1, keepdims=True).astype(x.dtype),
            ],
            axis=-1,
        )
        s = conv(1, self.spatial_kernel, dtype=self.dtype, name="spatial_conv")(pooled)
        s = batch_norm(train, dtype=self.dtype, name="spatial_bn")(s)
        return x * nn.sigmoid(s).astype(x.dtype)
