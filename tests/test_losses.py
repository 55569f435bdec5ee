"""Loss terms against independent references: NumPy KL, POT Sinkhorn, closed-form Gaussian W2."""

import functools

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import ot
import pytest

from neonav_jax import losses
from neonav_jax.models import build_variant, dummy_batch, init_variables

# XLA's CPU compile dominates; LLVM -O0 roughly halves it (as tests/models/test_backbones.py).
jit = functools.partial(
    jax.jit,
    compiler_options={
        "xla_backend_optimization_level": 0,
        "xla_llvm_disable_expensive_passes": True,
    },
)


# The Sinkhorn solver called outside `jit` compiles each of its operations on its own (526
# programs and 13 s in a cold suite, docs/measurements.md): the tests call it jitted, epsilon
# traced.
sinkhorn_divergence = jit(losses.sinkhorn_divergence)


# -- KL ---------------------------------------------------------------------------------------
def _np_kl(mq, sq, mp, sp):
    return np.sum(np.log(sp / sq) + (sq**2 + (mq - mp) ** 2) / (2 * sp**2) - 0.5, axis=-1)


def test_gaussian_kl_matches_numpy(rng):
    b, d = 6, 33
    mq, mp = rng.normal(size=(2, b, d))
    sq, sp = rng.uniform(0.1, 2.0, size=(2, b, d))
    got = losses.gaussian_kl(*(jnp.asarray(a, jnp.float32) for a in (mq, sq, mp, sp)))
    np.testing.assert_allclose(np.asarray(got), _np_kl(mq, sq, mp, sp), rtol=1e-5)
    same = losses.gaussian_kl(jnp.asarray(mq), jnp.asarray(sq), jnp.asarray(mq), jnp.asarray(sq))
    np.testing.assert_allclose(np.asarray(same), 0.0, atol=1e-5)


# -- Sinkhorn ---------------------------------------------------------------------------------
def _pot(x, y, eps):
    res = ot.solve_sample(
        np.float64(x), np.float64(y), reg=eps, debias=True, max_iter=2000, tol=1e-9
    )
    return res.value


@pytest.mark.parametrize(
    "k, m, d, eps, shift",
    [
        (16, 16, 400, 10.0, 0.3),
        (16, 16, 400, 100.0, 0.1),
        (8, 12, 5, 1.0, 0.5),
        (16, 16, 3, 0.5, 1.0),
    ],
)
def test_sinkhorn_matches_pot(rng, k, m, d, eps, shift):
    x = rng.normal(size=(k, d)).astype(np.float32)
    y = (1.3 * rng.normal(size=(m, d)) + shift).astype(np.float32)
    got = float(sinkhorn_divergence(jnp.asarray(x), jnp.asarray(y), eps))
    ref = _pot(x, y, eps)
    assert ref > 0
    assert abs(got - ref) <= 1e-4 * abs(ref), (got, ref)


def test_sinkhorn_identical_clouds_is_zero(rng):
    x = jnp.asarray(rng.normal(size=(16, 400)), jnp.float32)
    mean_cost = float(jnp.mean(jnp.sum((x[:, None] - x[None]) ** 2, -1)))
    val = float(sinkhorn_divergence(x, x, 10.0))
    assert abs(val) <= 1e-5 * mean_cost, (val, mean_cost)
    # and a distinct cloud is far from zero on the same scale (the check can fail)
    y = x + 0.5
    assert float(sinkhorn_divergence(x, y, 10.0)) > 1e-2 * mean_cost


def test_sinkhorn_gradients_match_finite_differences(rng):
    x0 = rng.normal(size=(6, 4))
    y0 = 1.2 * rng.normal(size=(7, 4)) + 0.4
    v = rng.normal(size=x0.shape)
    with jax.enable_x64(True):
        f = lambda x: losses.sinkhorn_divergence(
            x, jnp.asarray(y0), 0.5, threshold=1e-10, max_iterations=20000
        )
        x = jnp.asarray(x0)
        g = np.asarray(jax.jit(jax.grad(f))(x))
        f = jax.jit(f)  # one program for both sides, not the solver's ops one by one
        h = 1e-5
        fd = (float(f(x + h * v)) - float(f(x - h * v))) / (2 * h)
    assert np.all(np.isfinite(g))
    np.testing.assert_allclose(np.sum(g * v), fd, rtol=1e-4)


