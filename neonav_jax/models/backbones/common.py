"""Layers shared by the backbones, each matching its PyTorch/timm counterpart exactly.

Padding is explicit (torch's symmetric ``padding=p``), pooling reproduces torch's
``ceil_mode`` and ``count_include_pad`` rules, and BatchNorm uses torch's eps (1e-5) and
momentum (0.1, i.e. Flax ``momentum=0.9``), so imported timm weights give timm's outputs.

Dtypes: ``dtype`` is the compute dtype (float32 or bfloat16); parameters and batch statistics
are always float32 (``param_dtype``; Flax's BatchNorm keeps its statistics in float32).
"""

from __future__ import annotations

import functools
import math
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax.linen.dtypes import promote_dtype

from neonav_jax.models.layers import using_reference_ops

__all__ = [
    "BN_EPS",
    "BN_MOMENTUM",
    "Dtype",
    "GroupedConv",
    "avg_pool_ceil",
    "avg_pool_torch",
    "batch_norm",
    "conv",
    "global_avg_pool",
    "make_divisible",
    "max_pool_torch",
]

Dtype = Any

BN_EPS = 1e-5  # torch.nn.BatchNorm2d default
BN_MOMENTUM = 0.9  # Flax convention: new = m * old + (1 - m) * batch; torch momentum 0.1

# torch/timm ResNet init: kaiming_normal_(mode="fan_out", nonlinearity="relu")
_conv_init = nn.initializers.variance_scaling(2.0, "fan_out", "normal")


def conv(
    features: int,
    kernel: int,
    stride: int = 1,
    *,
    padding: int | None = None,
    groups: int = 1,
    bias: bool = False,
    dtype: Dtype = jnp.float32,
    name: str | None = None,
) -> nn.Module:
    """A square conv with torch's symmetric padding (default ``kernel // 2``), float32 params.

    Kernel layout: Flax ``[kh, kw, in // groups, out]`` (torch ``[out, in // groups, kh, kw]``).
    ``groups > 1`` gives a `GroupedConv` (same parameters as ``nn.Conv(feature_group_count=
    groups)``, computed as one dense conv per group).
    """
    p = kernel // 2 if padding is None else padding
    if groups > 1:
        return GroupedConv(
            features, kernel, stride, p, groups, use_bias=bias, dtype=dtype, name=name
        )
    return nn.Conv(
        features,
        (kernel, kernel),
        strides=(stride, stride),
        padding=((p, p), (p, p)),
        use_bias=bias,
        dtype=dtype,
        param_dtype=jnp.float32,
        kernel_init=_conv_init,
        name=name,
    )


