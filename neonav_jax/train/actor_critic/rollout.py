"""Rollout collection for the actor-critic baselines: B auto-resetting envs act with the
model for ``rollout_length`` steps, and every step is kept as a `Transition` for the update
(`rl.make_update`: GAE, the losses and the gradient steps).

The learner's reward: ``failed_stop_penalty`` (default 0) is subtracted when a Stop ends an
episode away from the goal (under the env's reward alone a failed Stop costs one step, so a
policy that rarely finds the goal learns to stop at once), and ``progress_reward`` (default 0)
times the step's fall in geodesic distance to the goal (in actions, so -1, 0 or +1) is added,
a potential-based shaping (Ng et al. 1999, as Habitat's PointNav reward) that leaves the best
policy unchanged up to discounting; then ``reward_clip`` C (default 0: off) clips the sum to
[-C, C], as the A3C family's reference code does (on this world it taught HAUSR to stop at
once: docs/baselines.md). Returns are reported as the env gives them.

Bootstrapping: ``terminated`` (Stop) ends the return (value 0); ``truncated`` (the episode
limit) bootstraps with the value of the pose where the episode was cut, rendered by
`AutoReset(keep_final_obs=True)` as ``info["final_obs"]`` and evaluated with the carry the agent
had there. Timeouts are not terminations.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from neonav_jax.env import core
from neonav_jax.models.baselines import ACInputs, head_index
from neonav_jax.tables.features import FEATURE_KEYS
from neonav_jax.train.actor_critic import Transition
from neonav_jax.train.state import TrainState

__all__ = [
    "RLCarry",
    "init_carry",
    "make_rollout",
    "num_heads_of",
    "obs_to_inputs",
    "uses_successor_features",
    "variables_of",
]


@struct.dataclass
class RLCarry:
    """Everything a resumed run needs, checkpointed as one pytree.

    Attributes:
      train_state: params, optimizer state, batch stats and the update counter.
      env_state: the B envs' states.
      obs: the B envs' current observations (dict of ``[B, ...]``).
      prev_action: ``[B] int32`` action that led to `obs`, -1 at an episode start.
      reset: ``[B] bool`` `obs` is an episode's first (the recurrent state is zeroed there).
      rnn: the model's recurrent state for the B envs (``model.initialize_carry(B)``).
    """

    train_state: TrainState
    env_state: Any
    obs: Any
    prev_action: jax.Array
    reset: jax.Array
    rnn: Any


def obs_to_inputs(obs: dict, prev_action: jax.Array, reset: jax.Array, num_heads: int) -> ACInputs:
    """One step of B envs as model inputs with T = 1 (``[1, B, ...]``): the views
    (``obs["rgb"], obs["goal_rgb"]``) or, from a feature env, their features
    (``obs["feat"], obs["goal_feat"]``)."""
    b = prev_action.shape[0]
    room = obs.get("room_type")
    head = jnp.zeros((b,), jnp.int32) if room is None else head_index(room, num_heads)
    x_key, g_key = FEATURE_KEYS if FEATURE_KEYS[0] in obs else ("rgb", "goal_rgb")
    return ACInputs(
        rgb=obs[x_key][None],
        goal=obs[g_key][None],
        prev_action=prev_action.astype(jnp.int32)[None],
        reset=reset[None],
        head=head[None],
    )


def num_heads_of(model) -> int:
    """The model's policy heads (TD-A3C: one per room type; the others 1)."""
    return int(getattr(model, "num_heads", 1))


def variables_of(state: TrainState, params=None) -> dict:
    """The variables `model.apply` takes: `params` (default the state's) and batch stats."""
    v = {"params": state.params if params is None else params}
    if state.batch_stats:
        v["batch_stats"] = state.batch_stats
    return v


def init_carry(
    env, env_params, model, train_state: TrainState, key: jax.Array, num_envs: int
) -> RLCarry:
    """The carry of `num_envs` envs reset with `key`, at their episodes' first step.

    Jitted, as eager resets dispatch a few hundred tiny programs; its outputs are distinct
    buffers (obs["goal_rgb"] equals env_state.goal_rgb), so the carry can be donated."""
    reset = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))
    obs, env_state = reset(jax.random.split(key, num_envs), env_params)
    return RLCarry(
        train_state=train_state,
        env_state=env_state,
        obs=obs,
        prev_action=jnp.full((num_envs,), -1, jnp.int32),
        reset=jnp.ones((num_envs,), bool),
        rnn=model.initialize_carry(num_envs),
    )


def uses_successor_features(rl_opts) -> bool:
    """Whether the rollout keeps the successor-feature terms (HAUSR: ``sf_coef`` or
    ``reward_coef`` above 0)."""
    sf_coef = float(rl_opts.sf_coef)
    reward_coef = float(rl_opts.reward_coef)
    return sf_coef > 0.0 or reward_coef > 0.0


