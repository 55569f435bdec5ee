"""NeoNav / PlainNav: shapes, widths, the one backbone call, inference, a train step per variant."""

import functools

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from fast_jit import jit
from flax.training import train_state

from neonav_jax import losses
from neonav_jax.models import (
    VARIANTS,
    NeoNav,
    build_model,
    build_variant,
    dummy_batch,
    init_variables,
)
from neonav_jax.models.backbones import get_backbone
from neonav_jax.models.neonav import normalize_images

SMALL = dict(latent_dim=8, hidden_dim=16, classifier_dims=(16, 16, 8))
SMALL_DECONV = (16, 8, 8, 8, 8)
TINY_BACKBONE = dict(width=4, stage_sizes=(1, 1, 1, 1))


def fast_init(model, size=32):
    """Jitted init with an "rbg" key (threefry-based inits compile slowly on CPU)."""
    return jit(lambda k: init_variables(model, k, image_size=size))(jax.random.key(0, impl="rbg"))


class StandIn(nn.Module):
    """A tiny conv net with BatchNorm that follows the backbone contract."""

    features: int = 16

    @nn.compact
    def __call__(self, x, train=False):
        x = nn.Conv(4, (3, 3), strides=(4, 4))(x)
        x = nn.relu(nn.BatchNorm(use_running_average=not train)(x))
        return nn.Dense(self.features)(jnp.mean(x, (1, 2))), x


def _batch(key, b=3, s=32):
    batch = dummy_batch(b, s)
    ks = jax.random.split(key, 4)
    for k, name in zip(ks[:3], ("obs", "goal", "next_obs"), strict=True):
        batch[name] = jax.random.randint(k, batch[name].shape, 0, 256).astype(jnp.uint8)
    batch["labels"] = jax.random.bernoulli(ks[3], 0.4, batch["labels"].shape).at[:, 6].set(True)
    batch["action"] = jnp.arange(b, dtype=jnp.int32) % 7
    batch["prev_action"] = jnp.arange(b, dtype=jnp.int32) % 8 - 1
    return batch


def _apply(model, variables, batch, key, **kw):
    return model.apply(
        variables,
        batch["obs"],
        batch["goal"],
        batch["prev_action"],
        batch["action"],
        batch["next_obs"],
        rngs={"latent": key},
        **kw,
    )


@pytest.mark.parametrize("generator, size", [("pixel", 32), ("pixel", 64), ("feature", 32)])
def test_output_shapes(key, generator, size):
    model = NeoNav(StandIn(), generator=generator, deconv_channels=SMALL_DECONV, **SMALL)
    k1, k2, k3 = jax.random.split(key, 3)
    variables = init_variables(model, k1, image_size=size)
    out = jit(functools.partial(_apply, model))(variables, _batch(k2, s=size), k3)
    x_shape = (3, size, size, 3) if generator == "pixel" else (3, 16)
    assert out["x_hat"].shape == out["target"].shape == x_shape
    assert out["logits"].shape == (3, 7)
    for name in ("q_mean", "q_sigma", "p_mean", "p_sigma", "z"):
        assert out[name].shape == (3, 8) and out[name].dtype == jnp.float32
    assert float(jnp.min(out["q_sigma"])) > 0 and float(jnp.min(out["p_sigma"])) > 0


def test_pixel_generator_needs_multiple_of_32(key):
    model = NeoNav(StandIn(), generator="pixel", deconv_channels=SMALL_DECONV, **SMALL)
    with pytest.raises(ValueError, match="multiple of 32"):
        init_variables(model, key, image_size=48)


def test_feature_mode_one_backbone_call_and_stop_gradient(key):
    """x, g and next_obs are split back correctly; the target carries no gradient."""
    model = NeoNav(StandIn(), generator="feature", **SMALL)
    k1, k2, k3 = jax.random.split(key, 3)
    variables = init_variables(model, k1, image_size=32)
    batch = _batch(k2)
    out = jit(functools.partial(_apply, model))(variables, batch, k3)
    bb_vars = {c: v["backbone"] for c, v in variables.items()}
    for name, field in (("next_obs", "target"), ("obs", "features")):
        ref, _ = StandIn().apply(bb_vars, normalize_images(batch[name]), train=False)
        np.testing.assert_allclose(np.asarray(out[field]), np.asarray(ref), rtol=1e-5, atol=1e-6)

    def total(params, field):
        o = _apply(model, {**variables, "params": params}, batch, k3)
        return jnp.sum(o[field])

    grad = jit(jax.grad(total), static_argnums=1)
    g_target, g_feat = grad(variables["params"], "target"), grad(variables["params"], "features")
    assert max(float(jnp.max(jnp.abs(g))) for g in jax.tree.leaves(g_target)) == 0.0
    assert max(float(jnp.max(jnp.abs(g))) for g in jax.tree.leaves(g_feat)) > 0.0