class GroupedConv(nn.Module):
    """``nn.Conv(features, (k, k), (s, s), ((p, p), (p, p)), feature_group_count=groups)``
    computed as ``groups`` dense convs, one per channel group, concatenated.

    Why: XLA's CPU backend has no fast kernel for grouped convolutions (``feature_group_count
    > 1``); their gradient ran ~8x slower than a dense conv of twice the FLOPs. Dense convs on
    the channel slices are plain JAX (the same on GPU) and give the same numbers.

    The parameters are ``nn.Conv``'s, so checkpoints and timm imports are unchanged:
    ``kernel [k, k, Cin // groups, features]`` (He-normal fan-out init, float32), where input
    group ``g`` (channels ``[g * Cin/groups, (g+1) * Cin/groups)``) feeds output channels
    ``[g * features/groups, (g+1) * features/groups)``; ``bias [features]`` (zeros) if
    ``use_bias``. Input ``[B, H, W, Cin]`` NHWC; ``dtype`` is the compute dtype.
    """

    features: int
    kernel_size: int
    stride: int = 1
    padding: int = 0
    groups: int = 1
    use_bias: bool = False
    dtype: Dtype = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        g, k, cin = self.groups, self.kernel_size, x.shape[-1]
        if cin % g or self.features % g:
            raise ValueError(
                f"GroupedConv: input ({cin}) and output ({self.features}) channels must be "
                f"multiples of groups ({g})"
            )
        kernel = self.param("kernel", _conv_init, (k, k, cin // g, self.features), jnp.float32)
        bias = (
            self.param("bias", nn.initializers.zeros, (self.features,), jnp.float32)
            if self.use_bias
            else None
        )
        x, kernel, bias = promote_dtype(x, kernel, bias, dtype=self.dtype)
        ci, co, p = cin // g, self.features // g, self.padding
        if using_reference_ops():
            y = jax.lax.conv_general_dilated(
                x,
                kernel,
                (self.stride, self.stride),
                ((p, p), (p, p)),
                dimension_numbers=("NHWC", "HWIO", "NHWC"),
                feature_group_count=g,
            )
            return y if bias is None else y + bias
        y = jnp.concatenate(
            [
                jax.lax.conv_general_dilated(
                    x[..., i * ci : (i + 1) * ci],
                    kernel[..., i * co : (i + 1) * co],
                    (self.stride, self.stride),
                    ((p, p), (p, p)),
                    dimension_numbers=("NHWC", "HWIO", "NHWC"),
                )
                for i in range(g)
            ],
            axis=-1,
        )
        return y if bias is None else y + bias


def batch_norm(
    train: bool, *, dtype: Dtype = jnp.float32, zero_init: bool = False, name: str | None = None
) -> nn.BatchNorm:
    """torch-equivalent BatchNorm over the last axis; statistics in the ``batch_stats`` collection.

    ``zero_init`` starts the scale at 0 (timm's ``zero_init_last`` for a block's last BN).
    """
    return nn.BatchNorm(
        use_running_average=not train,
        momentum=BN_MOMENTUM,
        epsilon=BN_EPS,
        dtype=dtype,
        param_dtype=jnp.float32,
        scale_init=nn.initializers.zeros if zero_init else nn.initializers.ones,
        name=name,
    )


def max_pool_torch(x: jax.Array, window: int = 3, stride: int = 2, padding: int = 1) -> jax.Array:
    """``nn.MaxPool2d(window, stride, padding)`` on ``[B, H, W, C]`` (padding acts as -inf).

    On XLA's CPU backend as `_max_pool_slices` (the same values and gradients; XLA's
    ``select_and_scatter`` backward is slow there); elsewhere, or under
    `layers.reference_ops`, ``nn.max_pool``."""
    if jax.default_backend() == "cpu" and not using_reference_ops():
        return _max_pool_slices(x, window, stride, padding)
    p = ((padding, padding), (padding, padding))
    return nn.max_pool(x, (window, window), (stride, stride), padding=p)


def _window_views(xp: jax.Array, window: int, stride: int, out_hw: tuple[int, int]):
    """The ``window**2`` strided views ``[B, Ho, Wo, C]`` of padded ``xp``, row-major taps."""
    ho, wo = out_hw
    return [
        xp[:, i : i + stride * (ho - 1) + 1 : stride, j : j + stride * (wo - 1) + 1 : stride]
        for i in range(window)
        for j in range(window)
    ]


@functools.partial(jax.custom_vjp, nondiff_argnums=(1, 2, 3))
def _max_pool_slices(x: jax.Array, window: int, stride: int, padding: int) -> jax.Array:
    """Max pooling as a maximum over the window's strided views, with the backward pass of
    XLA's ``select_and_scatter`` (each output's gradient goes to the FIRST maximal input of
    its window in row-major order) written as padded adds."""
    return _max_pool_fwd(x, window, stride, padding)[0]


def _max_pool_fwd(x, window, stride, padding):
    b, h, w, c = x.shape
    ho = (h + 2 * padding - window) // stride + 1
    wo = (w + 2 * padding - window) // stride + 1
    pad = ((0, 0), (padding, padding), (padding, padding), (0, 0))
    xp = jnp.pad(x, pad, constant_values=-jnp.inf)
    views = jnp.stack(_window_views(xp, window, stride, (ho, wo)))  # [k*k, B, Ho, Wo, C]
    first = jnp.argmax(views, axis=0).astype(jnp.int8)  # argmax takes the first maximum
    return jnp.max(views, axis=0), (first, x.shape)


def _max_pool_bwd(window, stride, padding, res, g):
    first, (b, h, w, c) = res
    ho, wo = g.shape[1:3]
    hp, wp = h + 2 * padding, w + 2 * padding
    zero = jnp.zeros((), g.dtype)
    dx = jnp.zeros((b, hp, wp, c), g.dtype)
    for t in range(window * window):
        i, j = divmod(t, window)
        part = jnp.where(first == t, g, zero)
        # tap (i, j) of output (r, q) is input (i + stride r, j + stride q) of the padded grid
        cfg = (
            (0, 0, 0),
            (i, hp - i - stride * (ho - 1) - 1, stride - 1),
            (j, wp - j - stride * (wo - 1) - 1, stride - 1),
            (0, 0, 0),
        )
        dx = dx + jax.lax.pad(part, zero, cfg)
    return (dx[:, padding : padding + h, padding : padding + w],)


_max_pool_slices.defvjp(_max_pool_fwd, _max_pool_bwd)


def avg_pool_torch(x: jax.Array, window: int = 3, stride: int = 2, padding: int = 1) -> jax.Array:
    """``nn.AvgPool2d(window, stride, padding)`` (count_include_pad=True, floor mode)."""
    p = ((padding, padding), (padding, padding))
    return nn.avg_pool(x, (window, window), (stride, stride), padding=p, count_include_pad=True)


def _ceil_extra(size: int, window: int, stride: int) -> int:
    """Right padding that turns floor-mode pooling into torch's ceil mode (no left padding)."""
    out = math.ceil((size - window) / stride) + 1
    if (out - 1) * stride >= size:  # torch drops a last window that starts in the padding
        out -= 1
    return max(0, (out - 1) * stride + window - size)


def avg_pool_ceil(x: jax.Array, window: int = 2, stride: int = 2) -> jax.Array:
    """``nn.AvgPool2d(window, stride, ceil_mode=True, count_include_pad=False)`` on NHWC.

    timm's avg-down shortcut; for an odd size the last window averages only the real pixels
    (5 -> 3, where floor mode would give 2).
    """
    ph = _ceil_extra(x.shape[1], window, stride)
    pw = _ceil_extra(x.shape[2], window, stride)
    b, h, w, c = x.shape
    if window == stride and not ph and not pw and not using_reference_ops():
        # non-overlapping windows that tile the input: a reshape and a mean (the same numbers;
        # reduce_window's backward is slow on XLA CPU, a broadcast is not)
        return jnp.mean(x.reshape(b, h // window, window, w // window, window, c), axis=(2, 4))
    return nn.avg_pool(
        x, (window, window), (stride, stride), padding=((0, ph), (0, pw)), count_include_pad=False
    )


def global_avg_pool(x: jax.Array) -> jax.Array:
    """``[B, H, W, C]`` -> ``[B, C]`` float32 mean (accumulated in float32 for bf16 inputs)."""
    return jnp.mean(x.astype(jnp.float32), axis=(1, 2))


def make_divisible(v: float, divisor: int = 8, min_value: int | None = None) -> int:
    """timm's ``make_divisible``: round ``v`` to a multiple of ``divisor``, at least ``min_value``,
    never more than 10% below ``v``."""
    min_value = min_value or divisor
    new_v = max(min_value, int(v + divisor / 2) // divisor * divisor)
    if new_v < 0.9 * v:
        new_v += divisor
    return new_v
