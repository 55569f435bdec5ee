"""Train state: params, optimizer state and BatchNorm statistics, and the optimizer itself."""

from __future__ import annotations

from typing import Any

import optax
from flax.training import train_state

__all__ = ["TrainState", "make_optimizer"]


class TrainState(train_state.TrainState):
    """Flax's TrainState plus the backbone's running BatchNorm statistics."""

    batch_stats: Any = None


def make_optimizer(cfg) -> optax.GradientTransformation:
    """`cfg`: the config's `optimizer` group (name, learning_rate, momentum, weight_decay,
    grad_clip, warmup_steps). NeoNav's public code uses SGD with momentum 0.9."""
    lr = cfg.learning_rate
    if cfg.get("warmup_steps", 0):
        lr = optax.linear_schedule(0.0, cfg.learning_rate, cfg.warmup_steps)
    if cfg.name == "sgd":
        opt = optax.sgd(lr, momentum=cfg.momentum or None)
    elif cfg.name == "adam":
        opt = optax.adam(lr)
    else:
        opt = optax.adamw(lr, weight_decay=cfg.weight_decay)
    parts = []
    if cfg.grad_clip:
        parts.append(optax.clip_by_global_norm(cfg.grad_clip))
    if cfg.name == "sgd" and cfg.weight_decay:
        parts.append(optax.add_decayed_weights(cfg.weight_decay))
    return optax.chain(*parts, opt)
