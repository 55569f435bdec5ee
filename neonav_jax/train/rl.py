"""Synchronous batched actor-critic (A2C, or PPO as an option) for the baselines, PureJaxRL-style.

One update, jitted whole: B auto-resetting envs (vmapped) act for ``rollout_length`` steps
(`lax.scan`), GAE runs as a reverse scan, then ``num_epochs`` x ``num_minibatches`` gradient
steps (minibatches split the env axis, so recurrent models see whole sequences from the
rollout's initial carry). A2C is the special case ``num_epochs = num_minibatches = 1`` with no
ratio clipping. ``steps_per_chunk`` updates form one jitted `lax.scan`. The maths (GAE, the
losses, successor features) is `actor_critic`; the run (config checks, the driver's
`Algorithm`, final tables) is `baselines`.

Bootstrapping: ``terminated`` (Stop) ends the return (value 0); ``truncated`` (the episode
limit) bootstraps with the value of the pose where the episode was cut, rendered by
`AutoReset(keep_final_obs=True)` as ``info["final_obs"]`` and evaluated with the carry the agent
had there. Timeouts are not terminations.

Keys: every update's key is ``fold_in(base_key, update_index)``, so no key is carried and a
resumed run draws exactly what an uninterrupted one would.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from neonav_jax import rollouts
from neonav_jax.env import core
from neonav_jax.models.baselines import ACInputs, build_baseline, head_index
from neonav_jax.train import build
from neonav_jax.train.actor_critic import (
    Transition,
    actor_critic_loss,
    compute_gae,
    successor_losses,
    successor_targets,
)
from neonav_jax.train.checkpoint import Checkpointer
from neonav_jax.train.state import TrainState, make_optimizer

__all__ = [
    "RLCarry",
    "WithRoomType",
    "BaselinePolicy",
    "build_model",
    "create_train_state",
    "init_carry",
    "make_policy",
    "make_host_chunk",
    "make_train_chunk",
    "make_update",
    "obs_to_inputs",
    "random_walk_of",
    "restore_policy",
    "run_policy",
    "sample_obs",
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


# ----------------------------------------------------------------------------- model/state
def build_model(config):
    """The baseline network of ``config.model``: ``variant`` over ``backbone`` (a name for
    `get_backbone`, with ``backbone_kwargs``), the network's own ``kwargs``; ``precision``
    bfloat16 sets the compute dtype of both (params stay float32)."""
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

    tx = make_optimizer(optimizer_cfg)

    @jax.jit  # eager init compiles every layer and optimizer leaf as its own small program
    def create(key, sample_obs):
        inputs = obs_to_inputs(
            sample_obs, jnp.full((b,), -1, jnp.int32), jnp.ones((b,), bool), _num_heads(model)
        )
        variables = model.init(key, model.initialize_carry(b), inputs, train=False)
        return TrainState.create(
            apply_fn=model.apply,
            params=variables["params"],
            batch_stats=variables.get("batch_stats", {}),
            tx=tx,
        )

    return create(key, sample_obs)


def variables_of(state: TrainState, params=None) -> dict:
    v = {"params": state.params if params is None else params}
    if state.batch_stats:
        v["batch_stats"] = state.batch_stats
    return v


def init_carry(
    env, env_params, model, train_state: TrainState, key: jax.Array, num_envs: int
) -> RLCarry:
    # Jitted, as eager resets dispatch a few hundred tiny programs; its outputs are distinct
    # buffers (obs["goal_rgb"] equals env_state.goal_rgb), so the carry can be donated.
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


# ----------------------------------------------------------------------------- update
def make_update(
    rl_cfg, env, env_params, model, curriculum=None, *, grad_loop: str | None = None
) -> Callable:
    """Builds ``update(carry, key) -> (carry, metrics)``: one rollout and its gradient steps.

    Args:
      rl_cfg: the config's ``rl`` group (algorithm, rollout_length, gamma, gae_lambda,
        ent_coef, vf_coef, clip_eps, num_epochs, num_minibatches, failed_stop_penalty,
        progress_reward).
        Two terms change the learner's reward, never the env's (returns are reported as the
        env gives them): ``failed_stop_penalty`` (default 0) is subtracted when a Stop ends an
        episode away from the goal (under the env's reward alone a failed Stop costs one step,
        so a policy that rarely finds the goal learns to stop at once), and
        ``progress_reward`` (default 0) times the step's fall in geodesic distance to the goal
        (in actions, so -1, 0 or +1) is added, a potential-based shaping (Ng et al. 1999, as
        Habitat's PointNav reward) that leaves the best policy unchanged up to discounting.
      env: an auto-resetting env (`AutoReset`, with ``keep_final_obs=True`` for truncation
        bootstrapping); env_params its params.
      model: a baseline network (see `neonav_jax.models.baselines`).
      curriculum: ``(start, final, steps)`` or None (`build.curriculum_of`): the episodes that
        the auto-reset draws during update ``i`` start at most `build.curriculum_params`'
        bound of step ``i`` from their goal, as the imitation learner's do.
      grad_loop: how the ``num_epochs x num_minibatches`` gradient steps are laid out:
        "scan" (``lax.scan`` over epochs and minibatches, A2C's one step a one-trip scan; one
        copy of the step in the program) or "unrolled" (a Python loop: every step at the
        program's top level, where XLA CPU computes convolution gradients in its fast
        layouts; inside a while body it keeps a slow one: LSTM-Nav's A2C update took 2.0 s
        scanned and 0.48 s unrolled, docs/performance.md). Default: "unrolled" on a CPU for
        a single gradient step (A2C), "scan" otherwise: PPO's 16 steps unrolled are 16
        copies of the backward pass, and the peer command's update took 16 min to compile.
        The same update either way (`experiments.benchmark rl` times both).
    Returns:
      the update function (pure; jit or scan it). Metrics are scalars.
    """
    ppo = rl_cfg.algorithm == "ppo"
    epochs = rl_cfg.num_epochs if ppo else 1
    minibatches = rl_cfg.num_minibatches if ppo else 1
    one_step = epochs * minibatches == 1
    loop = grad_loop or ("unrolled" if jax.default_backend() == "cpu" and one_step else "scan")
    if loop not in ("scan", "unrolled"):
        raise ValueError(f"grad_loop must be 'scan' or 'unrolled'; got {grad_loop!r}")
    num_heads = _num_heads(model)
    step_env = jax.vmap(env.step, in_axes=(0, 0, 0, None))
    sf_coef = float(rl_cfg.get("sf_coef", 0.0))
    reward_coef = float(rl_cfg.get("reward_coef", 0.0))
    use_sf = sf_coef > 0.0 or reward_coef > 0.0
    failed_stop_penalty = float(rl_cfg.get("failed_stop_penalty", 0.0))
    progress_reward = float(rl_cfg.get("progress_reward", 0.0))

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
        # Update i's resets (auto-reset inside env.step) under the curriculum's bound of step
        # i; the update index is the gradient-step count over the steps per update.
        params = build.curriculum_params(
            env_params, curriculum, carry.train_state.step // (epochs * minibatches)
        )
        carry, traj = jax.lax.scan(
            lambda c, k: env_step(c, k, params),
            carry,
            jax.random.split(k_roll, rl_cfg.rollout_length),
        )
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

        def minibatch(state, xs):
            t, r, a, rt, sft = xs
            (_, m), grads = grad_fn(state.params, state, r, t, a, rt, sft)
            m = dict(m, grad_norm=_global_norm(grads))
            return state.apply_gradients(grads=grads), m

        def split_minibatches(k):
            """The update's data as ``[minibatches, ...]`` over a permutation of the envs."""
            perm = jax.random.permutation(k, b) if minibatches > 1 else jnp.arange(b)
            split = lambda x, axis: jnp.stack(
                jnp.split(jnp.take(x, perm, axis=axis), minibatches, axis=axis)
            )
            mb_traj = jax.tree_util.tree_map(lambda x: split(x, 1), traj)
            mb_rnn = jax.tree_util.tree_map(lambda x: split(x, 0), rnn0)
            return mb_traj, mb_rnn, split(adv_used, 1), split(ret, 1), split(sf_target, 1)

        def epoch(state, k):
            return jax.lax.scan(minibatch, state, split_minibatches(k))

        epoch_keys = jax.random.split(k_perm, epochs)
        if loop == "scan":
            state, m = jax.lax.scan(epoch, state, epoch_keys)
            m = jax.tree_util.tree_map(jnp.mean, m)
        else:  # "unrolled": every gradient step at the program's top level
            steps = []
            for k in epoch_keys:
                data = split_minibatches(k)
                for j in range(minibatches):
                    part = jax.tree_util.tree_map(lambda x, j=j: x[j], data)
                    state, m = minibatch(state, part)
                    steps.append(m)
            m = jax.tree_util.tree_map(lambda *v: jnp.mean(jnp.stack(v)), *steps)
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


def make_train_chunk(rl_cfg, env, env_params, model, num_updates: int, curriculum=None) -> Callable:
    """``chunk(carry, base_key, start) -> (carry, metrics [num_updates])``: a scan of updates,
    update i drawing ``fold_in(base_key, start + i)``."""
    update = make_update(rl_cfg, env, env_params, model, curriculum)

    def chunk(carry: RLCarry, base_key: jax.Array, start: jax.Array):
        def body(c, i):
            return update(c, jax.random.fold_in(base_key, start + i))

        return jax.lax.scan(body, carry, jnp.arange(num_updates))

    return chunk


def make_host_chunk(rl_cfg, env, env_params, model, num_updates: int, curriculum=None) -> Callable:
    """`make_train_chunk` as a Python loop over ONE jitted update (carry donated): the same
    keys and updates without a device while loop, around which XLA on CPU computes the
    convolution gradients several times slower (docs/performance.md)."""
    update = jax.jit(make_update(rl_cfg, env, env_params, model, curriculum), donate_argnums=(0,))

    def chunk(carry: RLCarry, base_key: jax.Array, start: jax.Array):
        history = []
        for i in range(num_updates):
            carry, metrics = update(carry, jax.random.fold_in(base_key, start + i))
            history.append(metrics)
        return carry, jax.tree_util.tree_map(lambda *m: jnp.stack(m), *history)

    return chunk


# ----------------------------------------------------------------------------- evaluation
class BaselinePolicy:
    """A baseline as an `rollouts.run_episodes` policy.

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
    """`rollouts.run_episodes` with the policy's initial state (None for a stateless one)."""
    init = getattr(policy, "initial_state", None)
    state = None if init is None else init(episodes)
    return rollouts.run_episodes(env, params, policy, key, episodes, max_steps, state)


def sample_obs(config, n: int = 2) -> dict:
    """Zero observations of the config's image size (what `create_train_state` inits from)."""
    s = config.env.image_size
    img = jnp.zeros((n, s, s, 3), jnp.uint8)
    return {"rgb": img, "goal_rgb": img, "room_type": jnp.zeros((n,), jnp.int32)}


def random_walk_of(config) -> rollouts.PolicyFn:
    """A random-walk config's policy: `config.seed` picks its draws (seed 0:
    `rollouts.random_policy`); the episodes stay those of ``config.eval.seed``."""
    seed = int(config.get("seed", 0))
    return rollouts.make_random_policy(seed=seed) if seed else rollouts.random_policy


def restore_policy(config, workdir: str | Path, step: int | None = None, greedy: bool = False):
    """The policy of a baseline workdir's checkpoint (default: latest) -> ``(policy, step)``;
    run it with `run_policy` on ``WithRoomType(env)``. A random-walk config gives
    ``(rollouts.random_policy, 0)``."""
    if config.model.variant == "random_walk":
        return random_walk_of(config), 0
    model = build_model(config)
    like = create_train_state(model, config.optimizer, jax.random.PRNGKey(0), sample_obs(config))
    ckpt = Checkpointer(Path(workdir) / "checkpoints", keep=config.keep_checkpoints)
    try:
        step, items = ckpt.restore({"train_state": like}, step=step)
    finally:
        ckpt.close()
    return make_policy(model, variables_of(items["train_state"]), greedy), step
