"""Imitation learning on the batched world: expert rollouts feed the update, step by step.

Each step: B envs act (the expert's optimal action, or with probability `dagger_prob` the
learner's own greedy action, DAgger-style, a share that `dagger_schedule` may hold and then
move linearly; the labels always come from the expert), the world
steps, and the tuple (x, g, previous action, optimal-action labels, action, next observation)
of those B transitions is one minibatch for one optimizer step. Keys are
`fold_in(base_key, step)`, so no key is carried and a resumed run repeats the same draws.
`make_train_chunk` runs the steps in one `lax.scan` (what sweeps vmap); `make_host_chunk`
runs the same jitted step from a Python loop (what the main job uses: faster on XLA CPU).
`algorithm(config)` is the main job as the driver (`loop.run`) takes it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from neonav_jax import evaluation, losses
from neonav_jax.config import ConfigError
from neonav_jax.env.core import NUM_ACTIONS
from neonav_jax.options import expect
from neonav_jax.tables.features import FeatureTableEnv
from neonav_jax.tables.views import ViewTableEnv, ViewTableTooLarge, build_view_table
from neonav_jax.train import build, loop, parallel
from neonav_jax.train.rows import map_rows
from neonav_jax.train.state import TrainState

__all__ = [
    "algorithm",
    "checkpoint_items",
    "carry_from_items",
    "make_chunk",
    "summarise",
    "Carry",
    "init_carry",
    "dagger_at",
    "expert_action",
    "make_host_chunk",
    "make_one_step",
    "make_train_chunk",
    "make_train_step",
    "obs_keys",
    "step_kwargs",
    "dagger_schedule_of",
]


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
    # Jitted: eager resets dispatch a few hundred tiny programs (~10 s a process).
    @jax.jit
    def reset(keys, env_params):
        obs, env_state = jax.vmap(env.reset, in_axes=(0, None))(keys, env_params)
        labels = jax.vmap(env.optimal_actions)(env_state)
        # The learner sees RGB only (the goal view is also in env_state), or features.
        return {k: obs[k] for k in obs_keys(env)}, env_state, labels

    obs, env_state, labels = reset(jax.random.split(key, num_envs), env_params)
    return Carry(
        train_state=train_state,
        env_state=env_state,
        obs=obs,
        labels=labels,
        prev_action=jnp.full((num_envs,), -1, jnp.int32),
    )


def obs_keys(env) -> tuple[str, str]:
    """The learner's two observation keys in `env`'s obs: the view's and the goal's."""
    return getattr(env, "obs_keys", ("rgb", "goal_rgb"))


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


def dagger_at(
    step: jax.Array, prob: float, schedule: tuple[int, int, float] | None = None
) -> jax.Array:
    """The share of envs the learner drives at training step `step`: `prob` throughout
    (``schedule=None``), or with ``schedule = (hold, steps, end)`` `prob` for the first `hold`
    steps, then linearly to `end` over `steps` steps, then `end` (AllenAct's imitation recipes
    hold the teacher, then anneal it). ``step [] int -> [] float32``."""
    if schedule is None:
        return jnp.float32(prob)
    hold, steps, end = schedule
    frac = jnp.clip((jnp.asarray(step, jnp.float32) - hold) / max(steps, 1), 0.0, 1.0)
    return jnp.float32(prob) + (jnp.float32(end) - jnp.float32(prob)) * frac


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


def make_one_step(
    env,
    env_params,
    loss_fn: Callable,
    act_fn: Callable | None,
    dagger_prob: float = 0.0,
    goal_table: bool = True,
    prev_action_dropout: float = 0.0,
    curriculum: tuple[int, int, int] | None = None,
    view_table: bool = False,
    view_table_max_mb: float | None = None,
    dagger_schedule: tuple[int, int, float] | None = None,
    reset_block: int = 0,
) -> Callable:
    """Builds `one_step(carry, step, base_key, weights) -> (carry, metrics)`: the B envs act,
    the world steps, finished envs restart, and the transitions make one optimizer step.

    Args:
      env: a `NavEnv`; `env_params` its params.
      loss_fn: see `make_train_step`.
      act_fn: `act_fn(params, batch_stats, obs, prev_action) -> logits [B, 7]`, used for DAgger
        mixing only (may be None when `dagger_prob == 0`).
      dagger_prob: probability that an env follows the learner instead of the expert.
      dagger_schedule: ``(hold, steps, end)``: that probability held for `hold` steps, then
        moved linearly to `end` over `steps` steps (`dagger_at`); None: constant.
      goal_table: look new episodes' goal views up in `env.goal_view_table(env_params)`
        (rendered here, once) instead of ray casting them every step.
      prev_action_dropout: probability that the learner's previous-action input is replaced by
        "none" (-1) in the training batch, so the policy cannot live on "repeat the last move".
      curriculum: ``(start, final, steps)``: new episodes start at most `start` expert actions
        from the goal at step 0, a bound that grows linearly to `final` at step `steps`, after
        which `env_params`' own bound applies. None: `env_params` throughout. Only the
        training resets change; the world's rules and the evaluation do not.
      reset_block: draw new episodes' starts for the finished envs only, this many at a time
        (`rows.map_rows`: the same states as drawing all B and keeping the finished
        envs'); 0: draw all B.
      With `env` a `features.FeatureTableEnv` (the frozen-encoder path) the observations
      are the table's features of the view and the goal: nothing is rendered or looked up
      in a view table, and the options below are ignored.
      view_table: look every observation up in a `views.ViewTable` of the training bank
        (every (scene, free cell, heading) view rendered here, once; the same pixels)
        instead of ray casting it; `view_table_max_mb` bounds its size (an error names the
        size it would need).

    One image is rendered per env and step: the observation of the state the env is in after
    the step (a new episode's start where one ended). That image is the next-observation
    target of the transition, except where the episode ended, where ``batch["next_valid"]``
    is False and the reconstruction term skips the example.
    """
    train_step = make_train_step(loss_fn)
    step_state = jax.vmap(env.step_state, in_axes=(0, 0, 0, None))
    goal_view = jax.vmap(env.goal_view, in_axes=(0, None))
    features = isinstance(env, FeatureTableEnv)  # the frozen-encoder path: no image at all
    views = env.goal_view_table(env_params) if goal_table and not features else None
    x_key, g_key = obs_keys(env)
    if features:
        observe = jax.vmap(env.observe)
    elif view_table:
        limit = None if view_table_max_mb is None else int(view_table_max_mb * 2**20)
        try:  # the world's own table when it has one (`build.with_view_table`)
            if isinstance(env, ViewTableEnv):
                table = env.table
            else:
                table = build_view_table(env, env_params, max_bytes=limit)
        except ViewTableTooLarge as e:  # a config choice: exit 2 with the message, no traceback
            raise ConfigError(f"config.view_table: {e}") from e
        render_rgb = jax.vmap(lambda s: table.lookup(s.scene, s.pos, s.heading))
    else:
        render_rgb = jax.vmap(lambda s: env.render_pose(s.scene, s.pos, s.heading, env_params)[0])

    def one_step(carry: Carry, step: jax.Array, base_key: jax.Array, weights):
        key = jax.random.fold_in(base_key, step)
        k_act, k_mix, k_env, k_reset, k_loss, k_drop = jax.random.split(key, 6)
        b = carry.prev_action.shape[0]
        action = expert_action(k_act, carry.labels)
        follow = jnp.zeros((b,), bool)
        if dagger_prob > 0.0 or (dagger_schedule is not None and dagger_schedule[2] > 0.0):
            ts = carry.train_state
            logits = act_fn(ts.params, ts.batch_stats, carry.obs, carry.prev_action)
            learner = jnp.argmax(logits, -1).astype(jnp.int32)
            share = dagger_at(step, dagger_prob, dagger_schedule)
            follow = jax.random.bernoulli(k_mix, share, (b,))
            action = jnp.where(follow, learner, action)
        stepped, _, terminated, truncated, info = step_state(
            jax.random.split(k_env, b), carry.env_state, action, env_params
        )
        # Auto-reset by select on the states, then render only the selected state.
        done = jnp.logical_or(terminated, truncated)
        reset_params = build.curriculum_params(env_params, curriculum, step)

        @jax.vmap
        def fresh(k):  # a new episode's start and its expert labels
            state = env.reset_state(k, reset_params)
            return state, env.optimal_actions(state)

        keys = jax.random.split(k_reset, b)
        base = (stepped, info["optimal_actions"])
        env_state, labels = map_rows(fresh, keys, done, base, reset_block)
        pick = lambda r, s: jnp.where(done.reshape(done.shape + (1,) * (r.ndim - 1)), r, s)
        if features:
            obs = observe(env_state)
        else:
            new_goal = (
                views[env_state.scene, env_state.target, env_state.goal]
                if goal_table
                else (goal_view(env_state, env_params))
            )
            env_state = env_state.replace(goal_rgb=pick(new_goal, stepped.goal_rgb))
            obs = {"rgb": render_rgb(env_state), "goal_rgb": env_state.goal_rgb}
        prev_in = carry.prev_action
        if prev_action_dropout > 0.0:
            drop = jax.random.bernoulli(k_drop, prev_action_dropout, (b,))
            prev_in = jnp.where(drop, -1, prev_in)
        batch = {
            "obs": carry.obs[x_key],
            "goal": carry.obs[g_key],
            "prev_action": prev_in,
            "action": action,
            "labels": carry.labels,
            "next_obs": obs[x_key],
            "next_valid": ~done,
        }
        train_state, metrics = train_step(carry.train_state, batch, k_loss, weights)
        optimal_taken = losses.generative_mask_of(carry.labels, action)
        prev_action = jnp.where(done, -1, action)
        metrics = {
            **metrics,
            "episodes_done": done.sum(),
            "success": jnp.sum(jnp.logical_and(done, info["success"])),
            # the envs the learner drove, and those of them where its move was not optimal
            "dagger_follow": jnp.mean(follow.astype(jnp.float32)),
            "dagger_off_path": jnp.mean(follow & ~optimal_taken),
        }
        return Carry(train_state, env_state, obs, labels, prev_action), metrics

    return one_step


def make_train_chunk(
    env, env_params, loss_fn: Callable, act_fn: Callable | None, num_steps: int, **options
) -> Callable:
    """Builds `chunk(carry, base_key, start_step, weights) -> (carry, metrics)`: `num_steps`
    steps of `make_one_step` (`options`: its keywords, DAgger to reset block) in one
    `lax.scan`. Every argument is an array, so `jax.vmap(chunk)` trains several runs at once
    (seeds via `base_key` and the env states, loss weights via `weights`, learning rates via
    the optimizer state of `optax.inject_hyperparams`). Metrics are stacked over the scan,
    ``[num_steps]`` each.

    XLA on CPU runs convolution gradients inside a while loop (the scan) several times slower
    than the same step jitted alone (docs/performance.md); `make_host_chunk` is the loop the
    main job uses.
    """
    one_step = make_one_step(env, env_params, loss_fn, act_fn, **options)

    def chunk(carry: Carry, base_key: jax.Array, start_step: jax.Array, weights):
        steps = start_step + jnp.arange(num_steps)
        return jax.lax.scan(lambda c, s: one_step(c, s, base_key, weights), carry, steps)

    return chunk


def make_host_chunk(one_step: Callable, num_steps: int, stack_axis: int = 0) -> Callable:
    """`chunk(carry, base_key, start_step, weights) -> (carry, metrics)` as `make_train_chunk`,
    but a Python loop over ONE jitted step (carry donated): the same draws and updates, no
    device while loop. Dispatch is asynchronous, so the host loop costs microseconds per step
    on an accelerator; on XLA CPU it avoids the in-loop convolution slowdown. Metrics are
    stacked along `stack_axis` (1 for a step vmapped over runs: ``[R, num_steps]``)."""
    step_fn = jax.jit(one_step, donate_argnums=(0,))

    def chunk(carry: Carry, base_key: jax.Array, start_step: jax.Array, weights):
        history = []
        for i in range(num_steps):
            carry, metrics = step_fn(carry, start_step + i, base_key, weights)
            history.append(metrics)
        stacked = jax.tree_util.tree_map(lambda *m: jnp.stack(m, stack_axis), *history)
        return carry, stacked

    chunk.step_fn = step_fn  # the one compiled program (benchmarks lower it for its cost)
    return chunk


# ----------------------------------------------------------------------------- the main job
def make_chunk(opts, env, env_params, loss_fn, act_fn):
    """The jitted training chunk the config asks for: ``config.chunk_loop == "host"`` (a
    Python loop over one jitted step) or ``"scan"`` (one `lax.scan`); same draws, same
    updates. ``chunk(carry, base_key, start_step, weights) -> (carry, metrics [steps])``."""
    kwargs = step_kwargs(opts)
    if opts.chunk_loop == "scan":
        chunk = make_train_chunk(env, env_params, loss_fn, act_fn, opts.steps_per_chunk, **kwargs)
        return jax.jit(chunk, donate_argnums=(0,))
    one_step = make_one_step(env, env_params, loss_fn, act_fn, **kwargs)
    return make_host_chunk(one_step, opts.steps_per_chunk)


def step_kwargs(opts) -> dict:
    """The config's options of `make_one_step` (DAgger, dropout, curriculum, view table)."""
    return dict(
        dagger_prob=opts.dagger_prob,
        dagger_schedule=dagger_schedule_of(opts),
        prev_action_dropout=opts.prev_action_dropout,
        curriculum=build.curriculum_of(opts),
        view_table=bool(opts.view_table),
        view_table_max_mb=opts.view_table_max_mb,
        reset_block=opts.reset_block,
    )


def dagger_schedule_of(opts) -> tuple[int, int, float] | None:
    """``config.dagger_schedule`` as `make_one_step` takes it: None (constant `dagger_prob`)
    unless its `steps` > 0."""
    sched = opts.dagger_schedule
    if not sched.steps:
        return None
    return int(sched.hold), int(sched.steps), float(sched.end)


def checkpoint_items(carry: Carry) -> dict:
    """The learner and the world as separate checkpoint items (evaluation reads only the first)."""
    world = dict(
        env_state=carry.env_state, obs=carry.obs, labels=carry.labels, prev_action=carry.prev_action
    )
    return {"train_state": carry.train_state, "world": world}


def carry_from_items(items: dict) -> Carry:
    return Carry(train_state=items["train_state"], **items["world"])


def summarise(metrics: dict) -> dict:
    """A chunk's ``[steps]`` metrics -> means (episode and success counts summed)."""
    out = {}
    for k, v in metrics.items():
        v = np.asarray(v)
        out[k] = float(v.sum()) if k in ("episodes_done", "success") else float(v.mean())
    return out


def algorithm(opts, world=None, learner=None) -> loop.Algorithm:
    """The imitation run of `config` as a `loop.Algorithm`.

    Args:
      config: a run config (experiments/configs/*.py, ``trainer = "imitation"``).
      world: ``(train_env, test_env, env_params)``, else `build.build_world(config)`.
      learner: ``(model, loss_fn, act_fn, weights)``, else `build.build_learner(config)`.

    Keys: ``PRNGKey(config.seed)`` splits into init, env reset and training keys; step i of
    training draws ``fold_in(k_train, i)``. Data parallel: the envs are split over the local
    devices and the learner replicated (the identity on one device).
    """
    opts = expect(opts, "algorithm")
    train_env, test_env, env_params = world or build.build_world(opts)
    model, loss_fn, act_fn, weights = learner or build.build_learner(opts)
    k_init, k_env, k_train = jax.random.split(jax.random.PRNGKey(opts.seed), 3)
    state = build.create_train_state(model, opts, k_init)
    mesh = parallel.data_mesh()
    parallel.check_divisible(opts.num_envs, mesh)
    carry = init_carry(train_env, env_params, state, k_env, opts.num_envs)

    def place(items: dict) -> Carry:
        c = carry_from_items(items)
        shard = lambda x: parallel.shard_batch_axis(x, mesh)
        return c.replace(
            train_state=parallel.replicate(c.train_state, mesh),
            env_state=shard(c.env_state),
            obs=shard(c.obs),
            labels=shard(c.labels),
            prev_action=shard(c.prev_action),
        )

    chunk_fn = make_chunk(opts, train_env, env_params, loss_fn, act_fn)

    def chunk(c: Carry, start: jax.Array):
        return chunk_fn(c, k_train, start, weights)

    def evaluate(c: Carry) -> list[dict]:
        n = opts.eval.episodes_during_training
        ev = evaluation.evaluate_policy(opts, test_env, env_params, c.train_state, act_fn, n)
        return [ev["overall"]]

    def finish(c: Carry, step: int, writers, summaries) -> dict:
        if not opts.eval.at_end:
            return {}
        out = writers[0].workdir / "eval"
        result = evaluation.final_evaluation(
            opts, test_env, env_params, c.train_state, act_fn, out, train_env=train_env
        )
        loop.write_eval(writers[0], step, result["learner"]["overall"])
        return result

    return loop.Algorithm(
        name=f"train {opts.model.variant}",
        carry=carry,
        chunk=chunk,
        to_items=checkpoint_items,
        from_items=place,
        summarise=summarise,
        postfix=lambda s: dict(loss=f"{s['loss']:.3f}", acc=f"{s.get('accuracy', 0):.2f}"),
        frames_per_step=opts.num_envs,
        evaluate=evaluate,
        finish=finish,
    )