def test_danskin_gradients_equal_implicit_differentiation(rng):
    """The default gradient (Danskin: potentials held fixed) against ott-jax's implicit
    differentiation at the loss's own tolerance, on clouds of the latent's scale."""
    x = jnp.asarray(rng.normal(size=(8, 16)))
    y = jnp.asarray(0.7 * rng.normal(size=(8, 16)) + 0.3)
    grad = lambda d: jax.jit(
        jax.grad(lambda a: losses.sinkhorn_divergence(a, y, 10.0, use_danskin=d))
    )
    g_danskin, g_implicit = np.asarray(grad(True)(x)), np.asarray(grad(False)(x))
    assert np.abs(g_implicit).max() > 1e-2  # a gradient worth comparing
    np.testing.assert_allclose(
        g_danskin, g_implicit, rtol=1e-2, atol=1e-3 * np.abs(g_implicit).max()
    )


def test_latent_sinkhorn_grads_finite_and_gaussian_w2(key):
    # Debiased Sinkhorn -> W2^2 as eps -> 0 and K grows; for diagonal Gaussians
    # W2^2 = |mu1 - mu2|^2 + sum (s1 - s2)^2 (squared Euclidean cost, no 1/2).
    mq = jnp.array([[3.0, 0.0]])
    mp = jnp.zeros((1, 2))
    sq = jnp.array([[1.0, 0.5]])
    sp = jnp.array([[0.5, 1.0]])
    w2 = float(jnp.sum((mq - mp) ** 2) + jnp.sum((sq - sp) ** 2))
    fn = lambda *a: losses.latent_sinkhorn(key, *a, 0.1, num_samples=128)[0]
    val, grads = jit(jax.value_and_grad(fn, argnums=(0, 1, 2, 3)))(mq, sq, mp, sp)
    assert abs(float(val) - w2) <= 0.1 * w2, (float(val), w2)
    assert all(np.all(np.isfinite(np.asarray(g))) for g in grads)
    # pulling q's mean towards p lowers the divergence: d/d mq[0] > 0
    assert float(grads[0][0, 0]) > 0
    # common noise: identical q and p give exactly 0
    common = lambda m, s: losses.latent_sinkhorn(
        key, m, s, m, s, 0.05, num_samples=16, common_noise=True
    )
    same = jit(common)(mq, sq)
    assert abs(float(same[0])) < 1e-5


# -- cross-entropy ----------------------------------------------------------------------------
def test_action_cross_entropy_modes(rng):
    logits = rng.normal(size=(5, 7)).astype(np.float32)
    labels = np.zeros((5, 7), bool)
    labels[0, 2] = True
    labels[1, [0, 3]] = True
    labels[2, [1, 4, 6]] = True
    labels[3, :] = True  # row 4 stays empty
    logp = logits - np.log(np.sum(np.exp(logits), -1, keepdims=True))
    p = np.exp(logp)
    soft_ref = np.array(
        [-np.mean(logp[i, labels[i]]) if labels[i].any() else 0.0 for i in range(5)]
    )
    set_ref = np.array(
        [-np.log(np.sum(p[i, labels[i]])) if labels[i].any() else 0.0 for i in range(5)]
    )
    soft = losses.action_cross_entropy(jnp.asarray(logits), jnp.asarray(labels), "soft")
    sset = losses.action_cross_entropy(jnp.asarray(logits), jnp.asarray(labels), "set")
    np.testing.assert_allclose(np.asarray(soft), soft_ref, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(sset), set_ref, rtol=1e-5, atol=1e-6)
    assert np.all(
        np.isfinite(
            np.asarray(
                jax.grad(
                    lambda z: jnp.sum(losses.action_cross_entropy(z, jnp.asarray(labels), "set"))
                )(jnp.asarray(logits))
            )
        )
    )
    acc = losses.action_accuracy(jnp.asarray(logits), jnp.asarray(labels))
    np.testing.assert_array_equal(np.asarray(acc), labels[np.arange(5), logits.argmax(-1)])


