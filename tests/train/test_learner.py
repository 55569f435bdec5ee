"""The trainer's building blocks in-process: mixed precision, banks with procedural rooms."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from neonav_jax.models import dummy_batch
from neonav_jax.train import imitation, trainer
from neonav_jax.train.config import apply_overrides, load_config

TINY = Path(__file__).resolve().parents[2] / "experiments" / "configs" / "tiny.py"


def test_bfloat16_step_keeps_float32_params_and_finite_loss():
    config = apply_overrides(load_config(TINY), ["precision=bfloat16"])
    model, loss_fn, _, weights = trainer.build_learner(config)
    assert model.backbone.dtype == jnp.bfloat16
    state = trainer.create_train_state(model, config, jax.random.PRNGKey(0))
    step = jax.jit(imitation.make_train_step(loss_fn))
    batch = dummy_batch(4, config.env.image_size)
    batch["labels"] = batch["labels"].at[:, 0].set(True)
    new, metrics = step(state, batch, jax.random.PRNGKey(1), weights)
    assert np.isfinite(float(metrics["loss"]))
    leaves = jax.tree_util.tree_leaves(new.params)
    assert all(x.dtype == jnp.float32 for x in leaves)
    changed = any(
        not np.array_equal(a, b)
        for a, b in zip(leaves, jax.tree_util.tree_leaves(state.params), strict=True)
    )
    assert changed


def test_training_bank_adds_procedural_rooms_and_test_bank_does_not():
    config = apply_overrides(load_config(TINY), ["data.procedural_per_type=2"])
    train = trainer.build_bank(config.data, config.data.train_split)
    test = trainer.build_bank(config.data, config.data.test_split)
    n_types = len(config.data.room_types)
    assert train.num_scenes == config.data.max_scenes_per_type * n_types + 2 * n_types
    assert test.num_scenes == config.data.max_scenes_per_type * n_types
    # Every procedural room has a free cell and a valid goal pose.
    proc = slice(train.num_scenes - 2 * n_types, None)
    assert np.asarray(train.free[proc]).any(axis=(1, 2)).all()
    assert np.asarray(train.goal_valid[proc]).any(axis=(1, 2)).all()
