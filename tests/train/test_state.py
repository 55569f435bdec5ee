"""The optimizer's learning-rate schedule acts on the applied update (since 397fe98): scaling the
gradients before Adam, as the code once did, is mostly normalised away."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from neonav_jax.options import Optimizer
from neonav_jax.train.state import make_optimizer, per_leaf_optimizer

LR = 1e-3


def _cfg(name="adam", warmup=0, decay=0, clip=0.0) -> Optimizer:
    return Optimizer(
        name=name,
        learning_rate=LR,
        momentum=0.9,
        weight_decay=0.0,
        grad_clip=clip,
        warmup_steps=warmup,
        decay_steps=decay,
    )


def _updates(tx, grads):
    """The updates ``[T, P]`` that `tx` applies to the gradient stream ``grads [T, P]``."""

    def step(opt_state, g):
        u, opt_state = tx.update(g, opt_state, jnp.zeros_like(g))
        return opt_state, u

    return jax.lax.scan(step, tx.init(jnp.zeros(grads.shape[1])), grads)[1]


def _intended(t, warmup=0, decay=0):
    """The schedule as docs and configs state it, written out: linear warm-up whose first
    update is lr / W, times a cosine from 1 to 0.05 at step D."""
    m = min((t + 1) / warmup, 1.0) if warmup else 1.0
    if decay:
        m *= 0.05 + 0.95 * 0.5 * (1 + np.cos(np.pi * min(t, decay) / decay))
    return m


def _grads(steps, dim=16):
    rng = np.random.default_rng(0)
    # a drifting mean so Adam's moments move over the run
    g = rng.normal(size=(steps, dim)) + np.linspace(1.0, -1.0, steps)[:, None]
    return jnp.asarray(g, jnp.float32)


@pytest.mark.parametrize(
    "warmup, decay, checks",
    [
        (0, 3000, (0, 1500, 2500, 2999)),  # default.py's decay
        (1000, 0, (0, 1, 499, 999, 1500)),  # warm-up: the first update is lr / 1000
        (200, 3000, (0, 100, 1500, 2999)),
    ],
)
def test_applied_update_follows_the_schedule(warmup, decay, checks):
    steps = max(checks) + 1
    grads = _grads(steps)
    sched = np.asarray(_updates(make_optimizer(_cfg(warmup=warmup, decay=decay)), grads))
    flat = np.asarray(_updates(make_optimizer(_cfg()), grads))
    for t in checks:
        ratio = np.linalg.norm(sched[t]) / np.linalg.norm(flat[t])
        want = _intended(t, warmup, decay)
        assert abs(ratio / want - 1) < 0.02, (t, ratio, want)


@pytest.mark.parametrize("name", ["adam", "sgd"])
def test_schedule_equals_optax_scheduled_learning_rate(name):
    """The same updates as optax's own optimizer built with the schedule as learning rate."""
    cfg = _cfg(name=name, warmup=10, decay=50, clip=1.0)
    lr = lambda t: (
        LR * jnp.minimum((t + 1.0) / 10, 1.0) * optax.cosine_decay_schedule(1.0, 50, 0.05)(t)
    )
    inner = optax.adam(lr) if name == "adam" else optax.sgd(lr, momentum=0.9)
    ref = optax.chain(optax.clip_by_global_norm(1.0), inner)
    grads = _grads(60)
    np.testing.assert_allclose(
        np.asarray(_updates(make_optimizer(cfg), grads)),
        np.asarray(_updates(ref, grads)),
        rtol=1e-5,
        atol=1e-10,
    )


def test_no_schedule_is_the_plain_optimizer():
    grads = _grads(5)
    np.testing.assert_allclose(
        np.asarray(_updates(make_optimizer(_cfg()), grads)),
        np.asarray(_updates(optax.adam(LR), grads)),
        rtol=1e-4,  # inject_hyperparams' float32 hyperparameters round differently
    )


def _by_hand(name, cfg, params, grads, warmup, decay):
    """The updates of `cfg`'s optimizer written out in float64 NumPy, step by step: the
    gradients clipped to a global norm of ``grad_clip`` over all leaves, then SGD with
    momentum (after weight decay added to the gradient), Adam, or AdamW (its decay added to
    Adam's direction), times the learning rate and the schedule `_intended`."""
    b1, b2, eps, lr, wd = 0.9, 0.999, 1e-8, cfg.learning_rate, cfg.weight_decay
    p = [np.asarray(x, np.float64) for x in jax.tree.leaves(params)]
    m = [np.zeros_like(x) for x in p]  # SGD's trace, Adam's first moment
    v = [np.zeros_like(x) for x in p]
    out = []
    for t, g in enumerate(grads):
        g = [np.asarray(x, np.float64) for x in jax.tree.leaves(g)]
        norm = np.sqrt(sum((x**2).sum() for x in g))
        g = [x * min(1.0, cfg.grad_clip / norm) for x in g]
        if name == "sgd":
            g = [x + wd * y for x, y in zip(g, p, strict=True)]
            m = [x + cfg.momentum * y for x, y in zip(g, m, strict=True)]
            u = [-lr * x for x in m]
        else:
            m = [b1 * y + (1 - b1) * x for x, y in zip(g, m, strict=True)]
            v = [b2 * y + (1 - b2) * x**2 for x, y in zip(g, v, strict=True)]
            u = [
                (a / (1 - b1 ** (t + 1))) / (np.sqrt(b / (1 - b2 ** (t + 1))) + eps)
                for a, b in zip(m, v, strict=True)
            ]
            if name == "adamw":
                u = [x + wd * y for x, y in zip(u, p, strict=True)]
            u = [-lr * x for x in u]
        u = [x * _intended(t, warmup, decay) for x in u]
        p = [x + y for x, y in zip(p, u, strict=True)]
        out.append(jax.tree.unflatten(jax.tree.structure(params), u))
    return out


