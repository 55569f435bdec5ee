"""Synchronous batched actor-critic (A2C, or PPO as an option) for the baselines, PureJaxRL-style.

One update, jitted whole: B auto-resetting envs (vmapped) act for ``rollout_length`` steps
(`lax.scan`), GAE runs as a reverse scan, then ``num_epochs`` x ``num_minibatches`` gradient
steps (minibatches split the env axis, so recurrent models see whole sequences from the
rollout's initial carry). A2C is the special case ``num_epochs = num_minibatches = 1`` with no
ratio clipping. ``steps_per_chunk`` updates form one jitted `lax.scan`; the outer Python loop
only logs, evaluates and checkpoints, exactly as the main job (`trainer.train_and_evaluate`)
does, in the same workdir layout.

Bootstrapping: ``terminated`` (Stop) ends the return (value 0); ``truncated`` (the episode
limit) bootstraps with the value of the pose where the episode was cut, rendered by
`AutoReset(keep_final_obs=True)` as ``info["final_obs"]`` and evaluated with the carry the agent
had there. Timeouts are not terminations.

Keys: every update's key is ``fold_in(base_key, update_index)``, so no key is carried and a
resumed run draws exactly what an uninterrupted one would.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from neonav_jax.models.baselines import ACInputs, head_index
from neonav_jax.train.checkpoint import Checkpointer
from neonav_jax.train.config import ConfigError, validate
from neonav_jax.train.state import TrainState, make_optimizer
from neonav_jax.train.writer import MetricWriter, NonFiniteError, plot_curves, read_jsonl

__all__ = [
    "RL_RULES",
    "RLCarry",
    "Transition",
    "WithRoomType",
    "actor_critic_loss",
    "build_model",
    "compute_gae",
    "create_train_state",
    "init_carry",
    "BaselinePolicy",
    "final_evaluation",
    "make_policy",
    "run_policy",
    "make_train_chunk",
    "make_update",
    "restore_policy",
    "evaluate_workdir_rl",
    "train_and_evaluate_rl",
]


# ----------------------------------------------------------------------------- config
_pos_int = (lambda v: isinstance(v, int) and not isinstance(v, bool) and v > 0, "an int > 0")
_nonneg = (
    lambda v: isinstance(v, int | float) and not isinstance(v, bool) and v >= 0,
    "a number >= 0",
)
_prob = (lambda v: isinstance(v, int | float) and 0 <= v <= 1, "a number in [0, 1]")

#: Rules for the `rl` group, checked with `config.validate` on top of its common rules.
RL_RULES = {
    "rl.algorithm": (lambda v: v in ("a2c", "ppo"), "'a2c' or 'ppo'"),
    "rl.rollout_length": _pos_int,
    "rl.gamma": _prob,
    "rl.gae_lambda": _prob,
    "rl.ent_coef": _nonneg,
    "rl.vf_coef": _nonneg,
    "rl.clip_eps": (lambda v: isinstance(v, int | float) and v > 0, "a number > 0"),
    "rl.num_epochs": _pos_int,
    "rl.num_minibatches": _pos_int,
    "rl.bootstrap_truncated": (lambda v: isinstance(v, bool), "true or false"),
    "rl.sf_coef": _nonneg,
    "rl.reward_coef": _nonneg,
    "eval.train_episodes": _pos_int,
    "model.variant": (
        lambda v: v in ("td_a3c", "gla3c", "lstm_nav", "hausr", "random_walk"),
        "one of 'td_a3c', 'gla3c', 'lstm_nav', 'hausr', 'random_walk'",
    ),
}


def _check(config) -> None:
    from neonav_jax.train.config import RULES

    validate(config, {**RULES, **RL_RULES})
    if config.trainer not in ("rl", "none"):
        raise ConfigError(
            f"config.trainer={config.trainer!r}: train_and_evaluate_rl runs 'rl' "
            "or 'none' (random walk)"
        )
    if (config.trainer == "none") != (config.model.variant == "random_walk"):
        raise ConfigError(
            f"config.trainer={config.trainer!r} with config.model.variant="
            f"{config.model.variant!r}: 'none' goes with 'random_walk' only"
        )
    if config.trainer == "none":
        return
    sf = {k: config.rl.get(k, 0.0) for k in ("sf_coef", "reward_coef")}
    if config.model.variant != "hausr" and any(v > 0 for v in sf.values()):
        raise ConfigError(
            f"config.rl.sf_coef / reward_coef = {sf}: the successor-feature losses need "
            "successor features, which only model.variant='hausr' has; set them to 0"
        )
    if config.total_steps % config.steps_per_chunk:
        raise ConfigError(
            f"config.total_steps={config.total_steps} must be a multiple of "
            f"config.steps_per_chunk={config.steps_per_chunk}"
        )
    if config.checkpoint_every % config.steps_per_chunk:
        raise ConfigError(
            f"config.checkpoint_every={config.checkpoint_every} must be a multiple"
            f" of config.steps_per_chunk={config.steps_per_chunk}"
        )
    if config.eval_every % config.steps_per_chunk:
        raise ConfigError(
            f"config.eval_every={config.eval_every} must be a multiple of "
            f"config.steps_per_chunk={config.steps_per_chunk}"
        )
    mb = config.rl.num_minibatches if config.rl.algorithm == "ppo" else 1
    if config.num_envs % mb:
        raise ConfigError(
            f"config.num_envs={config.num_envs} must be a multiple of "
            f"config.rl.num_minibatches={mb}"
        )


# ----------------------------------------------------------------------------- data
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


class WithRoomType:
    """An env whose observations carry ``room_type`` (int32), for TD-A3C's scene heads.

    Wraps an auto-resetting env with `bank.room_type` and ``state.scene``; the observation
    after a reset carries the new scene's room type, ``info["final_obs"]`` the old one's.
    """

    def __init__(self, env):
        self.env = env

    def __getattr__(self, name):
        if name == "env":
            raise AttributeError(name)
        return getattr(self.env, name)

    def _room(self, state) -> jax.Array:
        return jnp.asarray(self.env.bank.room_type)[state.scene].astype(jnp.int32)

    def reset(self, key, params):
        obs, state = self.env.reset(key, params)
        return dict(obs, room_type=self._room(state)), state

    def step(self, key, state, action, params):
        obs, new, reward, terminated, truncated, info = self.env.step(key, state, action, params)
        if "final_obs" in info:
            info = dict(info, final_obs=dict(info["final_obs"], room_type=self._room(state)))
        return dict(obs, room_type=self._room(new)), new, reward, terminated, truncated, info


def obs_to_inputs(obs: dict, prev_action: jax.Array, reset: jax.Array, num_heads: int) -> ACInputs:
    """One step of B envs as model inputs with T = 1 (``[1, B, ...]``)."""
    b = prev_action.shape[0]
    room = obs.get("room_type")
    head = jnp.zeros((b,), jnp.int32) if room is None else head_index(room, num_heads)
    return ACInputs(
        rgb=obs["rgb"][None],
        goal=obs["goal_rgb"][None],
        prev_action=prev_action.astype(jnp.int32)[None],
        reset=reset[None],
        head=head[None],
    )


# ----------------------------------------------------------------------------- math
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


# ----------------------------------------------------------------------------- model/state
def build_model(config):
    """The baseline network of ``config.model``: ``variant`` over ``backbone`` (a name for
    `get_backbone`, with ``backbone_kwargs``), the network's own ``kwargs``; ``precision``
    bfloat16 sets the compute dtype of both (params stay float32)."""
    from neonav_jax.models.baselines import build_baseline

    kwargs = config.model.kwargs.to_dict()
    backbone_kwargs = config.model.backbone_kwargs.to_dict()
    if config.precision == "bfloat16":
        kwargs["dtype"] = jnp.bfloat16
        backbone_kwargs["dtype"] = jnp.bfloat16
    return build_baseline(
        config.model.variant,
        backbone=config.model.backbone,
        backbone_kwargs=backbone_kwargs,
        **kwargs,
    )


def _num_heads(model) -> int:
    return int(getattr(model, "num_heads", 1))


def create_train_state(model, optimizer_cfg, key: jax.Array, sample_obs: dict) -> TrainState:
    """Params from a T = 1 call on ``sample_obs`` (dict of ``[B, ...]``)."""
    b = sample_obs["rgb"].shape[0]
    inputs = obs_to_inputs(
        sample_obs, jnp.full((b,), -1, jnp.int32), jnp.ones((b,), bool), _num_heads(model)
    )
    variables = model.init(key, model.initialize_carry(b), inputs, train=False)
    return TrainState.create(
        apply_fn=model.apply,
        params=variables["params"],
        batch_stats=variables.get("batch_stats", {}),
        tx=make_optimizer(optimizer_cfg),
    )


def _variables(state: TrainState, params=None) -> dict:
    v = {"params": state.params if params is None else params}
    if state.batch_stats:
        v["batch_stats"] = state.batch_stats
    return v


def init_carry(
    env, env_params, model, train_state: TrainState, key: jax.Array, num_envs: int
) -> RLCarry:
    obs, env_state = jax.vmap(env.reset, in_axes=(0, None))(
        jax.random.split(key, num_envs), env_params
    )
    # obs["goal_rgb"] is env_state.goal_rgb's buffer; copies, so that the carry can be donated
    obs = jax.tree_util.tree_map(jnp.copy, obs)
    return RLCarry(
        train_state=train_state,
        env_state=env_state,
        obs=obs,
        prev_action=jnp.full((num_envs,), -1, jnp.int32),
        reset=jnp.ones((num_envs,), bool),
        rnn=model.initialize_carry(num_envs),
    )


# ----------------------------------------------------------------------------- update
def make_update(rl_cfg, env, env_params, model) -> Callable:
    """Builds ``update(carry, key) -> (carry, metrics)``: one rollout and its gradient steps.

    Args:
      rl_cfg: the config's ``rl`` group (algorithm, rollout_length, gamma, gae_lambda,
        ent_coef, vf_coef, clip_eps, num_epochs, num_minibatches).
      env: an auto-resetting env (`AutoReset`, with ``keep_final_obs=True`` for truncation
        bootstrapping); env_params its params.
      model: a baseline network (see `neonav_jax.models.baselines`).
    Returns:
      the update function (pure; jit or scan it). Metrics are scalars.
    """
    ppo = rl_cfg.algorithm == "ppo"
    epochs = rl_cfg.num_epochs if ppo else 1
    minibatches = rl_cfg.num_minibatches if ppo else 1
    num_heads = _num_heads(model)
    step_env = jax.vmap(env.step, in_axes=(0, 0, 0, None))
    sf_coef = float(rl_cfg.get("sf_coef", 0.0))
    reward_coef = float(rl_cfg.get("reward_coef", 0.0))
    use_sf = sf_coef > 0.0 or reward_coef > 0.0

    def apply(state, params, rnn, inputs):
        return model.apply(_variables(state, params), rnn, inputs, train=False)

    def env_step(carry: RLCarry, key: jax.Array):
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
        else:  # no final observation: bootstrap with V(s_t), the closest value at hand
            bootstrap = jnp.where(cut, jax.lax.stop_gradient(value), 0.0)
            psi_boot = psi_now
        sf = {}
        if use_sf:
            sf = {
                "phi": out.extras["phi"][0],
                "psi": psi_now,
                "psi_boot": jnp.where(cut[:, None], psi_boot, 0.0),
            }
        done = terminated | truncated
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

    def loss_fn(params, state, rnn0, traj: Transition, adv, ret, sf_target):
        _, out = apply(state, params, rnn0, traj.inputs)
        loss, metrics = actor_critic_loss(
            out.logits,
            out.value,
            traj.action,
            traj.log_prob,
            traj.value,
            adv,
            ret,
            ppo=ppo,
            clip_eps=rl_cfg.clip_eps,
            vf_coef=rl_cfg.vf_coef,
            ent_coef=rl_cfg.ent_coef,
        )
        if use_sf:
            aux = successor_losses(out.extras, traj.reward, sf_target)
            loss = loss + sf_coef * aux["loss_sf"] + reward_coef * aux["loss_reward"]
            metrics = {**metrics, **aux, "loss": loss}
        return loss, metrics

    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)

    def update(carry: RLCarry, key: jax.Array):
        k_roll, k_perm = jax.random.split(key)
        rnn0 = carry.rnn
        carry, traj = jax.lax.scan(env_step, carry, jax.random.split(k_roll, rl_cfg.rollout_length))
        state = carry.train_state
        last = obs_to_inputs(carry.obs, carry.prev_action, carry.reset, num_heads)
        last_out = apply(state, state.params, carry.rnn, last)[1]
        last_value = last_out.value[0]
        adv, ret = compute_gae(
            traj.reward,
            traj.value,
            last_value,
            traj.terminated,
            traj.truncated,
            traj.bootstrap,
            rl_cfg.gamma,
            rl_cfg.gae_lambda,
        )
        if use_sf:
            sf_target = successor_targets(
                traj.sf["phi"],
                traj.sf["psi"],
                last_out.extras["psi"][0],
                traj.terminated,
                traj.truncated,
                traj.sf["psi_boot"],
                rl_cfg.gamma,
            )
        else:
            sf_target = jnp.zeros(adv.shape + (0,), jnp.float32)
        if ppo:  # per-update advantage normalisation, as PureJaxRL's PPO
            adv_used = (adv - adv.mean()) / (adv.std() + 1e-8)
        else:
            adv_used = adv
        b = carry.prev_action.shape[0]

        def epoch(state, k):
            perm = jax.random.permutation(k, b) if minibatches > 1 else jnp.arange(b)
            split = lambda x, axis: jnp.stack(
                jnp.split(jnp.take(x, perm, axis=axis), minibatches, axis=axis)
            )
            mb_traj = jax.tree_util.tree_map(lambda x: split(x, 1), traj)
            mb_rnn = jax.tree_util.tree_map(lambda x: split(x, 0), rnn0)
            mb_adv, mb_ret, mb_sf = split(adv_used, 1), split(ret, 1), split(sf_target, 1)

            def minibatch(state, xs):
                t, r, a, rt, sft = xs
                (_, m), grads = grad_fn(state.params, state, r, t, a, rt, sft)
                m = dict(m, grad_norm=_global_norm(grads))
                return state.apply_gradients(grads=grads), m

            return jax.lax.scan(minibatch, state, (mb_traj, mb_rnn, mb_adv, mb_ret, mb_sf))

        state, m = jax.lax.scan(epoch, state, jax.random.split(k_perm, epochs))
        m = jax.tree_util.tree_map(jnp.mean, m)
        done = traj.terminated | traj.truncated
        n_done = done.sum()
        metrics = {
            **m,
            "value": traj.value.mean(),
            "advantage": adv.mean(),
            "reward": traj.reward.mean(),
            "episodes_done": n_done,
            "success": traj.success.sum(),
            "return_sum": jnp.where(done, traj.episode_return, 0.0).sum(),
            "length_sum": jnp.where(done, traj.episode_length, 0).sum(),
        }
        return carry.replace(train_state=state), metrics

    return update


def _global_norm(tree) -> jax.Array:
    return jnp.sqrt(
        sum(jnp.sum(jnp.square(x.astype(jnp.float32))) for x in jax.tree_util.tree_leaves(tree))
    )


def make_train_chunk(rl_cfg, env, env_params, model, num_updates: int) -> Callable:
    """``chunk(carry, base_key, start) -> (carry, metrics [num_updates])``: a scan of updates,
    update i drawing ``fold_in(base_key, start + i)``."""
    update = make_update(rl_cfg, env, env_params, model)

    def chunk(carry: RLCarry, base_key: jax.Array, start: jax.Array):
        def body(c, i):
            return update(c, jax.random.fold_in(base_key, start + i))

        return jax.lax.scan(body, carry, jnp.arange(num_updates))

    return chunk


# ----------------------------------------------------------------------------- evaluation
class BaselinePolicy:
    """A baseline as an `evaluate.run_episodes` policy.

    ``policy(policy_state, obs, prev_action, key) -> (action [E] int32, policy_state)``: obs a
    dict of ``[E, ...]``, prev_action ``[E]`` (-1 at an episode's start, where the recurrent
    state is zeroed), policy_state the model's carry. Start it from
    ``policy.initial_state(E)`` (pass it as ``run_episodes(..., policy_state=...)``; a scan
    needs the carry's shape from the first step). TD-A3C with several heads reads
    ``obs["room_type"]``: run it on ``WithRoomType(env)``. Actions are drawn from the policy
    (the actor-critic's own behaviour) unless ``greedy``.
    """

    def __init__(self, model, variables: dict, greedy: bool = False):
        self.model = model
        self.variables = variables
        self.greedy = greedy
        self.num_heads = _num_heads(model)

    def initial_state(self, num_envs: int):
        return self.model.initialize_carry(num_envs)

    def __call__(self, policy_state, obs, prev_action, key):
        if self.num_heads > 1 and "room_type" not in obs:
            raise ValueError(
                "TD-A3C's scene-specific heads need obs['room_type']: evaluate with the env "
                "wrapped in neonav_jax.train.rl.WithRoomType"
            )
        if policy_state is None:
            raise ValueError("start the policy from policy.initial_state(num_episodes)")
        inputs = obs_to_inputs(obs, prev_action, prev_action < 0, self.num_heads)
        rnn, out = self.model.apply(self.variables, policy_state, inputs, train=False)
        logits = out.logits[0]
        if self.greedy:
            action = jnp.argmax(logits, -1)
        else:
            action = jax.random.categorical(key, logits)
        return action.astype(jnp.int32), rnn


def make_policy(model, variables: dict, greedy: bool = False) -> BaselinePolicy:
    """See `BaselinePolicy`."""
    return BaselinePolicy(model, variables, greedy)


def run_policy(env, params, policy, key, episodes: int, max_steps: int):
    """`evaluate.run_episodes` with the policy's initial state (None for a stateless one)."""
    from neonav_jax import evaluate

    init = getattr(policy, "initial_state", None)
    state = None if init is None else init(episodes)
    return evaluate.run_episodes(env, params, policy, key, episodes, max_steps, state)


def final_evaluation(
    config,
    env,
    env_params,
    policy,
    out: Path,
    *,
    episodes: int | None = None,
    max_steps: int | None = None,
    name: str | None = None,
    where: str = "held-out",
) -> dict:
    """The baseline and the random walk on the same episodes (key ``config.eval.seed``, params
    `evaluation.eval_params`, as the main job's `evaluation.final_evaluation`); tables printed
    and written to ``out/{tables.md, tables.json, episodes.json, episodes_random_walk.json}``."""
    from neonav_jax import evaluate
    from neonav_jax.train.evaluation import eval_params, write_tables

    episodes = int(episodes or config.eval.episodes)
    params = eval_params(config, env_params, max_steps)
    key = jax.random.PRNGKey(config.eval.seed)
    name = name or config.model.variant
    t0 = time.perf_counter()
    learner = run_policy(env, params, policy, key, episodes, params.max_steps)
    learner_s = time.perf_counter() - t0
    rw = (
        None
        if policy is evaluate.random_policy
        else run_policy(env, params, evaluate.random_policy, key, episodes, params.max_steps)
    )
    return write_tables(out, name, learner, rw, env, params, learner_s, where=where)


def _world(config, world):
    from neonav_jax.train import trainer

    return trainer.build_world(config) if world is None else world


def _sample_obs(config, n: int = 2) -> dict:
    s = config.env.image_size
    img = jnp.zeros((n, s, s, 3), jnp.uint8)
    return {"rgb": img, "goal_rgb": img, "room_type": jnp.zeros((n,), jnp.int32)}


def _setup(config, world=None):
    """Model, the wrapped train env, env params, the raw train and test envs, a fresh carry
    (also the template a checkpoint restores into) and the training key."""
    from neonav_jax.env import AutoReset

    train_env, test_env, env_params = _world(config, world)
    model = build_model(config)
    views = train_env.goal_view_table(env_params)  # one image per step instead of two
    env = WithRoomType(
        AutoReset(train_env, keep_final_obs=config.rl.bootstrap_truncated, goal_views=views)
    )
    root = jax.random.PRNGKey(config.seed)
    k_init, k_env, k_train = jax.random.split(root, 3)
    state = create_train_state(model, config.optimizer, k_init, _sample_obs(config))
    carry = init_carry(env, env_params, model, state, k_env, config.num_envs)
    return model, env, env_params, train_env, test_env, carry, k_train


def checkpoint_items(carry: RLCarry) -> dict:
    """The learner and the world as separate checkpoint items (evaluation reads the first),
    the layout of the main job's checkpoints."""
    world = dict(
        env_state=carry.env_state,
        obs=carry.obs,
        prev_action=carry.prev_action,
        reset=carry.reset,
        rnn=carry.rnn,
    )
    return {"train_state": carry.train_state, "world": world}


def carry_from_items(items: dict) -> RLCarry:
    return RLCarry(train_state=items["train_state"], **items["world"])


def restore_policy(config, workdir: str | Path, step: int | None = None, greedy: bool = False):
    """The policy of a baseline workdir's checkpoint (default: latest) -> ``(policy, step)``;
    run it with `run_policy` on ``WithRoomType(env)``. A random-walk config gives
    ``(evaluate.random_policy, 0)``."""
    if config.model.variant == "random_walk":
        from neonav_jax import evaluate

        return evaluate.random_policy, 0
    model = build_model(config)
    like = create_train_state(model, config.optimizer, jax.random.PRNGKey(0), _sample_obs(config))
    ckpt = Checkpointer(Path(workdir) / "checkpoints", keep=config.keep_checkpoints)
    try:
        step, items = ckpt.restore({"train_state": like}, step=step)
    finally:
        ckpt.close()
    return make_policy(model, _variables(items["train_state"]), greedy), step


def evaluate_workdir_rl(
    config,
    workdir: Path,
    checkpoint: int | None = None,
    split: str = "test",
    episodes: int | None = None,
    max_steps: int | None = None,
) -> Path:
    """`evaluation.evaluate_workdir` for a baseline workdir (``config.trainer`` "rl" or
    "none"): the same episodes and the same files, under
    ``eval/<split>-step<N>-max<M>/``."""
    from neonav_jax.env import EnvConfig, EnvParams, NavEnv
    from neonav_jax.train import trainer

    policy, step = restore_policy(config, workdir, checkpoint)
    env = WithRoomType(
        NavEnv(trainer.build_bank(config.data, split), EnvConfig(**config.env.to_dict()))
    )
    env_params = EnvParams(**config.env_params.to_dict())
    max_steps = int(max_steps or config.eval.max_steps)
    out = Path(workdir) / "eval" / f"{split}-step{step}-max{max_steps}"
    final_evaluation(
        config, env, env_params, policy, out, episodes=episodes, max_steps=max_steps, where=split
    )
    return out


# ----------------------------------------------------------------------------- main loop
def train_and_evaluate_rl(config, workdir: str | Path, force: bool = False, *, world=None) -> dict:
    """Train a baseline (``config.trainer == "rl"``) or evaluate the random walk ("none").

    The workdir layout, resume, SIGINT and non-finite handling are the main job's
    (`trainer.train_and_evaluate`): ``config.json``, ``checkpoints/`` (items ``train_state``
    and ``world``), ``metrics.jsonl``, ``timing.jsonl``, ``tensorboard/``,
    ``learning_curves.png``, ``eval/``. At the end the policy and the random walk run on the
    same episodes of the train rooms (``eval/train/``, ``config.eval.train_episodes``) and of
    the test rooms (``eval/``, ``config.eval.episodes``); both tables are printed.

    Args:
      config: a baselines config (experiments/configs/baselines/*.py).
      workdir: the run folder; an existing one of the same config is resumed.
      force: start over in a workdir made by another config.
      world: ``(train_env, test_env, env_params)`` instead of `trainer.build_world(config)`.
    Returns:
      ``{"learner": ..., "random_walk": ..., "meta": ...}`` test tables plus ``train`` (the
      same on the train rooms) and ``frames``; or ``{"interrupted_at": step}``.
    """
    from neonav_jax import evaluate
    from neonav_jax.train import trainer

    _check(config)
    workdir = Path(workdir)
    resume = trainer.prepare_workdir(config, workdir, force)
    label = config.model.variant
    if config.trainer == "none":
        train_env, test_env, params = _world(config, world)
        train = final_evaluation(
            config,
            train_env,
            params,
            evaluate.random_policy,
            workdir / "eval" / "train",
            episodes=config.eval.train_episodes,
            where="train",
        )
        test = final_evaluation(config, test_env, params, evaluate.random_policy, workdir / "eval")
        return {**test, "train": train, "frames": 0}

    model, env, env_params, train_env, test_env, carry, k_train = _setup(config, world)
    ckpt = Checkpointer(workdir / "checkpoints", keep=config.keep_checkpoints)
    start = 0
    if resume and ckpt.latest_step() is not None:
        start, items = ckpt.restore(checkpoint_items(carry))
        carry = carry_from_items(items)
        print(f"resumed from {workdir / 'checkpoints' / str(start)}")
    elif not resume:
        import shutil

        for s in ckpt.all_steps():
            shutil.rmtree(ckpt.directory / str(s), ignore_errors=True)
        ckpt = Checkpointer(workdir / "checkpoints", keep=config.keep_checkpoints)
    writer = MetricWriter(workdir, tensorboard=config.tensorboard)
    writer.truncate_after(start)
    writer.truncate_after(start, "timing.jsonl")

    chunk = jax.jit(
        make_train_chunk(config.rl, env, env_params, model, config.steps_per_chunk),
        donate_argnums=(0,),
    )
    frames_per_update = config.num_envs * config.rl.rollout_length
    from tqdm.auto import tqdm

    bar = tqdm(
        total=config.total_steps,
        initial=start,
        unit="update",
        dynamic_ncols=True,
        desc=f"train {label}",
    )
    step, summary = start, {}
    with trainer.Interrupt() as interrupt:
        while step < config.total_steps:
            t0 = time.perf_counter()
            new_carry, metrics = chunk(carry, k_train, jnp.asarray(step, jnp.int32))
            metrics = jax.device_get(metrics)
            dt = time.perf_counter() - t0
            bad = {
                k: int(np.argmax(~np.isfinite(v)))
                for k, v in metrics.items()
                if k.startswith("loss") and not np.all(np.isfinite(v))
            }
            if bad:
                name, offset = next(iter(bad.items()))
                writer.close()
                bar.close()
                raise NonFiniteError(
                    f"step {step + offset}: loss term {name!r} is not finite; stopped, the last "
                    f"good checkpoint ({ckpt.latest_step()}) is kept. Lower the learning rate."
                )
            carry = new_carry
            step += config.steps_per_chunk
            summary = _summarise(metrics)
            writer.write(step, {f"train/{k}": v for k, v in summary.items()})
            fps = frames_per_update * config.steps_per_chunk / dt
            writer.write(step, {"frames_per_s": fps, "chunk_s": dt}, name="timing.jsonl")
            bar.update(config.steps_per_chunk)
            bar.set_postfix(
                loss=f"{summary['loss']:.3f}", sr=f"{summary['sr']:.2f}", fps=f"{fps:,.0f}"
            )
            if config.eval_every and step % config.eval_every == 0 and step < config.total_steps:
                from neonav_jax.train.evaluation import eval_params

                params = eval_params(config, env_params)
                policy = make_policy(model, _variables(carry.train_state))
                records = run_policy(
                    WithRoomType(test_env),
                    params,
                    policy,
                    jax.random.PRNGKey(config.eval.seed),
                    config.eval.episodes_during_training,
                    params.max_steps,
                )
                ev = evaluate.summary_tables(records, test_env.bank)
                _write_eval(writer, step, "eval", ev)
            if step % config.checkpoint_every == 0 or step == config.total_steps:
                ckpt.save(step, checkpoint_items(carry))
            if interrupt.hit:
                ckpt.save(step, checkpoint_items(carry))
                bar.close()
                print(
                    f"interrupted at step {step}: saved {workdir / 'checkpoints' / str(step)};"
                    " rerun the same command to resume"
                )
                writer.close()
                ckpt.close()
                return {"interrupted_at": step}
    bar.close()
    ckpt.close()
    frames = step * frames_per_update
    if summary:
        print(
            f"{label}: {step} updates, {frames:,} frames; SR of the training episodes that "
            f"ended in the last chunk ({summary['episodes_done']:.0f}): {summary['sr']:.3f}"
        )
    records = read_jsonl(workdir / "metrics.jsonl")
    plot_curves(
        records,
        workdir / "learning_curves.png",
        keys=[k for k in records[-1] if k.startswith("train/")] if records else None,
    )
    policy = make_policy(model, _variables(carry.train_state))
    train = final_evaluation(
        config,
        WithRoomType(train_env),
        env_params,
        policy,
        workdir / "eval" / "train",
        episodes=config.eval.train_episodes,
        where="train",
    )
    result = final_evaluation(config, WithRoomType(test_env), env_params, policy, workdir / "eval")
    _write_eval(writer, step, "eval", result["learner"])
    _write_eval(writer, step, "eval_train", train["learner"])
    writer.close()
    return {**result, "train": train, "frames": frames}


def _write_eval(writer: MetricWriter, step: int, prefix: str, tables: dict) -> None:
    """Overall evaluation metrics to metrics.jsonl, wall-clock ones to timing.jsonl (so that
    metrics.jsonl is the same for the same config and seed)."""
    overall = tables["overall"]
    writer.write(step, {f"{prefix}/{k}": v for k, v in overall.items() if "wall_time" not in k})
    writer.write(
        step,
        {f"{prefix}/{k}": v for k, v in overall.items() if "wall_time" in k},
        name="timing.jsonl",
    )


def _summarise(metrics: dict) -> dict:
    """Chunk means of the per-update metrics; episode counts summed, SR and mean return/length
    over the episodes that ended in the chunk."""
    sums = ("episodes_done", "success", "return_sum", "length_sum")
    out = {k: float(np.asarray(v).mean()) for k, v in metrics.items() if k not in sums}
    n = float(np.asarray(metrics["episodes_done"]).sum())
    out["episodes_done"] = n
    out["sr"] = float(np.asarray(metrics["success"]).sum()) / max(n, 1.0)
    out["episode_return"] = float(np.asarray(metrics["return_sum"]).sum()) / max(n, 1.0)
    out["episode_length"] = float(np.asarray(metrics["length_sum"]).sum()) / max(n, 1.0)
    return out