# -- the totals, vmapped over weights -----------------------------------------------------------
class _TinyBackbone(nn.Module):
    @nn.compact
    def __call__(self, x, train=False):
        x = nn.Conv(4, (3, 3), strides=(4, 4))(x)
        x = nn.relu(nn.BatchNorm(use_running_average=not train)(x))
        return nn.Dense(16)(jnp.mean(x, (1, 2))), x


def _batch(key, b=3, s=32):
    batch = dummy_batch(b, s)
    ks = jax.random.split(key, 3)
    for k, name in zip(ks, ("obs", "goal", "next_obs"), strict=True):
        batch[name] = jax.random.randint(k, batch[name].shape, 0, 256).astype(jnp.uint8)
    batch["labels"] = batch["labels"].at[:, 1].set(True).at[0, 3].set(True)
    batch["action"] = jnp.array([1, 3, 5])
    return batch


@pytest.mark.parametrize("variant", ["neonav_sinkhorn", "neonav"])
def test_loss_vmaps_over_weights(key, variant):
    model, loss_kwargs = build_variant(
        variant,
        backbone=_TinyBackbone(),
        generator="feature",
        latent_dim=8,
        hidden_dim=16,
        classifier_dims=(16, 16, 8),
    )
    k_init, k_batch, k_loss = jax.random.split(key, 3)
    variables = init_variables(model, k_init, image_size=32)
    loss_fn = losses.make_loss_fn(model, num_samples=4, **loss_kwargs)
    batch = _batch(k_batch)
    weights = losses.LossWeights.create(
        alpha=[0.01, 1.0, 0.5],
        beta=[1e-4, 1.0, 2.0],
        gamma=[1.0, 0.0, 0.3],
        epsilon=[1.0, 0.1, 5.0],
    )
    call = lambda w: loss_fn(variables["params"], batch, k_loss, w, variables["batch_stats"])
    vals, aux = jit(jax.vmap(call))(weights)
    assert vals.shape == (3,)
    div = "sinkhorn" if variant == "neonav_sinkhorn" else "kl"
    m = aux.metrics
    np.testing.assert_allclose(
        np.asarray(vals),
        np.asarray(weights.alpha * m["recon"] + weights.beta * m[div] + weights.gamma * m["ce"]),
        rtol=1e-5,
    )
    single_fn = jit(call)
    for i in range(3):
        single, _ = single_fn(jax.tree.map(lambda a, i=i: a[i], weights))
        np.testing.assert_allclose(float(single), float(vals[i]), rtol=1e-5)
    if div == "sinkhorn":  # epsilon matters for Sinkhorn
        assert len(set(np.round(np.asarray(m["sinkhorn"]), 6))) == 3
    else:  # and is ignored by KL
        np.testing.assert_allclose(np.asarray(m["kl"]), float(m["kl"][0]), rtol=1e-6)


def test_reconstruction_mask_averages_over_valid_examples_only(key):
    b, s = 4, 8
    x_hat = jax.random.normal(key, (b, s, s, 3))
    target = jnp.zeros((b, s, s, 3))
    outputs = {
        "logits": jnp.zeros((b, 7)),
        "x_hat": x_hat,
        "target": target,
        "q_mean": jnp.zeros((b, 2)),
        "q_sigma": jnp.ones((b, 2)),
        "p_mean": jnp.zeros((b, 2)),
        "p_sigma": jnp.ones((b, 2)),
    }
    labels = jnp.ones((b, 7), bool)
    w = losses.LossWeights.create()
    mask = jnp.array([True, False, True, False])
    _, m = losses.objective(outputs, labels, key, w, recon_mask=mask)
    per = np.mean(np.square(np.asarray(x_hat)).reshape(b, -1), -1)
    np.testing.assert_allclose(float(m["recon"]), per[[0, 2]].mean(), rtol=1e-6)
    _, m_all = losses.objective(outputs, labels, key, w)
    np.testing.assert_allclose(float(m_all["recon"]), per.mean(), rtol=1e-6)


