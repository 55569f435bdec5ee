"""Baseline networks: output and carry shapes, episode-start resets, TD-A3C's scene heads,
HAUSR's V = psi . w, and one backbone call over observation and target views."""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from neonav_jax.models.baselines import BASELINES, ACInputs, build_baseline, head_index

T, B, S = 3, 2, 16


class TinyConv(nn.Module):
    """Backbone stand-in with the interface's call and a BatchNorm; counts its calls."""

    width: int = 6

    @property
    def num_features(self) -> int:
        return self.width

    @nn.compact
    def __call__(self, x, train=False):
        assert x.dtype == jnp.float32 and x.shape[1:] == (S, S, 3)
        self.sow("intermediates", "calls", x.shape[0])  # one entry per call (when mutable)
        x = nn.Conv(self.width, (3, 3), (2, 2))(x)
        x = nn.relu(nn.BatchNorm(use_running_average=not train)(x))
        return x.mean((1, 2)), x


def make_inputs(key, t=T, b=B, reset=None, head=None):
    k1, k2, k3 = jax.random.split(key, 3)
    rgb = jax.random.randint(k1, (t, b, S, S, 3), 0, 256).astype(jnp.uint8)
    goal = jax.random.randint(k2, (t, b, S, S, 3), 0, 256).astype(jnp.uint8)
    prev = jax.random.randint(k3, (t, b), -1, 7).astype(jnp.int32)
    reset = jnp.zeros((t, b), bool) if reset is None else reset
    head = jnp.zeros((t, b), jnp.int32) if head is None else head
    return ACInputs(rgb, goal, prev, reset, head)


#: The networks over a backbone (all but the peer command's pixel MLP).
WITH_BACKBONE = sorted(v for v in BASELINES if v != "pixel_mlp")


def build(variant, **kw):
    base = dict(hidden_dim=12)
    if variant == "pixel_mlp":
        return build_baseline(variant, **(base | kw))
    if variant != "td_a3c":
        base["lstm_dim"] = 10
    if variant == "hausr":
        base["sf_dim"] = 9
    return build_baseline(variant, backbone=TinyConv(), **(base | kw))


@pytest.mark.parametrize("variant", sorted(BASELINES))
def test_output_and_carry_shapes(key, variant):
    model = build(variant)
    inputs = make_inputs(key)
    carry = model.initialize_carry(B)
    variables = model.init(key, carry, inputs)
    assert ("batch_stats" in variables) == (variant != "pixel_mlp")
    new_carry, out = model.apply(variables, carry, inputs)
    assert out.logits.shape == (T, B, 7) and out.logits.dtype == jnp.float32
    assert out.value.shape == (T, B) and out.value.dtype == jnp.float32
    assert jax.tree_util.tree_structure(new_carry) == jax.tree_util.tree_structure(carry)
    for a, c in zip(
        jax.tree_util.tree_leaves(new_carry), jax.tree_util.tree_leaves(carry), strict=True
    ):
        assert a.shape == c.shape
    if variant not in ("td_a3c", "pixel_mlp"):
        assert jax.tree_util.tree_leaves(carry)[0].shape == (B, 10)
    assert np.isfinite(np.asarray(out.logits)).all() and np.isfinite(np.asarray(out.value)).all()


@pytest.mark.parametrize("variant", WITH_BACKBONE)
def test_one_backbone_call_for_both_views(key, variant):
    model = build(variant)
    inputs = make_inputs(key)
    carry = model.initialize_carry(B)
    variables = model.init(key, carry, inputs)
    _, state = model.apply(variables, carry, inputs, mutable=["intermediates"])
    calls = jax.tree_util.tree_leaves(state["intermediates"])
    assert [int(c) for c in calls] == [2 * T * B]  # one call over [x; g] of all T * B