def test_act_is_the_posterior_mean_path(key):
    model = NeoNav(StandIn(), generator="pixel", deconv_channels=SMALL_DECONV, **SMALL)
    k1, k2, k3 = jax.random.split(key, 3)
    variables = init_variables(model, k1, image_size=32)
    batch = _batch(k2)
    act = lambda **kw: model.apply(
        variables, batch["obs"], batch["goal"], batch["prev_action"], method=NeoNav.act, **kw
    )
    logits = act()
    assert logits.shape == (3, 7)
    ref = _apply(model, variables, batch, k3, sample=False)["logits"]
    np.testing.assert_allclose(np.asarray(logits), np.asarray(ref), rtol=1e-5, atol=1e-6)
    sampled = act(sample=True, rngs={"latent": k3})
    assert not np.allclose(np.asarray(sampled), np.asarray(logits))
    # the previous action changes the decision input (-1 = none is a zero one-hot)
    other = model.apply(
        variables, batch["obs"], batch["goal"], batch["prev_action"] + 1, method=NeoNav.act
    )
    assert not np.allclose(np.asarray(other), np.asarray(logits))


def test_full_size_widths():
    """REFERENCE widths at full size (shapes only, via eval_shape: nothing is computed)."""
    model = build_model("neonav", backbone="resnet50", generator="pixel")
    shapes = jax.eval_shape(lambda k: init_variables(model, k, image_size=64), jax.random.key(0))
    p = jax.tree.map(lambda a: a.shape, shapes["params"])
    assert p["q_embed"]["kernel"] == (2048, 1024)
    assert p["q_head"]["fuse"]["kernel"] == (2048, 1024)
    assert p["q_head"]["mean"]["kernel"] == p["q_head"]["sigma"]["kernel"] == (1024, 400)
    assert p["p_obs"]["kernel"] == (2048, 1024) and p["p_action"]["kernel"] == (7, 1024)
    assert p["p_head"]["fuse"]["kernel"] == (2048, 1024)
    assert p["gen"]["mlp_0"]["kernel"] == (400, 1024)
    assert p["gen"]["mlp_1"]["kernel"] == (1024, 2048)
    assert sum(k.startswith("deconv_") for k in p["gen"]) == 5
    assert p["gen"]["deconv_4"]["kernel"][-1] == 3
    c = p["classifier"]
    assert c["prev_action"]["kernel"] == (7, 1024)
    assert [c[f"mlp_{i}"]["kernel"] for i in range(3)] == [
        (2048 + 2048 + 1024, 2048),
        (2048, 1024),
        (1024, 512),
    ]
    assert c["logits"]["kernel"] == (512, 7)
    feat = build_model("neonav", backbone="resnet50", generator="feature")
    shapes = jax.eval_shape(lambda k: init_variables(feat, k, image_size=64), jax.random.key(0))
    assert shapes["params"]["gen"]["mlp_1"]["kernel"].shape == (1024, 2048)


class TrainState(train_state.TrainState):
    batch_stats: dict


def _unique_heads():
    """Variants with the same (model, divergence) train the same heads and loss; their
    backbones differ only by name (each backbone's own train step: test_backbones.py)."""
    seen = {}
    for name, v in VARIANTS.items():
        seen.setdefault((v.model, v.divergence), []).append(name)
    return list(seen.values())


def test_every_variant_builds_its_named_backbone():
    """No compile: each variant's model holds the backbone it names, at the given kwargs."""
    for name, v in VARIANTS.items():
        model, _ = build_variant(name, backbone_kwargs=TINY_BACKBONE, **SMALL)
        want = get_backbone(v.backbone, **TINY_BACKBONE)
        assert repr(model.backbone) == repr(want), name  # every field (blocks, widths, stem)


