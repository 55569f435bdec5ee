"""Synchronous batched actor-critic (A2C, or PPO as an option) for the baselines, PureJaxRL-style.

One update, jitted whole: B auto-resetting envs (vmapped) act for ``rollout_length`` steps
(`lax.scan`), GAE runs as a reverse scan, then ``num_epochs`` x ``num_minibatches`` gradient
steps (minibatches split the env axis, so recurrent models see whole sequences from the
rollout's initial carry). A2C is the special case ``num_epochs = num_minibatches = 1`` with no
ratio clipping. ``steps_per_chunk`` updates form one jitted `lax.scan`. The rollout (the envs
acting, the learner's reward, bootstrapping) is `rollout`; the maths (GAE, the losses,
successor features) is `actor_critic`; the run (config checks, the driver's `Algorithm`, final
tables) is `baselines`. Here: the model and its train state, the update, its chunks and the
policy of a trained baseline.

Keys: every update's key is ``fold_in(base_key, update_index)``, so no key is carried and a
resumed run draws exactly what an uninterrupted one would.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp

from neonav_jax import rollouts
from neonav_jax.env.api import Wrapper
from neonav_jax.models.baselines import build_baseline
from neonav_jax.tables.features import FEATURE_KEYS
from neonav_jax.train import build
from neonav_jax.train.actor_critic import (
    Transition,
    actor_critic_loss,
    compute_gae,
    successor_losses,
    successor_targets,
)
from neonav_jax.train.actor_critic.rollout import (
    RLCarry,
    make_rollout,
    num_heads_of,
    obs_to_inputs,
    uses_successor_features,
    variables_of,
)
from neonav_jax.train.checkpoint import Checkpointer
from neonav_jax.train.state import TrainState, make_optimizer

__all__ = [
    "WithRoomType",
    "BaselinePolicy",
    "build_model",
    "create_train_state",
    "make_policy",
    "make_host_chunk",
    "make_train_chunk",
    "make_update",
    "random_walk_of",
    "restore_policy",
    "run_policy",
    "sample_obs",
]


class WithRoomType(Wrapper):
    """An env whose observations carry ``room_type`` (int32), for TD-A3C's scene heads.

    Wraps an auto-resetting env with `bank.room_type` and ``state.scene``; the observation
    after a reset carries the new scene's room type, ``info["final_obs"]`` the old one's.
    """

    def _room(self, state) -> jax.Array:
        return jnp.asarray(self.env.bank.room_type)[state.scene].astype(jnp.int32)

    def reset(self, key, params):
        obs, state = self.env.reset(key, params)
        return dict(obs, room_type=self._room(state)), state

    def reset_to(self, episode, params):
        """`reset` of a given episode (the wrapped env's ``reset_to``)."""
        obs, state = self.env.reset_to(episode, params)
        return dict(obs, room_type=self._room(state)), state

    def step(self, key, state, action, params):
        obs, new, reward, terminated, truncated, info = self.env.step(key, state, action, params)
        if "final_obs" in info:
            info = dict(info, final_obs=dict(info["final_obs"], room_type=self._room(state)))
        return dict(obs, room_type=self._room(new)), new, reward, terminated, truncated, info


# ----------------------------------------------------------------------------- model/state
def build_model(opts):
    """The baseline network of ``config.model``: ``variant`` over ``backbone`` (a name for
    `get_backbone`, with ``backbone_kwargs``), the network's own ``kwargs``; ``precision``
    bfloat16 sets the compute dtype of both (params stay float32). On the frozen-feature path
    (`build.frozen_features`) the network has no backbone and reads the encoder's features."""
    kwargs = dict(opts.model.kwargs)
    backbone_kwargs = dict(opts.model.backbone_kwargs)
    if opts.precision == "bfloat16":
        kwargs["dtype"] = jnp.bfloat16
        backbone_kwargs["dtype"] = jnp.bfloat16
    if build.frozen_features(opts):
        return build_baseline(
            opts.model.variant, backbone=None, feature_dim=build.feature_dim(opts), **kwargs
        )
    return build_baseline(
        opts.model.variant,
        backbone=opts.model.backbone,
        backbone_kwargs=backbone_kwargs,
        **kwargs,
    )


def create_train_state(model, optimizer, key: jax.Array, sample_obs: dict) -> TrainState:
    """Params from a T = 1 call on ``sample_obs`` (dict of ``[B, ...]``)."""
    b = jax.tree_util.tree_leaves(sample_obs)[0].shape[0]

    tx = make_optimizer(optimizer)

    @jax.jit  # eager init compiles every layer and optimizer leaf as its own small program
    def create(key, sample_obs):
        inputs = obs_to_inputs(
            sample_obs, jnp.full((b,), -1, jnp.int32), jnp.ones((b,), bool), num_heads_of(model)
        )
        variables = model.init(key, model.initialize_carry(b), inputs, train=False)
        return TrainState.create(
            apply_fn=model.apply,
            params=variables["params"],
            batch_stats=variables.get("batch_stats", {}),
            tx=tx,
        )

    return create(key, sample_obs)


# ----------------------------------------------------------------------------- update
def make_update(
    rl_opts, env, env_params, model, curriculum=None, *, grad_loop: str | None = None
) -> Callable:
    """Builds ``update(carry, key) -> (carry, metrics)``: one rollout and its gradient steps.

    Args:
      rl_opts: the config's ``rl`` group (algorithm, rollout_length, gamma, gae_lambda,
        ent_coef, vf_coef, clip_eps, num_epochs, num_minibatches, failed_stop_penalty,
        progress_reward, reward_clip). The last three change the learner's reward, never the
        env's: see
        `rollout`, which collects the rollout.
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
    ppo = rl_opts.algorithm == "ppo"
    epochs = rl_opts.num_epochs if ppo else 1
    minibatches = rl_opts.num_minibatches if ppo else 1
    one_step = epochs * minibatches == 1
    loop = grad_loop or ("unrolled" if jax.default_backend() == "cpu" and one_step else "scan")
    if loop not in ("scan", "unrolled"):
        raise ValueError(f"grad_loop must be 'scan' or 'unrolled'; got {grad_loop!r}")
    num_heads = num_heads_of(model)
    rollout = make_rollout(rl_opts, env, model)
    sf_coef = float(rl_opts.sf_coef)
    reward_coef = float(rl_opts.reward_coef)
    use_sf = uses_successor_features(rl_opts)

    def apply(state, params, rnn, inputs):
        return model.apply(variables_of(state, params), rnn, inputs, train=False)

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
            clip_eps=rl_opts.clip_eps,
            vf_coef=rl_opts.vf_coef,
            ent_coef=rl_opts.ent_coef,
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
        carry, traj = rollout(carry, k_roll, params)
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
            rl_opts.gamma,
            rl_opts.gae_lambda,
        )
        if use_sf:
            sf_target = successor_targets(
                traj.sf["phi"],
                traj.sf["psi"],
                last_out.extras["psi"][0],
                traj.terminated,
                traj.truncated,
                traj.sf["psi_boot"],
                rl_opts.gamma,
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


def make_train_chunk(
    rl_opts, env, env_params, model, num_updates: int, curriculum=None
) -> Callable:
    """``chunk(carry, base_key, start) -> (carry, metrics [num_updates])``: a scan of updates,
    update i drawing ``fold_in(base_key, start + i)``."""
    update = make_update(rl_opts, env, env_params, model, curriculum)

    def chunk(carry: RLCarry, base_key: jax.Array, start: jax.Array):
        def body(c, i):
            return update(c, jax.random.fold_in(base_key, start + i))

        return jax.lax.scan(body, carry, jnp.arange(num_updates))

    return chunk


def make_host_chunk(rl_opts, env, env_params, model, num_updates: int, curriculum=None) -> Callable:
    """`make_train_chunk` as a Python loop over ONE jitted update (carry donated): the same
    keys and updates without a device while loop, around which XLA on CPU computes the
    convolution gradients several times slower (docs/performance.md)."""
    update = jax.jit(make_update(rl_opts, env, env_params, model, curriculum), donate_argnums=(0,))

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
        self.num_heads = num_heads_of(model)

    def initial_state(self, num_envs: int):
        return self.model.initialize_carry(num_envs)

    def __call__(self, policy_state, obs, prev_action, key):
        if self.num_heads > 1 and "room_type" not in obs:
            raise ValueError(
                "TD-A3C's scene-specific heads need obs['room_type']: evaluate with the env "
                "wrapped in neonav_jax.train.actor_critic.rl.WithRoomType"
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


def run_policy(env, params, policy, key, episodes: int, max_steps: int, episode_set=None):
    """`rollouts.run_episodes` with the policy's initial state (None for a stateless one);
    `episode_set`: the given episodes to run (`rollouts.run_episodes`' ``episodes``)."""
    init = getattr(policy, "initial_state", None)
    state = None if init is None else init(episodes)
    return rollouts.run_episodes(
        env, params, policy, key, episodes, max_steps, state, episodes=episode_set
    )


def sample_obs(opts, n: int = 2) -> dict:
    """Zero observations of the config's image size, or of its encoder's feature width on the
    frozen path (what `create_train_state` inits from)."""
    room = jnp.zeros((n,), jnp.int32)
    if build.frozen_features(opts):
        feat = jnp.zeros((n, build.feature_dim(opts)), jnp.float32)
        return {FEATURE_KEYS[0]: feat, FEATURE_KEYS[1]: feat, "room_type": room}
    s = opts.env.image_size
    img = jnp.zeros((n, s, s, 3), jnp.uint8)
    return {"rgb": img, "goal_rgb": img, "room_type": room}


def random_walk_of(opts) -> rollouts.PolicyFn:
    """A random-walk config's policy: `config.seed` picks its draws (seed 0:
    `rollouts.random_policy`); the episodes stay those of ``config.eval.seed``."""
    seed = int(opts.seed)
    return rollouts.make_random_policy(seed=seed) if seed else rollouts.random_policy


def restore_policy(opts, workdir: str | Path, step: int | None = None, greedy: bool = False):
    """The policy of a baseline workdir's checkpoint (default: latest) -> ``(policy, step)``;
    run it with `run_policy` on ``WithRoomType(env)``. A random-walk config gives
    ``(rollouts.random_policy, 0)``."""
    if opts.model.variant == "random_walk":
        return random_walk_of(opts), 0
    model = build_model(opts)
    like = create_train_state(model, opts.optimizer, jax.random.PRNGKey(0), sample_obs(opts))
    ckpt = Checkpointer(Path(workdir) / "checkpoints", keep=opts.keep_checkpoints)
    try:
        step, items = ckpt.restore({"train_state": like}, step=step)
    finally:
        ckpt.close()
    return make_policy(model, variables_of(items["train_state"]), greedy), step
