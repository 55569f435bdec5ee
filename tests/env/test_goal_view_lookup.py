"""The imitation chunk's goal-view lookup (`goal_table=True`) trains on the same batches as
rendering each new episode's goal view (`goal_table=False`)."""

import jax
import jax.numpy as jnp
import numpy as np
import optax

from neonav_jax.env import EnvConfig, NavEnv
from neonav_jax.train import imitation
from neonav_jax.train.state import TrainState


def _recording_loss(params, batch_stats, batch, key, weights):
    """Zero loss; the batch's images summed per env as metrics, so runs can be compared."""
    metrics = {
        "goal": batch["goal"].astype(jnp.int32).sum((1, 2, 3)),
        "obs": batch["obs"].astype(jnp.int32).sum((1, 2, 3)),
        "next_obs": batch["next_obs"].astype(jnp.int32).sum((1, 2, 3)),
        "action": batch["action"],
    }
    return params["w"] * 0.0, (metrics, batch_stats)


def test_chunk_with_goal_table_matches_rendered_goal_views(toy_bank, key):
    env = NavEnv(toy_bank, EnvConfig(image_size=8))
    params = env.default_params.replace(max_steps=4)  # several episodes end inside the chunk
    state = TrainState.create(
        apply_fn=None, params={"w": jnp.zeros(())}, batch_stats={}, tx=optax.sgd(0.0)
    )
    k_env, k_run = jax.random.split(key)
    out = {}
    for table in (False, True):
        carry = imitation.init_carry(env, params, state, k_env, 8)
        chunk = imitation.make_train_chunk(env, params, _recording_loss, None, 10, goal_table=table)
        out[table] = jax.jit(chunk)(carry, k_run, jnp.int32(0), None)
    (c0, m0), (c1, m1) = out[False], out[True]
    assert int(m0["episodes_done"].sum()) >= 8  # new episodes' goal views were needed
    for name in ("goal", "obs", "next_obs", "action", "episodes_done"):
        np.testing.assert_array_equal(np.asarray(m0[name]), np.asarray(m1[name]), err_msg=name)
    np.testing.assert_array_equal(np.asarray(c0.obs["goal_rgb"]), np.asarray(c1.obs["goal_rgb"]))
    np.testing.assert_array_equal(np.asarray(c0.env_state.pos), np.asarray(c1.env_state.pos))