# -- the estimators and masks at their fixed points (397fe98) -----------------------------
def _latent_s(key, mq, sq, mp, sp, k=8, eps=10.0, **kw):
    """The batch mean of the estimate, with the library's defaults unless `kw` says."""
    return jnp.mean(losses.latent_sinkhorn(key, mq, sq, mp, sp, eps, num_samples=k, **kw))


def test_latent_sinkhorn_is_a_divergence_between_q_and_p(key):
    """At q = p the default estimate is 0 in value and in its gradient with respect to a
    shared sigma, on the scale of a mismatched pair; independent clouds (the old default) give
    a large value there that grows with sigma, which descent lowers by shrinking both sigmas."""
    b, d = 32, 64
    mean = jax.random.normal(key, (b, d))
    ones = jnp.ones((b, d))
    k_s = jax.random.fold_in(key, 1)
    f = jax.jit(lambda s: _latent_s(k_s, mean, s * ones, mean, s * ones))
    val, grad = jax.value_and_grad(f)(0.5)
    far = float(jit(_latent_s)(k_s, mean + 1.0, 0.2 * ones, mean, ones))
    assert far > 1.0, far
    assert abs(float(val)) <= 1e-4 * far, (float(val), far)
    assert abs(float(grad)) <= 1e-4 * far, (float(grad), far)


def test_independent_clouds_are_biased_at_q_equals_p(key):
    """What the old default measured: two independent 8-point clouds of the same N(0, 1) in
    64-D are far apart, and a narrower q scores lower than q = p."""
    b, d = 32, 64
    zeros, ones = jnp.zeros((b, d)), jnp.ones((b, d))
    f = jit(lambda sq: _latent_s(key, zeros, sq, zeros, ones, common_noise=False))
    same, narrow = float(f(ones)), float(f(0.2 * ones))
    assert same > 10.0 and narrow < same, (same, narrow)


def test_latent_sinkhorn_falls_as_q_moves_towards_p(key):
    """Along a path q_t from a mismatched q_0 to p (mean and sigma interpolated), the default
    estimate decreases strictly and ends at 0; a pure mean shift is |mu_q - mu_p|^2."""
    b, d = 8, 64
    k_m, k_s = jax.random.split(key)
    mp = jax.random.normal(k_m, (b, d))
    sp = jnp.full((b, d), 0.7)
    mq0, sq0 = mp + 1.5, jnp.full((b, d), 0.1)
    f = jax.jit(lambda t: _latent_s(k_s, (1 - t) * mq0 + t * mp, (1 - t) * sq0 + t * sp, mp, sp))
    vals = np.array([float(f(t)) for t in np.linspace(0.0, 1.0, 6)])
    assert np.all(np.diff(vals) < 0), vals
    assert abs(vals[-1]) <= 1e-5 * vals[0], vals
    shift = float(jit(_latent_s)(k_s, mp + 0.3, sp, mp, sp))
    np.testing.assert_allclose(shift, d * 0.3**2, rtol=1e-3)


def _gaussian_outputs(key, b=4, s=8, latent=3):
    ks = jax.random.split(key, 5)
    return {
        "logits": jax.random.normal(ks[0], (b, 7)),
        "x_hat": jax.random.normal(ks[1], (b, s, s, 3)),
        "target": jnp.zeros((b, s, s, 3)),
        "q_mean": jax.random.normal(ks[2], (b, latent)),
        "q_sigma": jnp.ones((b, latent)),
        "p_mean": jax.random.normal(ks[3], (b, latent)),
        "p_sigma": jnp.full((b, latent), 0.5),
    }


