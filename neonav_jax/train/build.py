"""From a config to the learner every imitation run is made of, beside its world.

    train_env, test_env, env_params = build_world(config)     # tables.world, re-exported
    model, loss_fn, act_fn, weights = build_learner(config)
    state = create_train_state(model, config, key)

Shared by the imitation algorithm, sweeps, workdir evaluation and the benchmarks. The world
builders live in `tables/world.py` (below the trainers) and are re-exported here.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from neonav_jax import losses
from neonav_jax.models import build_variant, init_variables
from neonav_jax.options import expect
from neonav_jax.tables.features import FEATURE_KEYS
from neonav_jax.tables.world import (
    build_bank,
    build_env,
    build_feature_env,
    build_world,
    encoder_backbone,
    feature_dim,
    frozen_features,
    with_view_table,
)
from neonav_jax.train.state import TrainState, make_optimizer

__all__ = [
    "build_bank",
    "build_env",
    "build_world",
    "build_feature_env",
    "encoder_backbone",
    "frozen_features",
    "feature_dim",
    "with_view_table",
    "build_learner",
    "create_train_state",
    "curriculum_of",
    "curriculum_params",
]


# ----------------------------------------------------------------------------- learner
def build_learner(opts):
    """Model, pure `loss_fn` and `act_fn` closures, and the config's loss weights.

    `loss_fn(params, batch_stats, batch, key, weights) -> (J, (metrics, new_batch_stats))`;
    `act_fn(params, batch_stats, obs, prev_action) -> logits [B, 7]` (greedy inference path)
    reads ``obs["rgb"], obs["goal_rgb"]``, or on the frozen-feature path (`frozen_features`:
    the variant's heads without a backbone) ``obs["feat"], obs["goal_feat"]``.
    """
    opts = expect(opts, "build_learner")
    model_kwargs = dict(opts.model.kwargs)
    backbone_kwargs = dict(opts.model.backbone_kwargs)
    if opts.precision == "bfloat16":
        model_kwargs["dtype"] = jnp.bfloat16
        backbone_kwargs["dtype"] = jnp.bfloat16
    frozen = frozen_features(opts)
    if frozen:
        model_kwargs["feature_dropout"] = float(opts.features.dropout)
    model, loss_kwargs = build_variant(
        opts.model.variant, backbone_kwargs=backbone_kwargs, features=frozen, **model_kwargs
    )
    x_key, g_key = FEATURE_KEYS if frozen else ("rgb", "goal_rgb")
    objective = losses.make_loss_fn(model, **loss_kwargs, **dict(opts.loss.kwargs))
    weights = losses.LossWeights.create(**dict(opts.loss.weights))

    def loss_fn(params, batch_stats, batch, key, weights):
        total, aux = objective(params, batch, key, weights, batch_stats)
        return total, (aux.metrics, aux.batch_stats)

    def act_fn(params, batch_stats, obs, prev_action):
        variables = {"params": params}
        if batch_stats:
            variables["batch_stats"] = batch_stats
        return model.apply(variables, obs[x_key], obs[g_key], prev_action, method="act")

    return model, loss_fn, act_fn, weights


def create_train_state(model, opts, key) -> TrainState:
    opts = expect(opts, "create_train_state")
    tx = make_optimizer(opts.optimizer)

    @jax.jit  # one program for init and the optimizer state, not hundreds of eager ones
    def create(key):
        variables = init_variables(
            model, key, image_size=opts.env.image_size, feature_dim=feature_dim(opts)
        )
        return TrainState.create(
            apply_fn=model.apply,
            params=variables["params"],
            batch_stats=variables.get("batch_stats", {}),
            tx=tx,
        )

    return create(key)


def curriculum_of(opts) -> tuple[int, int, int] | None:
    """``config.curriculum`` as `imitation.make_one_step` takes it (None when off)."""
    cur = opts.curriculum
    if not cur.start:
        return None
    return int(cur.start), int(cur.final), int(cur.steps)


def curriculum_params(env_params, curriculum: tuple[int, int, int] | None, step: jax.Array):
    """`env_params` for the resets of training step `step`: with ``curriculum = (start,
    final, steps)`` the start-distance bound grows linearly from `start` at step 0 to `final`
    at step `steps`, after which `env_params`' own ``max_start_distance`` applies."""
    if curriculum is None:
        return env_params
    start, final, steps = curriculum
    frac = jnp.minimum(jnp.asarray(step, jnp.float32) / max(steps, 1), 1.0)
    bound = jnp.round(start + (final - start) * frac).astype(jnp.int32)
    bound = jnp.where(step >= steps, env_params.max_start_distance, bound)
    return env_params.replace(max_start_distance=bound)
