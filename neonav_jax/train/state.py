"""Train state: params, optimizer state and BatchNorm statistics, and the optimizer itself."""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
import optax
from flax.training import train_state

from neonav_jax.options import Optimizer

__all__ = ["TrainState", "lr_multiplier", "make_optimizer", "per_leaf_optimizer"]


class TrainState(train_state.TrainState):
    """Flax's TrainState plus the backbone's running BatchNorm statistics."""

    batch_stats: Any = None


def lr_multiplier(optimizer: Optimizer):
    """The learning-rate schedule of the `optimizer` group as a multiplier of its learning rate,
    ``step -> float``, or None when constant. Step t (0-based) is the t-th update:

    - warm-up (``warmup_steps = W > 0``): ``min((t + 1) / W, 1)``, so the first update is
      ``lr / W`` (not 0) and update W - 1 the first at the full rate;
    - cosine decay (``decay_steps = D > 0``): from 1 at t = 0 to 0.05 at t = D, then 0.05.

    Both together multiply."""
    warm, decay = optimizer.warmup_steps, optimizer.decay_steps
    if not warm and not decay:
        return None
    cosine = optax.cosine_decay_schedule(1.0, decay, 0.05) if decay else None

    def multiplier(step):
        m = 1.0
        if warm:
            m = jnp.minimum((step + 1.0) / warm, 1.0)
        if cosine is not None:
            m = m * cosine(step)
        return m

    return multiplier


def make_optimizer(optimizer: Optimizer) -> optax.GradientTransformation:
    """`optimizer`: the config's `optimizer` group (name, learning_rate, momentum, weight_decay,
    grad_clip, warmup_steps, decay_steps). NeoNav's public code uses SGD with momentum 0.9.

    `per_leaf_optimizer(optimizer)` run on the parameters raveled into one vector (`optax.flatten`):
    the same elementwise maths (the clip's global norm sums in another order) in a third
    fewer ops for every training step to trace and compile (the tiny config's step: 11,442 ->
    7,938 StableHLO ops, compiled ~20 % faster on CPU). Its state holds the flat moments."""
    return optax.flatten(per_leaf_optimizer(optimizer))


def per_leaf_optimizer(optimizer: Optimizer) -> optax.GradientTransformation:
    """The optimizer of `make_optimizer` on each parameter leaf: clip, SGD / Adam / AdamW
    and the schedule, chained.

    The schedule (`lr_multiplier`) scales the optimizer's *output*, as a scheduled learning
    rate does: scaling the gradients before Adam would be mostly normalised away."""
    # inject_hyperparams keeps the learning rate in the optimizer state, so a sweep can vmap
    # over train states that differ only in it; the schedule stays a separate multiplier.
    if optimizer.name == "sgd":
        opt = optax.inject_hyperparams(optax.sgd)(
            learning_rate=optimizer.learning_rate, momentum=optimizer.momentum or None
        )
    elif optimizer.name == "adam":
        opt = optax.inject_hyperparams(optax.adam)(learning_rate=optimizer.learning_rate)
    else:
        opt = optax.inject_hyperparams(optax.adamw)(
            learning_rate=optimizer.learning_rate, weight_decay=optimizer.weight_decay
        )
    parts = []
    if optimizer.grad_clip:
        parts.append(optax.clip_by_global_norm(optimizer.grad_clip))
    if optimizer.name == "sgd" and optimizer.weight_decay:
        parts.append(optax.add_decayed_weights(optimizer.weight_decay))
    parts.append(opt)
    multiplier = lr_multiplier(optimizer)
    if multiplier is not None:
        parts.append(optax.scale_by_schedule(multiplier))
    return optax.chain(*parts)