@pytest.mark.parametrize("divergence", ["kl", "sinkhorn"])
def test_off_path_transition_adds_nothing_to_the_generative_terms(key, divergence):
    """A transition whose taken action is not optimal (the learner drove, DAgger) changes
    neither the reconstruction nor the divergence, whatever its next view and latents, while
    its cross-entropy counts as before; on-path examples count in all three."""
    b = 4
    out = _gaussian_outputs(key, b)
    labels = jnp.zeros((b, 7), bool).at[:, 3].set(True).at[1, 0].set(True)
    action = jnp.array([3, 0, 3, 5])  # example 3 took a non-optimal move
    gen = losses.generative_mask_of(labels, action)
    np.testing.assert_array_equal(np.asarray(gen), [True, True, True, False])
    w = losses.LossWeights.create(epsilon=1.0)
    obj = jit(  # one program for the five calls, not each op eagerly
        lambda o: losses.objective(
            o, labels, key, w, divergence=divergence, num_samples=4, generative_mask=gen
        )[1]
    )
    m = obj(out)
    # the masked terms are means over the on-path examples only
    recon_b = np.asarray(losses.reconstruction(out["x_hat"], out["target"]))
    np.testing.assert_allclose(float(m["recon"]), recon_b[:3].mean(), rtol=1e-6)
    # perturb example 3's generative inputs: its terms do not move
    bent = dict(out)
    bent["x_hat"] = out["x_hat"].at[3].add(5.0)
    bent["p_mean"] = out["p_mean"].at[3].add(3.0)
    mb = obj(bent)
    for term in ("recon", divergence, "ce"):
        np.testing.assert_allclose(float(mb[term]), float(m[term]), rtol=1e-6, err_msg=term)
    # the same perturbation of an on-path example moves both generative terms
    bent0 = dict(out, x_hat=out["x_hat"].at[0].add(5.0), p_mean=out["p_mean"].at[0].add(3.0))
    m0 = obj(bent0)
    assert float(m0["recon"]) > float(m["recon"]) and float(m0[divergence]) > float(m[divergence])
    # the cross-entropy is the unmasked mean over all four
    ce_b = np.asarray(losses.action_cross_entropy(out["logits"], labels))
    np.testing.assert_allclose(float(m["ce"]), ce_b.mean(), rtol=1e-6)
    # and with no mask, example 3 counts in the generative terms too
    m_all = jit(
        lambda o: losses.objective(o, labels, key, w, divergence=divergence, num_samples=4)
    )(out)[1]
    np.testing.assert_allclose(float(m_all["recon"]), recon_b.mean(), rtol=1e-6)


def test_loss_fn_masks_by_the_taken_action(key):
    """`make_loss_fn` derives the mask from ``batch["labels"]`` and ``batch["action"]``: a
    batch whose only off-path example gets another next view gives the same loss."""
    model, loss_kwargs = build_variant(
        "neonav",
        backbone=_TinyBackbone(),
        generator="pixel",
        latent_dim=8,
        hidden_dim=16,
        classifier_dims=(16, 16, 8),
        deconv_channels=(8, 8, 8, 8, 8),
    )
    k_init, k_batch, k_loss = jax.random.split(key, 3)
    variables = init_variables(model, k_init, image_size=32)
    loss_fn = losses.make_loss_fn(model, **loss_kwargs)
    batch = _batch(k_batch)  # labels: row 0 {1, 3}, rows 1-2 {1}; actions 1, 3, 5
    call = jit(
        lambda bt: (
            loss_fn(
                variables["params"],
                bt,
                k_loss,
                losses.LossWeights.create(),
                variables["batch_stats"],
                train=False,
            )[1].metrics
        )
    )
    m = call(batch)
    other = dict(batch, next_obs=batch["next_obs"].at[1:].set(0))  # rows 1 and 2 took 3, 5
    m_other = call(other)
    np.testing.assert_allclose(float(m_other["recon"]), float(m["recon"]), rtol=1e-6)
    m_first = call(dict(batch, next_obs=batch["next_obs"].at[0].set(0)))
    assert abs(float(m_first["recon"]) - float(m["recon"])) > 1e-3