@pytest.mark.parametrize("variant", ["gla3c", "lstm_nav", "hausr"])
def test_recurrent_state_matters_and_resets_at_episode_start(key, variant):
    model = build(variant)
    k_in, k_c = jax.random.split(key)
    inputs = make_inputs(k_in, t=1)
    zero = model.initialize_carry(B)
    variables = model.init(key, zero, inputs)
    other = jax.tree_util.tree_map(lambda c: jax.random.normal(k_c, c.shape), zero)
    _, fresh = model.apply(variables, zero, inputs)
    _, carried = model.apply(variables, other, inputs)
    assert not np.allclose(fresh.logits, carried.logits)
    _, reset = model.apply(variables, other, inputs._replace(reset=jnp.ones((1, B), bool)))
    np.testing.assert_allclose(reset.logits, fresh.logits, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(reset.value, fresh.value, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("variant", sorted(BASELINES))
def test_a_sequence_equals_steps_one_at_a_time(key, variant):
    model = build(variant)
    reset = jnp.array([[True, False], [False, True], [False, False]])
    inputs = make_inputs(key, reset=reset)
    carry = model.initialize_carry(B)
    variables = model.init(key, carry, inputs)
    _, whole = model.apply(variables, carry, inputs)
    c, steps = carry, []
    for t in range(T):
        c, out = model.apply(
            variables, c, jax.tree_util.tree_map(lambda x, t=t: x[t : t + 1], inputs)
        )
        steps.append(out.logits[0])
    np.testing.assert_allclose(whole.logits, jnp.stack(steps), rtol=1e-5, atol=1e-5)


def test_pixel_mlp_sees_where_a_pixel_is_and_both_views(key):
    """A global-pooling CNN cannot tell a scene from its mirror image; the peer's MLP can, and
    it reads the goal view as well as the observation."""
    model = build("pixel_mlp")
    inputs = make_inputs(key, t=1)
    carry = model.initialize_carry(B)
    variables = model.init(key, carry, inputs)
    _, out = model.apply(variables, carry, inputs)
    _, mirrored = model.apply(variables, carry, inputs._replace(rgb=inputs.rgb[:, :, :, ::-1]))
    _, other_goal = model.apply(variables, carry, inputs._replace(goal=inputs.goal[:, ::-1]))
    assert not np.allclose(out.logits, mirrored.logits, atol=1e-6)
    assert not np.allclose(out.value, other_goal.value, atol=1e-6)


def test_td_a3c_heads_are_scene_specific(key):
    model = build("td_a3c", num_heads=3)
    inputs = make_inputs(key, t=1, b=1)
    carry = model.initialize_carry(1)
    variables = model.init(key, carry, inputs)
    outs = [
        model.apply(variables, carry, inputs._replace(head=jnp.full((1, 1), h)))[1]
        for h in range(3)
    ]
    for a in range(3):
        for b in range(a + 1, 3):
            assert not np.allclose(outs[a].value, outs[b].value)
    # head 1 alone equals a one-head network holding head 1's weights
    one = build("td_a3c", num_heads=1)
    p = dict(variables["params"])
    for name in (
        "scene_kernel",
        "scene_bias",
        "scene_policy_kernel",
        "scene_policy_bias",
        "scene_value_kernel",
        "scene_value_bias",
    ):
        p[name] = p[name][1:2]
    single = one.apply({**variables, "params": p}, carry, inputs)[1]
    np.testing.assert_allclose(single.logits, outs[1].logits, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(head_index(jnp.arange(6), 4), [0, 1, 2, 3, 0, 1])


def test_hausr_value_is_psi_dot_w(key):
    model = build("hausr")
    inputs = make_inputs(key)
    carry = model.initialize_carry(B)
    variables = model.init(key, carry, inputs)
    _, out = model.apply(variables, carry, inputs)
    psi, w = out.extras["psi"], out.extras["w"]
    assert psi.shape == (T, B, 9) and w.shape == (T, B, 9)
    np.testing.assert_allclose(out.value, jnp.sum(psi * w, -1), rtol=1e-6, atol=1e-6)
    # w depends on the target only: a different current view keeps it
    _, out2 = model.apply(variables, carry, inputs._replace(rgb=255 - inputs.rgb))
    np.testing.assert_allclose(out2.extras["w"], w, rtol=1e-6, atol=1e-6)


def test_unknown_variant_is_refused():
    with pytest.raises(ValueError, match="unknown baseline 'a3c'"):
        build_baseline("a3c", backbone=TinyConv())


def test_td_a3c_stacks_the_last_frames_and_restarts_at_an_episode_start(key):
    from neonav_jax.models.baselines import _stack_frames

    t, b, d, h = 5, 2, 3, 4
    feats = jax.random.normal(key, (t, b, d))
    hist0 = jax.random.normal(jax.random.fold_in(key, 1), (b, h - 1, d))
    reset = jnp.array([[False, True], [False, False], [True, False], [False, False], [False, True]])
    hist, stacked = _stack_frames(hist0, feats, reset)
    # Reference: per env, a list of frames; a reset forgets everything before its frame.
    f, r, h0 = np.asarray(feats), np.asarray(reset), np.asarray(hist0)
    for j in range(b):
        frames = list(h0[j])
        for i in range(t):
            if r[i, j]:
                frames = [f[i, j]] * (h - 1)
            frames = frames + [f[i, j]]
            np.testing.assert_allclose(stacked[i, j], np.concatenate(frames[-h:]), rtol=1e-6)
        np.testing.assert_allclose(hist[j], np.stack(frames[-(h - 1) :]), rtol=1e-6)
    # The network: the frames before a reset do not matter, the frames within an episode do.
    model = build("td_a3c")
    inputs = make_inputs(key, t=1)
    carry = model.initialize_carry(B)
    assert carry.shape == (B, model.history - 1, TinyConv().width)
    variables = model.init(key, carry, inputs)
    other = jax.random.normal(key, carry.shape)
    start = inputs._replace(reset=jnp.ones((1, B), bool))
    a = model.apply(variables, carry, start)[1].logits
    np.testing.assert_allclose(model.apply(variables, other, start)[1].logits, a, atol=1e-6)
    assert not np.allclose(model.apply(variables, other, inputs)[1].logits, a)


def test_td_a3c_siamese_layer_is_a_dense_layer_over_the_repeated_target(key):
    from neonav_jax.models.baselines import Siamese

    h, d, f = 4, 5, 7
    k1, k2, k3 = jax.random.split(key, 3)
    stacked = jax.random.normal(k1, (3, 2, h * d))
    goal = jax.random.normal(k2, (3, 2, d))
    layer = Siamese(f, h)
    params = layer.init(k3, stacked, goal)
    dense = nn.Dense(f)
    ref_params = dense.init(k3, stacked)  # the same names, shapes and initial values
    same = jax.tree_util.tree_map(np.array_equal, params, ref_params)
    assert all(jax.tree_util.tree_leaves(same))
    params = jax.tree_util.tree_map(lambda p: p + 0.3, params)  # a nonzero bias too
    x, g = layer.apply(params, stacked, goal)
    np.testing.assert_allclose(x, dense.apply(params, stacked), rtol=1e-5, atol=1e-5)
    repeated = dense.apply(params, jnp.tile(goal, (1, 1, h)))
    np.testing.assert_allclose(g, repeated, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="history x goal width"):
        layer.apply(params, stacked, goal[..., :-1])


def test_hausr_normalize_phi_gives_unit_state_features(key):
    inputs = make_inputs(key)
    norms = {}
    for flag in (False, True):
        model = build("hausr", normalize_phi=flag)
        carry = model.initialize_carry(B)
        variables = model.init(key, carry, inputs)
        out = model.apply(variables, carry, inputs)[1]
        norms[flag] = np.linalg.norm(np.asarray(out.extras["phi"]), axis=-1)
        np.testing.assert_allclose(out.value, jnp.sum(out.extras["psi"] * out.extras["w"], -1))
    np.testing.assert_allclose(norms[True], 1.0, rtol=1e-5)
    assert not np.allclose(norms[False], 1.0, rtol=1e-2)  # the option is what normalises
