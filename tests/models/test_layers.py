"""The fast CPU forms equal what they replace: GroupedConv / SplitAttn against grouped
``lax.conv_general_dilated``, SubpixelConvTranspose against ``nn.ConvTranspose``."""

from __future__ import annotations

import functools

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from neonav_jax.models.backbones.common import GroupedConv, batch_norm, conv
from neonav_jax.models.backbones.resnest import SplitAttn, attention_channels
from neonav_jax.models.layers import SubpixelConvTranspose

ATOL = 1e-5
# XLA's CPU compile dominates these tests; LLVM -O0 roughly halves it (as test_backbones does).
jit = functools.partial(
    jax.jit,
    compiler_options={
        "xla_backend_optimization_level": 0,
        "xla_llvm_disable_expensive_passes": True,
    },
)


def assert_trees_close(a, b, atol=ATOL):
    assert jax.tree.structure(a) == jax.tree.structure(b)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        assert x.shape == y.shape and x.dtype == y.dtype
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), atol=atol, rtol=1e-5)


class GroupedSplitAttn(nn.Module):
    """The former SplitAttn: its 3x3 conv a grouped ``nn.Conv`` (``feature_group_count``)."""

    channels: int
    radix: int = 2
    stride: int = 1

    @nn.compact
    def __call__(self, x, train):
        c, r = self.channels, self.radix
        x = nn.Conv(
            c * r,
            (3, 3),
            (self.stride, self.stride),
            ((1, 1), (1, 1)),
            feature_group_count=r,
            use_bias=False,
            kernel_init=nn.initializers.variance_scaling(2.0, "fan_out", "normal"),
            name="conv",
        )(x)
        x = nn.relu(batch_norm(train, name="bn0")(x))
        b, h, w, _ = x.shape
        splits = x.reshape(b, h, w, r, c)
        gap = jnp.mean(jnp.sum(splits, axis=3), axis=(1, 2), keepdims=True)
        a = conv(attention_channels(c, r), 1, bias=True, name="fc1")(gap)
        a = nn.relu(batch_norm(train, name="bn1")(a))
        a = conv(c * r, 1, bias=True, name="fc2")(a).reshape(b, 1, 1, r, c)
        a = jax.nn.softmax(a, axis=3) if r > 1 else jax.nn.sigmoid(a)
        return jnp.sum(splits * a, axis=3)


def _value_and_grads(module, variables, x):
    """Output, and gradients of a random projection w.r.t. params and input (train mode)."""

    def f(params, x):
        y, _ = module.apply({**variables, "params": params}, x, train=True, mutable=["batch_stats"])
        return y

    y = jit(f)(variables["params"], x)
    proj = jax.random.normal(jax.random.key(7), y.shape)
    loss = lambda p, x: jnp.sum(f(p, x) * proj)
    return y, jit(jax.grad(loss, argnums=(0, 1)))(variables["params"], x)


