"""CSP-ResNeSt-50: ResNeSt blocks inside cross-stage partial (CSPNet) stages.

The paper (Yu & Tian, section 2.2) splits a stage's features in two, sends one part through
ResNeSt blocks and a convolution, and merges the parts into ``3c/2`` channels. Our channel
plan, per stage of output width ``c`` (256, 512, 1024, 2048 at full size; ``c = 4 * width *
2**s``) and depth ``n`` (3, 4, 6, 3)::

    x [Cin]  --(stages 2-4: 2x2/2 avg pool, ceil mode)--> 1x1 conv Cin -> c, BN, ReLU  (entry)
       split channels: bypass = first c/2, main = last c/2
       main: n ResNeSt bottlenecks c/2 -> c/2 (planes c/8, radix 2, identity shortcuts)
             -> 1x1 conv c/2 -> c, BN, ReLU                               (partial transition)
       concat [bypass c/2, main c] = 3c/2 channels                               (the 3c/2 merge)
       -> 1x1 conv 3c/2 -> c, BN, ReLU                                               (fuse)

The stem is ResNeSt's deep stem (32-32-64) and max-pool; the output keeps 2048 channels, so the
pooled feature is 2048-D as for the other backbones. Downsampling is parameter-free (average
pool, as in ResNeSt's avg-down shortcuts) rather than a strided 3x3 over the full width, and the
blocks run at half the channels of ResNeSt-50's: that is where the saving comes from
(docs/backbones.md has the counts).
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from neonav_jax.models.backbones.common import Dtype, avg_pool_ceil, batch_norm, conv
from neonav_jax.models.backbones.resnest import ResNeStBottleneck
from neonav_jax.models.backbones.resnet import EXPANSION, outputs, stem

__all__ = ["CSPResNeSt", "CSPStage"]


class CSPStage(nn.Module):
    """One cross-stage partial stage: ``[B, H, W, Cin] -> [B, H/stride, W/stride, channels]``."""

    channels: int
    depth: int
    stride: int = 1
    radix: int = 2
    cbam: bool = False
    zero_init_last: bool = True
    dtype: Dtype = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array, train: bool) -> jax.Array:
        c, d = self.channels, self.dtype
        if c % 8:
            raise ValueError(f"CSP stage width must be a multiple of 8, got {c}")
        if self.stride > 1:
            x = avg_pool_ceil(x, 2, self.stride)
        x = conv(c, 1, dtype=d, name="entry_conv")(x)
        x = nn.relu(batch_norm(train, dtype=d, name="entry_bn")(x))
        bypass, main = x[..., : c // 2], x[..., c // 2 :]
        for i in range(self.depth):
            main = ResNeStBottleneck(
                planes=c // 8,
                radix=self.radix,
                cbam=self.cbam,
                zero_init_last=self.zero_init_last,
                dtype=d,
                name=f"block{i}",
            )(main, train)
        main = conv(c, 1, dtype=d, name="partial_conv")(main)
        main = nn.relu(batch_norm(train, dtype=d, name="partial_bn")(main))
        x = jnp.concatenate([bypass, main], axis=-1)  # 3c/2
        x = conv(c, 1, dtype=d, name="fuse_conv")(x)
        return nn.relu(batch_norm(train, dtype=d, name="fuse_bn")(x))


class CSPResNeSt(nn.Module):
    """CSP-ResNeSt-50 (see the module docstring for the channel plan).

    Attributes as ``ResNet``: ``stage_sizes``, ``width`` (stage-1 planes; stage widths are
    ``4 * width * 2**s``), ``stem_width`` (None: ``width // 2``, deep stem), ``radix``, ``cbam``,
    ``num_classes``, ``dtype``.
    """

    stage_sizes: Sequence[int] = (3, 4, 6, 3)
    width: int = 64
    stem_width: int | None = None
    radix: int = 2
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
        """``x [B, H, W, 3] float32`` -> ``(features [B, D] f32, feature_map [B, h, w, D] f32)``;
        with ``num_classes`` set the first output is ``logits [B, num_classes]``."""
        sw = self.stem_width or self.width // 2
        x = stem(x.astype(self.dtype), train, deep=True, width=sw, dtype=self.dtype)
        for s, n in enumerate(self.stage_sizes):
            x = CSPStage(
                channels=EXPANSION * self.width * 2**s,
                depth=n,
                stride=1 if s == 0 else 2,
                radix=self.radix,
                cbam=self.cbam,
                zero_init_last=self.zero_init_last,
                dtype=self.dtype,
                name=f"stage{s + 1}",
            )(x, train)
        return outputs(self, x)
