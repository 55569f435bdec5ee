"""Actor-critic maths for the baselines, pure and unit-tested: GAE, the A2C/PPO loss and
HAUSR's successor-feature targets and losses.

Every function takes arrays (a rollout's ``[T, B]`` time-major fields) and returns arrays;
`rl.make_update` composes them into one jitted update.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from neonav_jax.models.baselines import ACInputs

__all__ = [
    "Transition",
    "actor_critic_loss",
    "compute_gae",
    "successor_losses",
    "successor_targets",
]


class Transition(NamedTuple):
    """One rollout step of B envs (a leading ``[T]`` axis once stacked by the scan)."""

    inputs: ACInputs  # each field [B, ...] (the model sees [1, B, ...])
    action: jax.Array  # [B] int32
    log_prob: jax.Array  # [B] float32, under the acting policy
    value: jax.Array  # [B] float32, V(obs)
    reward: jax.Array  # [B] float32
    terminated: jax.Array  # [B] bool
    truncated: jax.Array  # [B] bool
    bootstrap: jax.Array  # [B] float32, V(final obs) where truncated (else 0)
    success: jax.Array  # [B] bool, the episode ended here with success
    episode_return: jax.Array  # [B] float32, running return (final where done)
    episode_length: jax.Array  # [B] int32
    # HAUSR's successor-feature losses only (else {}): phi(s_t), psi(s_t) [B, d] and psi of
    # the pose where a truncated episode was cut (else 0).
    sf: dict


def compute_gae(
    reward: jax.Array,
    value: jax.Array,
    last_value: jax.Array,
    terminated: jax.Array,
    truncated: jax.Array,
    bootstrap: jax.Array,
    gamma: float,
    lam: float,
) -> tuple[jax.Array, jax.Array]:
    """Generalised advantage estimation with terminations and truncations kept apart.

    Args:
      reward, value: ``[T, B] float32``; value[t] = V(s_t).
      last_value: ``[B]`` V of the state after the last step (the next rollout's first).
      terminated, truncated: ``[T, B] bool`` the episode ended at step t (after its action).
      bootstrap: ``[T, B]`` V(s_{t+1}) of the pose where a truncated episode was cut (the
        next observation in the rollout is already the new episode's start).
      gamma, lam: discount and GAE lambda.

    Returns:
      ``(advantages, returns)``, ``[T, B] float32``; returns = advantages + value.
      delta_t = r_t + gamma * v'_t - V(s_t) with v'_t = 0 if terminated, bootstrap_t if
      truncated, else V(s_{t+1}); A_t = delta_t + gamma * lam * (1 - done_t) * A_{t+1}.
    """
    next_value = jnp.concatenate([value[1:], last_value[None]], axis=0)
    done = terminated | truncated
    next_value = jnp.where(terminated, 0.0, jnp.where(truncated, bootstrap, next_value))
    delta = reward + gamma * next_value - value
    keep = gamma * lam * (1.0 - done.astype(jnp.float32))

    def back(adv, xs):
        d, k = xs
        adv = d + k * adv
        return adv, adv

    _, adv = jax.lax.scan(back, jnp.zeros_like(last_value), (delta, keep), reverse=True)
    return adv, adv + value


def successor_targets(
    phi: jax.Array,
    psi: jax.Array,
    last_psi: jax.Array,
    terminated: jax.Array,
    truncated: jax.Array,
    bootstrap: jax.Array,
    gamma: float,
) -> jax.Array:
    """n-step TD targets of successor features: `compute_gae` with lambda 1 per feature.

    Args:
      phi, psi: ``[T, B, d] float32`` state features phi(s_t) and successor features
        psi(s_t); last_psi ``[B, d]`` psi after the last step; bootstrap ``[T, B, d]`` psi of
        the pose where a truncated episode was cut.
      terminated, truncated: ``[T, B] bool``.

    Returns:
      ``[T, B, d]``: target_t = phi_t + gamma * target_{t+1} inside an episode, ending in
      0 at a termination, `bootstrap` at a truncation and `last_psi` after the rollout.
    """
    per_feature = jax.vmap(compute_gae, in_axes=(2, 2, 1, None, None, 2, None, None), out_axes=2)
    _, target = per_feature(phi, psi, last_psi, terminated, truncated, bootstrap, gamma, 1.0)
    return target


def successor_losses(extras: dict, reward: jax.Array, target: jax.Array) -> dict:
    """HAUSR's auxiliary losses: ``loss_sf`` = 0.5 * mean squared error of psi against the
    (constant) TD `target`, per feature; ``loss_reward`` = 0.5 * mean squared error of
    ``phi . w`` against the reward. extras: the model's ``psi, phi, w [..., d]``."""
    target = jax.lax.stop_gradient(target)
    loss_sf = 0.5 * jnp.mean(jnp.square(extras["psi"] - target))
    r_hat = jnp.sum(extras["phi"] * extras["w"], axis=-1)
    loss_reward = 0.5 * jnp.mean(jnp.square(r_hat - reward))
    return {"loss_sf": loss_sf, "loss_reward": loss_reward}


def actor_critic_loss(
    logits: jax.Array,
    value: jax.Array,
    action: jax.Array,
    old_log_prob: jax.Array,
    old_value: jax.Array,
    advantages: jax.Array,
    returns: jax.Array,
    *,
    ppo: bool,
    clip_eps: float,
    vf_coef: float,
    ent_coef: float,
) -> tuple[jax.Array, dict]:
    """The A2C or PPO objective over N samples (any leading shape, flattened).

    Args:
      logits: ``[..., A] float32`` of the policy being trained; value ``[...]`` its V(s).
      action: ``[...] int32``; old_log_prob, old_value: the acting policy's (PPO only).
      advantages, returns: from `compute_gae` (treated as constants).
      ppo: clipped-ratio surrogate and clipped value loss if True; else A2C's
        ``-log pi(a|s) A`` and ``0.5 (R - V)^2``.

    Returns:
      ``(loss, metrics)``: loss = policy + vf_coef * value - ent_coef * entropy (means).
    """
    advantages = jax.lax.stop_gradient(advantages)
    returns = jax.lax.stop_gradient(returns)
    logp_all = jax.nn.log_softmax(logits, axis=-1)
    logp = jnp.take_along_axis(logp_all, action[..., None].astype(jnp.int32), -1)[..., 0]
    entropy = -jnp.sum(jnp.exp(logp_all) * logp_all, axis=-1).mean()
    if ppo:
        ratio = jnp.exp(logp - old_log_prob)
        surr = jnp.minimum(
            ratio * advantages, jnp.clip(ratio, 1.0 - clip_eps, 1.0 + clip_eps) * advantages
        )
        policy_loss = -surr.mean()
        v_clipped = old_value + jnp.clip(value - old_value, -clip_eps, clip_eps)
        value_loss = (
            0.5 * jnp.maximum(jnp.square(returns - value), jnp.square(returns - v_clipped)).mean()
        )
        clip_frac = jnp.mean(jnp.abs(ratio - 1.0) > clip_eps)
    else:
        policy_loss = -(logp * advantages).mean()
        value_loss = 0.5 * jnp.square(returns - value).mean()
        clip_frac = jnp.float32(0.0)
    loss = policy_loss + vf_coef * value_loss - ent_coef * entropy
    metrics = {
        "loss": loss,
        "loss_policy": policy_loss,
        "loss_value": value_loss,
        "entropy": entropy,
        "clip_frac": clip_frac,
    }
    return loss, metrics