@pytest.mark.parametrize("name, warmup, decay", [("adam", 5, 0), ("sgd", 0, 40), ("adamw", 10, 20)])
def test_the_flat_optimizer_is_the_per_leaf_one_and_the_hand_written_one(name, warmup, decay):
    """`make_optimizer` runs on the parameters raveled into one vector: over a tree of
    leaves of several shapes, with the clip active (gradient norms over 1), weight decay
    and a schedule, its updates are the per-leaf chain's, leaf by leaf, for 30 steps, and
    both are the optimizer written out by hand (`_by_hand`), so that a bug in the clip, the
    optimizer or the schedule, which would show in both chains alike, fails here."""
    cfg = dataclasses.replace(
        _cfg(name=name, warmup=warmup, decay=decay, clip=1.0), weight_decay=0.01
    )
    rng = np.random.default_rng(1)
    params = {
        "conv": jnp.ones((3, 3, 2, 4)),
        "dense": {"kernel": jnp.ones((5, 3)), "b": 0.5 * jnp.ones(3)},
    }
    grads = [
        jax.tree.map(lambda p: jnp.asarray(rng.normal(1.0, 2.0, p.shape), jnp.float32), params)
        for _ in range(30)
    ]
    assert all(optax.tree.norm(g) > 2 for g in grads)  # the clip scales every step

    def run(tx):
        state, p, out = tx.init(params), params, []
        for g in grads:
            u, state = jax.jit(tx.update)(g, state, p)
            p = optax.apply_updates(p, u)
            out.append(u)
        return out

    flat, leaf = run(make_optimizer(cfg)), run(per_leaf_optimizer(cfg))
    hand = _by_hand(name, cfg, params, grads, warmup, decay)
    for t, (a, b, c) in enumerate(zip(flat, leaf, hand, strict=True)):
        jax.tree.map(lambda x, y: np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-9), a, b)
        tol = dict(rtol=1e-5, atol=1e-8, err_msg=f"step {t}")
        jax.tree.map(lambda x, y, tol=tol: np.testing.assert_allclose(x, y, **tol), a, c)
    assert jax.tree.structure(flat[-1]) == jax.tree.structure(params)
    # one vector of moments, not one per leaf
    assert {x.shape for x in jax.tree.leaves(make_optimizer(cfg).init(params)) if x.ndim} == {
        (3 * 3 * 2 * 4 + 5 * 3 + 3,)
    }


def test_a_restored_state_lowers_to_the_program_of_a_fresh_one(tmp_path):
    """Orbax restores committed arrays; a program lowered for them carried a sharding
    annotation that the fresh run's lacked, so every resume compiled its step again and
    missed the persistent cache. The restore now places leaves as its template."""
    from neonav_jax.train.checkpoint import Checkpointer

    fresh = jax.jit(lambda: {"w": jnp.ones((3, 2)), "step": jnp.int32(4)})()
    assert not fresh["w"].committed
    ckpt = Checkpointer(tmp_path / "ckpt")
    ckpt.save(4, {"state": fresh})
    _, items = ckpt.restore({"state": fresh})
    restored = items["state"]
    step = jax.jit(lambda s: {"w": s["w"] * 2, "step": s["step"] + 1})
    assert step.lower(restored).as_text() == step.lower(fresh).as_text()
    np.testing.assert_array_equal(np.asarray(restored["w"]), np.asarray(fresh["w"]))
    ckpt.close()


def test_a_checkpoint_of_another_layout_is_refused_by_name(tmp_path):
    """A whole checkpoint whose train state has another tree (per-leaf optimizer moments
    from before the flat optimizer, or another model) is named as such, not as damaged."""
    from neonav_jax.train.checkpoint import Checkpointer, CheckpointError

    params = {"a": jnp.ones(3), "b": jnp.ones((2, 2))}
    leaf, flat = per_leaf_optimizer(_cfg()), make_optimizer(_cfg())
    ckpt = Checkpointer(tmp_path / "ckpt")
    ckpt.save(5, {"opt_state": leaf.init(params)})
    with pytest.raises(CheckpointError, match=r"ckpt/5 holds a train state of another layout"):
        ckpt.restore({"opt_state": flat.init(params)})
    _, back = ckpt.restore({"opt_state": leaf.init(params)})  # the same layout still loads
    assert jax.tree.structure(back["opt_state"]) == jax.tree.structure(leaf.init(params))
    ckpt.close()
