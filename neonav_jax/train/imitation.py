"""Imitation learning on the batched world: expert rollouts feed the update, in one lax.scan.

Each scan step: B envs act (the expert's optimal action, or with probability `dagger_prob` the
learner's own greedy action, DAgger-style; the labels always come from the expert), the world
steps, and the tuple (x, g, previous action, optimal-action labels, action, next observation)
of those B transitions is one minibatch for one optimizer step. Keys are
`fold_in(base_key, step)`, so no key is carried and a resumed run repeats the same draws.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from neonav_jax.env.core import NUM_ACTIONS
from neonav_jax.train.state import TrainState

__all__ = ["Carry", "init_carry", "expert_action", "make_train_chunk", "make_train_step"]


@struct.dataclass
class Carry:
    """Everything a resumed run needs, checkpointed as one pytree.

    Attributes:
      train_state: params, optimizer state, batch stats and the step counter.
      env_state: the B envs' states (leading axis B).
      obs: the B envs' current observations (dict of ``[B, ...]`` arrays).
      labels: ``[B, 7] bool`` optimal actions at `obs`.
      prev_action: ``[B] int32`` the action that led to `obs`, -1 at an episode start.
    """

    train_state: TrainState
    env_state: Any
    obs: Any
    labels: jax.Array
    prev_action: jax.Array


def init_carry(env, env_params, train_state: TrainState, key: jax.Array, num_envs: int) -> Carry:
    obs, env_state = jax.vmap(env.reset, in_axes=(0, None))(
        jax.random.split(key, num_envs), env_params
    )
    labels = jax.vmap(env.optimal_actions)(env_state)
    # obs["goal_rgb"] may be env_state.goal_rgb itself: copy so the carry can be donated.
    obs = jax.tree_util.tree_map(jnp.copy, obs)
    return Carry(
        train_state=train_state,
        env_state=env_state,
        obs=obs,
        labels=labels,
        prev_action=jnp.full((num_envs,), -1, jnp.int32),
    )


def expert_action(key: jax.Array, labels: jax.Array) -> jax.Array:
    """A uniformly random optimal action per env. labels ``[B, 7] bool`` -> ``[B] int32``."""
    logits = jnp.where(labels, 0.0, -jnp.inf)
    # A state with no optimal action (unreachable goal) cannot happen in a compiled bank; fall
    # back to Stop rather than produce NaN.
    logits = jnp.where(
        labels.any(-1, keepdims=True),
        logits,
        jnp.where(jnp.arange(NUM_ACTIONS) == NUM_ACTIONS - 1, 0.0, -jnp.inf),
    )
    return jax.random.categorical(key, logits).astype(jnp.int32)


def make_train_step(loss_fn: Callable) -> Callable:
    """`loss_fn(params, batch_stats, batch, key, weights) -> (loss, (metrics, new_batch_stats))`
    where `weights` (`losses.LossWeights`) are traced, so sweeps vmap over them."""

    def train_step(state: TrainState, batch: dict, key: jax.Array, weights):
        grad_fn = jax.value_and_grad(loss_fn, has_aux=True)
        (loss, (metrics, batch_stats)), grads = grad_fn(
            state.params, state.batch_stats, batch, key, weights
        )
        state = state.apply_gradients(grads=grads, batch_stats=batch_stats)
        metrics = {**metrics, "loss": loss, "grad_norm": _global_norm(grads)}
        return state, metrics

    return train_step


def _global_norm(tree) -> jax.Array:
    return jnp.sqrt(
        sum(jnp.sum(jnp.square(x.astype(jnp.float32))) for x in jax.tree_util.tree_leaves(tree))
    )


def make_train_chunk(
    env,
    env_params,
    loss_fn: Callable,
    act_fn: Callable | None,
    num_steps: int,
    dagger_prob: float = 0.0,
    goal_table: bool = True,
) -> Callable:
    """Builds `chunk(carry, base_key, start_step, weights) -> (carry, metrics)`: `num_steps`
    scan steps. Every argument is an array, so `jax.vmap(chunk)` trains several runs at once
    (seeds via `base_key` and the env states, loss weights via `weights`, learning rates via
    the optimizer state of `optax.inject_hyperparams`).

    Args:
      env: a `NavEnv`; `env_params` its params.
      loss_fn: see `make_train_step`.
      act_fn: `act_fn(params, batch_stats, obs, prev_action) -> logits [B, 7]`, used for DAgger
        mixing only (may be None when `dagger_prob == 0`).
      num_steps: scan length (optimizer steps per call).
      dagger_prob: probability that an env follows the learner instead of the expert.
      goal_table: look new episodes' goal views up in `env.goal_view_table(env_params)`
        (rendered here, once) instead of ray casting them every step: two images per step
        (next observation, new episode's start) instead of three.
    Returns:
      the chunk function (jit it); metrics are stacked over the scan, ``[num_steps]`` each.
    """
    train_step = make_train_step(loss_fn)
    step_env = jax.vmap(env.step, in_axes=(0, 0, 0, None))
    optimal = jax.vmap(env.optimal_actions)
    if goal_table:
        views = env.goal_view_table(env_params)
        observe = jax.vmap(env.observe, in_axes=(0, None))
        reset_state = jax.vmap(env.reset_state, in_axes=(0, None))

        def reset_env(keys, params):
            state = reset_state(keys, params)
            state = state.replace(goal_rgb=views[state.scene, state.target, state.goal])
            return observe(state, params), state
    else:
        reset_env = jax.vmap(env.reset, in_axes=(0, None))

    def one_step(carry: Carry, step: jax.Array, base_key: jax.Array, weights):
        key = jax.random.fold_in(base_key, step)
        k_act, k_mix, k_env, k_reset, k_loss = jax.random.split(key, 5)
        b = carry.prev_action.shape[0]
        action = expert_action(k_act, carry.labels)
        if dagger_prob > 0.0:
            ts = carry.train_state
            logits = act_fn(ts.params, ts.batch_stats, carry.obs, carry.prev_action)
            learner = jnp.argmax(logits, -1).astype(jnp.int32)
            follow = jax.random.bernoulli(k_mix, dagger_prob, (b,))
            action = jnp.where(follow, learner, action)
        next_obs, env_state, _, terminated, truncated, info = step_env(
            jax.random.split(k_env, b), carry.env_state, action, env_params
        )
        batch = {
            "obs": carry.obs["rgb"],
            "goal": carry.obs["goal_rgb"],
            "prev_action": carry.prev_action,
            "action": action,
            "labels": carry.labels,
            "next_obs": next_obs["rgb"],
        }
        train_state, metrics = train_step(carry.train_state, batch, k_loss, weights)
        # Auto-reset by select: finished envs start a new episode.
        done = jnp.logical_or(terminated, truncated)
        reset_obs, reset_state = reset_env(jax.random.split(k_reset, b), env_params)
        pick = lambda r, s: jnp.where(done.reshape(done.shape + (1,) * (r.ndim - 1)), r, s)
        env_state = jax.tree_util.tree_map(pick, reset_state, env_state)
        obs = jax.tree_util.tree_map(pick, reset_obs, next_obs)
        labels = jnp.where(done[:, None], optimal(env_state), info["optimal_actions"])
        prev_action = jnp.where(done, -1, action)
        metrics = {
            **metrics,
            "episodes_done": done.sum(),
            "success": jnp.sum(jnp.logical_and(done, info["success"])),
            "dagger_follow": jnp.mean(action != expert_action(k_act, carry.labels)),
        }
        return Carry(train_state, env_state, obs, labels, prev_action), metrics

    def chunk(carry: Carry, base_key: jax.Array, start_step: jax.Array, weights):
        steps = start_step + jnp.arange(num_steps)
        return jax.lax.scan(lambda c, s: one_step(c, s, base_key, weights), carry, steps)

    return chunk