def _one_train_step(key, name, backbone=None, generator="feature"):
    """One jitted SGD step of variant `name` (a tiny named backbone, or `backbone`): the loss
    is finite and has the variant's terms, every classifier weight and some backbone weights
    move, the BatchNorm statistics move, all gradients are finite."""
    model, loss_kwargs = build_variant(
        name,
        backbone=backbone,
        backbone_kwargs=None if backbone is not None else TINY_BACKBONE,
        generator=generator,
        deconv_channels=SMALL_DECONV,
        **SMALL,
    )
    k2, k3 = jax.random.split(key)
    variables = fast_init(model)
    assert variables.get("batch_stats"), "the backbones have BatchNorm"
    state = TrainState.create(
        apply_fn=model.apply,
        params=variables["params"],
        tx=optax.sgd(1e-2, momentum=0.9),
        batch_stats=variables["batch_stats"],
    )
    loss_fn = losses.make_loss_fn(model, num_samples=4, **loss_kwargs)
    weights = losses.LossWeights.create()

    @jit
    def train_step(state, batch, key):
        grad_fn = jax.value_and_grad(loss_fn, has_aux=True)
        (loss, aux), grads = grad_fn(state.params, batch, key, weights, state.batch_stats)
        return state.apply_gradients(grads=grads, batch_stats=aux.batch_stats), aux.metrics

    new, metrics = train_step(state, _batch(k2), k3)
    assert np.isfinite(float(metrics["loss"])) and int(new.step) == 1
    expected = {"none": set(), "kl": {"kl", "recon"}, "sinkhorn": {"sinkhorn", "recon"}}
    assert expected[VARIANTS[name].divergence] <= set(metrics)
    changed = lambda a, b: bool(np.any(np.asarray(a) != np.asarray(b)))
    moved = jax.tree.map(changed, state.params, new.params)
    assert all(jax.tree.leaves(moved["classifier"])) and any(jax.tree.leaves(moved["backbone"]))
    assert any(jax.tree.leaves(jax.tree.map(changed, state.batch_stats, new.batch_stats)))
    for leaf in jax.tree.leaves(new.params):
        assert np.all(np.isfinite(np.asarray(leaf)))


@pytest.mark.parametrize("names", _unique_heads(), ids=lambda n: "+".join(n))
def test_one_train_step_per_variant(key, names):
    """Every (model, divergence) pair's heads and loss train, on the stand-in backbone (NeoNav
    with KL also with the pixel generator, the paper's own)."""
    _one_train_step(key, names[0], backbone=StandIn())
    if names[0] == "neonav":
        _one_train_step(key, names[0], backbone=StandIn(), generator="pixel")


def test_one_train_step_of_the_improved_model_on_its_real_backbone(key):
    """The improved model (CSP-ResNeSt + Sinkhorn) through a tiny real backbone: the backbone
    contract (features, feature map, BatchNorm in train mode) holds inside the model."""
    _one_train_step(key, "improved")


def test_bf16_backbone_gives_float32_outputs(key):
    model = build_model(
        "neonav",
        backbone=get_backbone("resnet50", dtype=jnp.bfloat16, **TINY_BACKBONE),
        generator="feature",
        **SMALL,
    )
    k1, k2, k3 = jax.random.split(key, 3)
    variables = fast_init(model)
    out = jit(lambda v, b: _apply(model, v, b, k3))(variables, _batch(k2))
    for name in ("logits", "x_hat", "target", "q_mean", "p_sigma"):
        assert out[name].dtype == jnp.float32 and bool(jnp.all(jnp.isfinite(out[name])))


def test_classifier_first_layer_is_the_dense_layer_over_the_concatenation():
    """`ConcatDense` (a product per input, the previous action's 8 embeddings gathered) is
    `nn.Dense` over ``[*inputs, embed(prev_action)]``: the same params and outputs."""
    from neonav_jax.models.neonav import ActionClassifier

    clf = ActionClassifier((32, 16), embed_dim=24)
    inputs = [jax.random.normal(jax.random.key(i), (40, w)) for i, w in enumerate((8, 12))]
    prev = jnp.arange(40, dtype=jnp.int32) % 9 - 1  # every action, "none" (-1) and one past
    p = clf.init(jax.random.key(0), inputs, prev)["params"]
    dense = lambda x, name: x @ p[name]["kernel"] + p[name]["bias"]
    emb = jax.nn.relu(dense(jax.nn.one_hot(prev, 7), "prev_action"))  # one_hot(7) is zeros
    h = jax.nn.relu(dense(jnp.concatenate([*inputs, emb], -1), "mlp_0"))
    want = dense(jax.nn.relu(dense(h, "mlp_1")), "logits")
    assert p["mlp_0"]["kernel"].shape == (8 + 12 + 24, 32)  # nn.Dense's layout: checkpoints load
    np.testing.assert_allclose(clf.apply({"params": p}, inputs, prev), want, atol=1e-5, rtol=1e-5)
    # each part reaches the output: changing the previous action changes the logits
    moved = clf.apply({"params": p}, inputs, (prev + 1) % 7)
    assert float(jnp.max(jnp.abs(moved - want))) > 1e-3
