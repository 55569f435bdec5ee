"""ResNet-50 as timm's ``resnet50``, and the ResNet trunk that ResNeSt reuses.

Trunk: stem (7x7/2 conv -> BN -> ReLU, or the deep 3x3 stem), 3x3/2 max-pool, four stages of
bottlenecks (stride 2 in the first block of stages 2-4), global average pool, optional linear
head. The plain bottleneck is timm's: 1x1 -> BN -> ReLU -> 3x3 (the stride) -> BN -> ReLU ->
1x1 (x4) -> BN -> [CBAM] -> + shortcut -> ReLU. Shortcut where shape changes: 1x1 strided conv +
BN, or with ``avg_down`` a 2x2/2 ceil-mode average pool (count_include_pad=False) then 1x1 + BN.

Flax names mirror timm's where they can (``layer2_0/conv1``, ``bn1``, ...); the stem is
``stem_conv``/``stem_bn`` (deep: ``stem_conv1..3``/``stem_bn1..3``), the shortcut
``downsample_conv``/``downsample_bn``, the head ``head`` (see ``timm_import``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from neonav_jax.models.backbones.cbam import CBAM
from neonav_jax.models.backbones.common import (
    Dtype,
    avg_pool_ceil,
    batch_norm,
    conv,
    global_avg_pool,
    max_pool_torch,
)

__all__ = ["EXPANSION", "Bottleneck", "ResNet", "outputs", "shortcut", "stem"]

EXPANSION = 4


def shortcut(
    x: jax.Array, out: int, stride: int, *, avg_down: bool, train: bool, dtype: Dtype
) -> jax.Array:
    """The residual shortcut of a block; identity when shape is unchanged.

    Must be called inside a compact ``__call__``: it creates ``downsample_conv`` and
    ``downsample_bn`` in the calling module.
    """
    if stride == 1 and x.shape[-1] == out:
        return x
    if avg_down:
        if stride > 1:
            x = avg_pool_ceil(x, 2, stride)
        x = conv(out, 1, dtype=dtype, name="downsample_conv")(x)
    else:
        x = conv(out, 1, stride, dtype=dtype, name="downsample_conv")(x)
    return batch_norm(train, dtype=dtype, name="downsample_bn")(x)


def stem(x: jax.Array, train: bool, *, deep: bool, width: int, dtype: Dtype) -> jax.Array:
    """The stem then the 3x3/2 max-pool: ``[B, H, W, 3] -> [B, ~H/4, ~W/4, C]``.

    7x7 stem: ``C = width``; deep stem: 3x3/2 ``width`` -> 3x3 ``width`` -> 3x3 ``2 * width``.
    Called inside a compact ``__call__`` (creates ``stem_*`` in the calling module).
    """
    if deep:
        for i, (c, s) in enumerate(((width, 2), (width, 1), (2 * width, 1)), start=1):
            x = conv(c, 3, s, dtype=dtype, name=f"stem_conv{i}")(x)
            x = nn.relu(batch_norm(train, dtype=dtype, name=f"stem_bn{i}")(x))
    else:
        x = conv(width, 7, 2, dtype=dtype, name="stem_conv")(x)
        x = nn.relu(batch_norm(train, dtype=dtype, name="stem_bn")(x))
    return max_pool_torch(x, 3, 2, 1)


class Bottleneck(nn.Module):
    """timm's ResNet bottleneck: ``[B, H, W, Cin] -> [B, H/stride, W/stride, 4 * planes]``."""

    planes: int
    stride: int = 1
    avg_down: bool = False
    cbam: bool = False
    zero_init_last: bool = True
    dtype: Dtype = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array, train: bool) -> jax.Array:
        out = EXPANSION * self.planes
        d = self.dtype
        y = conv(self.planes, 1, dtype=d, name="conv1")(x)
        y = nn.relu(batch_norm(train, dtype=d, name="bn1")(y))
        y = conv(self.planes, 3, self.stride, dtype=d, name="conv2")(y)
        y = nn.relu(batch_norm(train, dtype=d, name="bn2")(y))
        y = conv(out, 1, dtype=d, name="conv3")(y)
        y = batch_norm(train, dtype=d, zero_init=self.zero_init_last, name="bn3")(y)
        if self.cbam:
            y = CBAM(dtype=d, name="cbam")(y, train)
        s = shortcut(x, out, self.stride, avg_down=self.avg_down, train=train, dtype=d)
        return nn.relu(y + s)


class ResNet(nn.Module):
    """A ResNet trunk; ``get_backbone("resnet50")`` is this with its defaults.

    Attributes:
        stage_sizes: blocks per stage, ``(3, 4, 6, 3)`` for the -50 models.
        width: planes of stage 1 (doubling each stage); output width ``4 * width * 2**(S-1)``.
        stem_width: stem output width (7x7 stem) or half of it (deep stem, timm's convention);
            None: ``width`` (7x7) or ``width // 2`` (deep).
        deep_stem: timm's "deep" stem (3x3/2 sw -> 3x3 sw -> 3x3 2*sw, each BN + ReLU).
        avg_down: average-pool shortcuts (ResNet-D / ResNeSt).
        block_cls: the bottleneck; called as ``block_cls(planes=, stride=, avg_down=, cbam=,
            zero_init_last=, dtype=, name=)(x, train)``.
        cbam: CBAM on every block's residual branch.
        num_classes: None for no head; otherwise the first output is the logits.
        dtype: compute dtype (float32 or bfloat16); parameters and statistics stay float32.
    """

    stage_sizes: Sequence[int] = (3, 4, 6, 3)
    width: int = 64
    stem_width: int | None = None
    deep_stem: bool = False
    avg_down: bool = False
    block_cls: Callable[..., nn.Module] = Bottleneck
    cbam: bool = False
    num_classes: int | None = None
    zero_init_last: bool = True
    dtype: Dtype = jnp.float32

    @property
    def num_features(self) -> int:
        """Width of the pooled feature and of the last feature map (2048 at full size)."""
        return EXPANSION * self.width * 2 ** (len(self.stage_sizes) - 1)

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> tuple[jax.Array, jax.Array]:
        """``x [B, H, W, 3] float32`` -> ``(features [B, D] f32, feature_map [B, h, w, D] f32)``.

        ``D = num_features``, ``h = ceil(H / 32)`` (roughly; torch's conv/pool arithmetic). With
        ``num_classes`` set the first output is ``logits [B, num_classes]`` f32 instead.
        """
        sw = self.stem_width or (self.width // 2 if self.deep_stem else self.width)
        x = stem(x.astype(self.dtype), train, deep=self.deep_stem, width=sw, dtype=self.dtype)
        for s, n in enumerate(self.stage_sizes):
            for b in range(n):
                x = self.block_cls(
                    planes=self.width * 2**s,
                    stride=2 if (s > 0 and b == 0) else 1,
                    avg_down=self.avg_down,
                    cbam=self.cbam,
                    zero_init_last=self.zero_init_last,
                    dtype=self.dtype,
                    name=f"layer{s + 1}_{b}",
                )(x, train)
        return outputs(self, x)


def outputs(module: Any, x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Pooled features (or head logits) and the float32 feature map, inside a compact call."""
    features = global_avg_pool(x)
    if module.num_classes is not None:
        features = nn.Dense(
            module.num_classes, dtype=module.dtype, param_dtype=jnp.float32, name="head"
        )(features)
    return features.astype(jnp.float32), x.astype(jnp.float32)