@pytest.mark.parametrize("stride, size", [(1, 8), (2, 8), (2, 7)])
def test_split_attn_equals_grouped_conv(key, stride, size):
    k1, k2 = jax.random.split(key)
    x = jax.random.normal(k1, (2, size, size, 12))
    new, old = SplitAttn(8, 2, stride), GroupedSplitAttn(8, 2, stride)
    variables = jit(lambda k: new.init(k, x, train=False))(k2)
    # Same parameter tree and the same init values as the grouped form.
    assert_trees_close(variables, jit(lambda k: old.init(k, x, train=False))(k2), atol=0)
    assert variables["params"]["conv"]["kernel"].shape == (3, 3, 6, 16)
    # Random, not fresh, kernels and BN scales so that every group and phase matters.
    leaves, tree = jax.tree.flatten(variables["params"])
    ks = jax.random.split(k2, len(leaves))
    variables = {
        **variables,
        "params": jax.tree.unflatten(
            tree, [jax.random.normal(k, v.shape) * 0.3 for k, v in zip(ks, leaves, strict=True)]
        ),
    }
    y_new, g_new = _value_and_grads(new, variables, x)
    y_old, g_old = _value_and_grads(old, variables, x)
    assert y_new.shape == (2, -(-size // stride), -(-size // stride), 8)
    assert_trees_close(y_new, y_old)
    assert_trees_close(g_new, g_old)


@pytest.mark.parametrize("groups, bias", [(2, False), (3, True)])
def test_grouped_conv_equals_feature_group_count(key, groups, bias):
    k1, k2, k3 = jax.random.split(key, 3)
    x = jax.random.normal(k1, (2, 9, 9, 6))
    m = GroupedConv(12, 3, 2, 1, groups, use_bias=bias)
    params = m.init(k2, x)["params"]
    params = jax.tree.map(lambda p: jax.random.normal(k3, p.shape), params)

    def ref(params, x):
        y = jax.lax.conv_general_dilated(
            x,
            params["kernel"],
            (2, 2),
            ((1, 1), (1, 1)),
            dimension_numbers=("NHWC", "HWIO", "NHWC"),
            feature_group_count=groups,
        )
        return y + params["bias"] if bias else y

    new = lambda p, x: m.apply({"params": p}, x)
    proj = jax.random.normal(k3, jax.eval_shape(ref, params, x).shape)

    @jax.jit  # one program, not each op eagerly
    def values_and_grads(params, x):
        vals = [f(params, x) for f in (new, ref)]
        grads = [
            jax.grad(lambda p, x, f=f: jnp.sum(f(p, x) * proj), (0, 1))(params, x)
            for f in (new, ref)
        ]
        return vals, grads

    vals, grads = values_and_grads(params, x)
    assert_trees_close(*vals)
    assert_trees_close(*grads)


@pytest.mark.parametrize("side", [1, 2, 3, 4, 5, 8])
def test_subpixel_equals_conv_transpose(key, side):
    k1, k2, k3 = jax.random.split(key, 3)
    x = jax.random.normal(k1, (2, side, side + 1, 5))  # H and W of different parity
    new = SubpixelConvTranspose(3)
    old = nn.ConvTranspose(3, (4, 4), strides=(2, 2), padding="SAME")
    params = new.init(k2, x)["params"]
    # Same parameter tree and init as nn.ConvTranspose: checkpoints load unchanged.
    assert_trees_close(params, old.init(k2, x)["params"], atol=0)
    assert params["kernel"].shape == (4, 4, 5, 3) and params["bias"].shape == (3,)
    params = jax.tree.map(lambda p: jax.random.normal(k3, p.shape), params)
    proj = jax.random.normal(k3, (2, 2 * side, 2 * side + 2, 3))

    @jax.jit  # one program, not each op eagerly
    def values_and_grads(params, x):
        ys = [m.apply({"params": params}, x) for m in (new, old)]
        loss = lambda p, x, m: jnp.sum(m.apply({"params": p}, x) * proj)
        return ys, [jax.grad(loss, (0, 1))(params, x, m) for m in (new, old)]

    (y_new, y_old), grads = values_and_grads(params, x)
    assert y_new.shape == (2, 2 * side, 2 * side + 2, 3)
    assert_trees_close(y_new, y_old)
    assert_trees_close(*grads)


def test_subpixel_bfloat16(key):
    x = jax.random.normal(key, (1, 4, 4, 8))
    new = SubpixelConvTranspose(4, dtype=jnp.bfloat16)
    old = nn.ConvTranspose(4, (4, 4), strides=(2, 2), padding="SAME", dtype=jnp.bfloat16)
    params = new.init(key, x)["params"]
    y_new, y_old = new.apply({"params": params}, x), old.apply({"params": params}, x)
    assert y_new.dtype == jnp.bfloat16 and params["kernel"].dtype == jnp.float32
    np.testing.assert_allclose(
        np.asarray(y_new, np.float32), np.asarray(y_old, np.float32), atol=0.05, rtol=0.02
    )


def test_reference_ops_give_the_same_numbers_as_the_fast_forms():
    """The benchmark's "before" row (`layers.reference_ops`) computes what the model does."""
    from neonav_jax.models import layers
    from neonav_jax.models.backbones.common import GroupedConv

    x = jax.random.normal(jax.random.PRNGKey(0), (2, 5, 5, 8))
    for mod in (GroupedConv(8, 3, 1, 1, 2), layers.SubpixelConvTranspose(4)):
        v = mod.init(jax.random.PRNGKey(1), x)
        fast = mod.apply(v, x)
        with layers.reference_ops():
            ref = jax.jit(mod.apply)(v, x)
        assert not layers.using_reference_ops()
        np.testing.assert_allclose(np.asarray(fast), np.asarray(ref), atol=1e-5)


# -- the backbone's pooling fast paths (backbones.common) -------------------------------------
@pytest.mark.parametrize("shape", [(3, 16, 16, 5), (2, 9, 7, 3)])
def test_max_pool_slices_equals_xla_max_pool_in_value_and_gradient(shape):
    """Including ties (ReLU zeros, repeated values): each output's gradient goes to the first
    maximal input of its window, as XLA's select_and_scatter does."""
    from neonav_jax.models.backbones import common

    rng = np.random.default_rng(0)
    x = jnp.asarray(np.maximum(rng.integers(-3, 3, shape), 0), jnp.float32)  # many ties
    w = jnp.asarray(rng.normal(size=(shape[0], (shape[1] + 1) // 2, (shape[2] + 1) // 2, shape[3])))
    ref = lambda x: nn.max_pool(x, (3, 3), (2, 2), padding=((1, 1), (1, 1)))
    fast = lambda x: common._max_pool_slices(x, 3, 2, 1)
    np.testing.assert_array_equal(np.asarray(fast(x)), np.asarray(ref(x)))
    g_ref = jax.grad(lambda x: jnp.sum(ref(x) * w))(x)
    g_fast = jax.grad(lambda x: jnp.sum(fast(x) * w))(x)
    np.testing.assert_allclose(np.asarray(g_fast), np.asarray(g_ref), rtol=1e-6, atol=1e-6)
    assert float(jnp.abs(g_ref).sum()) > 0
    # and the public function takes the fast path on CPU
    np.testing.assert_array_equal(np.asarray(common.max_pool_torch(x)), np.asarray(ref(x)))


def test_avg_pool_ceil_reshape_path_equals_reduce_window():
    from neonav_jax.models.backbones import common

    x = jnp.asarray(np.random.default_rng(1).normal(size=(2, 8, 6, 4)), jnp.float32)
    ref = lambda x: nn.avg_pool(x, (2, 2), (2, 2), padding=((0, 0), (0, 0)))
    np.testing.assert_allclose(np.asarray(common.avg_pool_ceil(x)), np.asarray(ref(x)), rtol=1e-6)
    w = jnp.asarray(np.random.default_rng(2).normal(size=(2, 4, 3, 4)), jnp.float32)
    g = lambda f: jax.grad(lambda x: jnp.sum(f(x) * w))(x)
    np.testing.assert_allclose(np.asarray(g(common.avg_pool_ceil)), np.asarray(g(ref)), rtol=1e-6)
