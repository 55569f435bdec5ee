"""Backbones: parameter counts, shapes, f32/bf16 forward and backward, a jitted train step."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from fast_jit import jit

from neonav_jax.models.backbones import get_backbone, num_features

NAMES = ("resnet50", "resnest50", "csp_resnest50")
TINY = dict(width=8, stage_sizes=(1, 1, 1, 1))


def n_params(tree) -> int:
    return sum(int(np.prod(x.shape)) for x in jax.tree.leaves(tree))


def init(module, x):
    """Jitted init with an "rbg" key: XLA compiles threefry-based inits of these many-layer
    models several times more slowly on CPU."""
    return jit(functools.partial(module.init, train=False))(jax.random.key(0, impl="rbg"), x)


def _cast(a: np.ndarray, leaf) -> np.ndarray:
    """`a` in `leaf`'s dtype, cast by numpy (jnp.asarray's cast compiles a program per shape)."""
    return a.astype(leaf.dtype)


def random_variables(module, x, seed=0):
    """Variables of ``module`` without compiling its init: shapes from ``eval_shape``, He-normal
    kernels, unit BN scales and statistics (init itself runs in the train-step tests)."""
    shapes = jax.eval_shape(lambda x: module.init(jax.random.key(0), x, train=False), x)
    rng = np.random.default_rng(seed)

    def fill(path, leaf):
        name = path[-1].key
        if name == "kernel":
            fan_in = int(np.prod(leaf.shape[:-1]))
            return jnp.asarray(_cast(rng.normal(size=leaf.shape) * np.sqrt(2 / fan_in), leaf))
        if name in ("scale", "var"):
            return jnp.asarray(np.ones(leaf.shape, leaf.dtype))
        return jnp.asarray(_cast(rng.normal(size=leaf.shape) * 0.01, leaf))

    return jax.tree_util.tree_map_with_path(fill, shapes)


def abstract_variables(module, size=64):
    x = jax.ShapeDtypeStruct((1, size, size, 3), jnp.float32)
    return jax.eval_shape(lambda x: module.init(jax.random.key(0), x, train=False), x)


@pytest.mark.parametrize(
    "name, cbam, expected",
    [
        # timm 1.0.31, 1000-class head: resnet50, resnest50d; ResNet-50 + official CBAM.
        ("resnet50", False, 25_557_032),
        ("resnest50", False, 27_483_240),
        ("resnet50", True, 28_089_624),
    ],
)
def test_param_count_matches_reference(name, cbam, expected):
    v = abstract_variables(get_backbone(name, num_classes=1000, cbam=cbam))
    assert n_params(v["params"]) == expected


def test_csp_resnest_is_lighter_than_resnest():
    counts = {
        n: n_params(abstract_variables(get_backbone(n, num_classes=1000))["params"])
        for n in ("resnest50", "csp_resnest50")
    }
    assert counts["csp_resnest50"] < counts["resnest50"], counts


@pytest.mark.parametrize("name", NAMES)
def test_full_size_shapes(name):
    module = get_backbone(name)
    assert module.num_features == num_features(name) == 2048
    x = jax.ShapeDtypeStruct((2, 80, 80, 3), jnp.float32)
    v = abstract_variables(module)
    feats, fmap = jax.eval_shape(lambda v, x: module.apply(v, x, train=False), v, x)
    assert feats.shape == (2, 2048) and fmap.shape == (2, 3, 3, 2048)  # 80 -> 40,20,10,5,3
    assert all(p.dtype == jnp.float32 for p in jax.tree.leaves(v))


def test_csp_resnest_full_size_forward(key):
    """The one full-size forward of CSP-ResNeSt-50 (the others run in the timm parity tests)."""
    module = get_backbone("csp_resnest50")
    x = jax.random.uniform(key, (2, 64, 64, 3))
    v = random_variables(module, x)
    feats, fmap = jit(functools.partial(module.apply, train=False))(v, x)
    assert feats.shape == (2, 2048) and fmap.shape == (2, 2, 2, 2048)
    assert np.all(np.isfinite(feats)) and np.allclose(feats, fmap.mean(axis=(1, 2)), atol=1e-5)
    assert float(jnp.abs(feats[0] - feats[1]).max()) > 0  # depends on the input


def test_unknown_backbone_is_named():
    with pytest.raises(ValueError, match="resnet18"):
        get_backbone("resnet18")
    with pytest.raises(TypeError, match="resnet50"):
        get_backbone("resnet50", widht=8)


@pytest.mark.parametrize("name", NAMES)
def test_bf16_cbam_forward_backward(name, key):
    """bf16 compute with CBAM: float32 variables, features and gradients; stats all move.

    (float32 forward and backward run in ``test_jitted_train_step_reduces_loss``.)
    """
    module = get_backbone(name, dtype=jnp.bfloat16, cbam=True, zero_init_last=False, **TINY)
    x = jax.random.uniform(key, (2, 80, 80, 3))
    v = random_variables(module, x)
    assert all(p.dtype == jnp.float32 for p in jax.tree.leaves(v))  # init's params and stats f32
    d = module.num_features
    assert d == 256

    @jit
    def loss_and_grad(params, stats, x):
        def loss_fn(params):
            (feats, fmap), upd = module.apply(
                {"params": params, "batch_stats": stats}, x, train=True, mutable=["batch_stats"]
            )
            return jnp.mean(feats**2) + jnp.mean(fmap), (feats, fmap, upd["batch_stats"])

        return jax.value_and_grad(loss_fn, has_aux=True)(params)

    (loss, (feats, fmap, new_stats)), grads = loss_and_grad(v["params"], v["batch_stats"], x)
    assert feats.shape == (2, d) and fmap.shape == (2, 3, 3, d)
    assert feats.dtype == fmap.dtype == jnp.float32
    assert np.isfinite(float(loss))
    leaves = jax.tree.leaves(grads)
    # numpy, not jnp: one eager XLA program per leaf shape is ~0.05 s each to compile
    assert all(g.dtype == jnp.float32 and np.isfinite(np.asarray(g)).all() for g in leaves)
    assert sum(float(np.abs(np.asarray(g)).sum()) for g in leaves) > 0
    assert all(s.dtype == jnp.float32 for s in jax.tree.leaves(new_stats))
    changed = jax.tree.map(
        lambda a, b: bool(np.any(np.asarray(a) != np.asarray(b))), v["batch_stats"], new_stats
    )
    assert all(jax.tree.leaves(changed)), "every BatchNorm's statistics move in train mode"


def test_bf16_matches_f32(key):
    """bf16 compute with the same float32 variables stays close to float32 compute."""
    x = jax.random.uniform(key, (2, 64, 64, 3))
    f32 = get_backbone("resnest50", **TINY)
    bf16 = get_backbone("resnest50", dtype=jnp.bfloat16, **TINY)
    v = random_variables(f32, x)
    a, _ = jit(functools.partial(f32.apply, train=False))(v, x)
    b, _ = jit(functools.partial(bf16.apply, train=False))(v, x)
    rel = float(jnp.linalg.norm(a - b) / jnp.linalg.norm(a))
    assert 0 < rel < 0.05, rel


@pytest.mark.parametrize("name", NAMES)
def test_jitted_train_step_reduces_loss(name, key):
    """float32, optax SGD on a fixed batch: the loss falls and the batch statistics move."""
    module = get_backbone(name, num_classes=4, **TINY)
    k1, k2 = jax.random.split(key)
    x = jax.random.uniform(k1, (8, 64, 64, 3))
    labels = jax.random.randint(k2, (8,), 0, 4)
    v = init(module, x)
    tx = optax.sgd(0.05, momentum=0.9)
    state = (v["params"], v["batch_stats"], tx.init(v["params"]))

    @jit
    def train_step(state, x, labels):
        params, stats, opt = state

        def loss_fn(params):
            (logits, _), upd = module.apply(
                {"params": params, "batch_stats": stats}, x, train=True, mutable=["batch_stats"]
            )
            loss = optax.softmax_cross_entropy_with_integer_labels(logits, labels).mean()
            return loss, upd["batch_stats"]

        (loss, stats), grads = jax.value_and_grad(loss_fn, has_aux=True)(params)
        finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(g)) for g in jax.tree.leaves(grads)]))
        loss = jnp.where(finite, loss, jnp.nan)
        updates, opt = tx.update(grads, opt, params)
        return (optax.apply_updates(params, updates), stats, opt), loss

    losses = []
    for _ in range(8):
        state, loss = train_step(state, x, labels)
        losses.append(float(loss))
    assert all(np.isfinite(losses))
    assert losses[-1] < 0.7 * losses[0], losses
    moved = jax.tree.map(
        lambda a, b: bool(np.any(np.asarray(a) != np.asarray(b))), v["batch_stats"], state[1]
    )
    assert all(jax.tree.leaves(moved))