def make_rollout(rl_opts, env, model) -> Callable:
    """Builds ``rollout(carry, key, env_params) -> (carry, traj)``: ``rollout_length`` steps of
    the carry's B envs, actions drawn from the model's policy, as a `lax.scan`.

    Args:
      rl_opts: the config's ``rl`` group (rollout_length, failed_stop_penalty, progress_reward,
        reward_clip, sf_coef, reward_coef).
      env: an auto-resetting env (`AutoReset`, with ``keep_final_obs=True`` for truncation
        bootstrapping).
      model: a baseline network (see `neonav_jax.models.baselines`).
    Returns:
      the rollout function (pure). `traj` is a `Transition` of ``[T, B, ...]`` arrays: the
      inputs, actions, their log-probabilities and values, the learner's rewards, the
      bootstrap values of truncated steps and, with successor features, their terms.
    """
    num_heads = num_heads_of(model)
    step_env = jax.vmap(env.step, in_axes=(0, 0, 0, None))
    use_sf = uses_successor_features(rl_opts)
    failed_stop_penalty = float(rl_opts.failed_stop_penalty)
    progress_reward = float(rl_opts.progress_reward)
    reward_clip = float(rl_opts.reward_clip)

    def apply(state, params, rnn, inputs):
        return model.apply(variables_of(state, params), rnn, inputs, train=False)

    def env_step(carry: RLCarry, key: jax.Array, env_params):
        k_act, k_env = jax.random.split(key)
        state = carry.train_state
        b = carry.prev_action.shape[0]
        inputs = obs_to_inputs(carry.obs, carry.prev_action, carry.reset, num_heads)
        rnn, out = apply(state, state.params, carry.rnn, inputs)
        logits, value = out.logits[0], out.value[0]
        psi_now = out.extras["psi"][0] if use_sf else None
        action = jax.random.categorical(k_act, logits).astype(jnp.int32)
        log_prob = jnp.take_along_axis(jax.nn.log_softmax(logits), action[:, None], -1)[:, 0]
        obs, env_state, reward, terminated, truncated, info = step_env(
            jax.random.split(k_env, b), carry.env_state, action, env_params
        )
        failed_stop = (action == core.STOP) & ~info["success"]
        reward = reward - failed_stop_penalty * failed_stop.astype(jnp.float32)
        done = terminated | truncated
        if progress_reward:
            # Where the step landed, before AutoReset's reset (a Stop does not move).
            d_before = jax.vmap(env.geodesic_distance)(carry.env_state).astype(jnp.float32)
            d_after = info["stepped_geodesic_distance"].astype(jnp.float32)
            progress = jnp.clip(d_before - d_after, -1.0, 1.0)
            reward = reward + progress_reward * progress
        if reward_clip:
            reward = jnp.clip(reward, -reward_clip, reward_clip)
        cut = truncated & ~terminated
        if "final_obs" in info:

            def final_value(_):
                fin = obs_to_inputs(info["final_obs"], action, jnp.zeros((b,), bool), num_heads)
                o = apply(state, state.params, rnn, fin)[1]
                return o.value[0], (o.extras["psi"][0] if use_sf else None)

            def no_cut(_):
                return jnp.zeros((b,), jnp.float32), (jnp.zeros_like(psi_now) if use_sf else None)

            bootstrap, psi_boot = jax.lax.cond(jnp.any(cut), final_value, no_cut, None)
            bootstrap = jnp.where(cut, bootstrap, 0.0)
        else:  # bootstrap_truncated=False: a time-limit cut ends the return as a Stop does
            bootstrap = jnp.zeros((b,), jnp.float32)
            psi_boot = jnp.zeros_like(psi_now) if use_sf else None
        sf = {}
        if use_sf:
            sf = {
                "phi": out.extras["phi"][0],
                "psi": psi_now,
                "psi_boot": jnp.where(cut[:, None], psi_boot, 0.0),
            }
        tr = Transition(
            inputs=jax.tree_util.tree_map(lambda x: x[0], inputs),
            action=action,
            log_prob=log_prob,
            value=value,
            reward=reward.astype(jnp.float32),
            terminated=terminated,
            truncated=truncated,
            bootstrap=bootstrap,
            success=info["success"] & done,
            episode_return=info["episode_return"],
            episode_length=info["episode_length"],
            sf=sf,
        )
        carry = carry.replace(
            env_state=env_state,
            obs=obs,
            rnn=rnn,
            reset=done,
            prev_action=jnp.where(done, -1, action),
        )
        return carry, tr

    def rollout(carry: RLCarry, key: jax.Array, env_params):
        return jax.lax.scan(
            lambda c, k: env_step(c, k, env_params),
            carry,
            jax.random.split(key, rl_opts.rollout_length),
        )

    return rollout
