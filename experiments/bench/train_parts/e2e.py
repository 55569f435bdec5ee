"""The `train` suite's ``e2e`` part: frames/s of the real imitation chunk
(`imitation.make_train_chunk`: env stepping, rendering and the update in one ``lax.scan``), and
in the same run the env alone (the chunk with a null learner) and the model alone (the
config's train step on a fixed batch), as fractions of their sum.

A helper of `experiments/bench/train.py`, not a suite.
"""

from __future__ import annotations

import functools
import gc
import importlib
import time
from typing import Any

import jax
import jax.numpy as jnp

from experiments.bench import common
from experiments.bench.train_parts import common as tc
from experiments.bench.train_parts.ceilings import render_ops

__all__ = ["IMAGES_PER_CHUNK_STEP", "e2e_one", "e2e_part"]

#: Images `imitation.make_train_chunk` renders per env step: the step's observation and the
#: reset observation of the would-be new episode (vmapped reset, then select); goal views are
#: looked up in `NavEnv.goal_view_table`, rendered once per chunk build.
IMAGES_PER_CHUNK_STEP = 2


def _world(cfg):
    from neonav_jax.env import NavEnv
    from neonav_jax.options import decode
    from neonav_jax.train.build import build_bank

    opts = decode(cfg)
    return NavEnv(build_bank(opts.data, opts.data.train_split), opts.env), opts.env_params


def _null_learner():
    """A learner with one scalar parameter whose loss reads every batch field: the chunk then
    costs what the env costs (its outputs stay live through the carry and this loss)."""
    import optax

    from neonav_jax.train.state import TrainState

    state = TrainState.create(
        apply_fn=None, params={"w": jnp.zeros((), jnp.float32)}, batch_stats={}, tx=optax.sgd(0.0)
    )

    def loss_fn(params, batch_stats, batch, key, weights):
        touch = sum(jnp.mean(v.astype(jnp.float32)) for v in jax.tree.leaves(batch))
        return params["w"] * touch, ({}, batch_stats)

    return state, loss_fn


def _time_chunk(jit, train_chunk, carry, *, weights, steps, repeats, key):
    """Jit ``train_chunk`` (the carry donated), compile it and time it from ``carry``:
    ``(timing, compile_s, memory_analysis)``."""
    chunk = jit(train_chunk, donate_argnums=(0,))
    t = time.perf_counter()
    compiled = chunk.lower(carry, key, jnp.int32(0), weights).compile()
    compile_s = time.perf_counter() - t
    holder = {"carry": carry, "start": 0}

    def run():
        c, m = compiled(holder["carry"], key, jnp.int32(holder["start"]), weights)
        holder["carry"], holder["start"] = c, holder["start"] + steps
        jax.block_until_ready((c, m))

    timing = common.time_fn(run, warmup=1, repeats=repeats)
    return timing, compile_s, tc.memory_analysis(compiled)


def e2e_one(name: str, num_envs: int, args, world_cache: dict) -> dict[str, Any]:
    """One config at one number of envs: the chunk, the env alone (with and without the
    goal-view lookup), the model alone, and the shares of env and model. ``name`` is a config
    module, optionally with its compute precision: ``improved:bfloat16``."""
    from neonav_jax.train import imitation

    name, _, precision = name.partition(":")
    mod = importlib.import_module(f"experiments.configs.{name}").get_config()
    cfg = tc.config(mod.model.variant, precision or mod.precision, args, name=name)
    cfg.num_envs = num_envs
    steps = args.e2e_steps or (2 if args.quick else 20)
    repeats = args.repeats or (2 if args.quick else 3)
    wkey = repr(cfg.env.to_dict()) + repr(cfg.data.to_dict())
    if wkey not in world_cache:
        world_cache[wkey] = _world(cfg)
    env, env_params = world_cache[wkey]
    jit = tc.jit_for(args.quick)
    learner = tc.learner_for(cfg, args)
    _, model, loss_fn, act_fn, weights, _ = learner
    _, k_env, k_run = jax.random.split(jax.random.key(args.seed), 3)
    state = tc.init_state(learner, args)
    init_carry = jit(
        lambda s, k: imitation.init_carry(env, env_params, s, k, num_envs), static_argnums=()
    )
    make_chunk = functools.partial(imitation.make_train_chunk, env, env_params)
    timed = functools.partial(
        _time_chunk, jit, weights=weights, steps=steps, repeats=repeats, key=k_run
    )
    row: dict[str, Any] = {
        "config": name,
        "variant": cfg.model.variant,
        "precision": cfg.precision,
        "num_envs": num_envs,
        "steps_per_call": steps,
        "image_size": cfg.env.image_size,
        "scenes": env.bank.num_scenes,
        "max_boxes": env.bank.max_boxes,
        "images_rendered_per_env_step": IMAGES_PER_CHUNK_STEP,
    }
    with tc.matmul_precision(args):
        # The real chunk.
        carry = init_carry(state, k_env)
        first_batch = {
            "obs": carry.obs["rgb"],
            "goal": carry.obs["goal_rgb"],
            "prev_action": carry.prev_action,
            "action": imitation.expert_action(k_run, carry.labels),
            "labels": carry.labels,
            "next_obs": carry.obs["rgb"],
        }
        first_batch = jax.tree.map(jnp.copy, first_batch)
        t, c_s, mem = timed(make_chunk(loss_fn, act_fn, steps, dagger_prob=cfg.dagger_prob), carry)
        del carry
        row["e2e"] = {**t, "compile_s": c_s, "memory_analysis": mem}
        row["frames_per_s"] = num_envs * steps / t["median_s"]
        # The env alone: the same chunk, a null learner.
        null_state, null_loss = _null_learner()
        t, c_s, _ = timed(
            make_chunk(null_loss, None, steps, dagger_prob=0.0), init_carry(null_state, k_env)
        )
        row["env_only"] = {**t, "compile_s": c_s}
        # The same, rendering each new episode's goal view (goal_table=False: 3 images per
        # step), the peer of the goal-view lookup (docs/performance.md, optimisation 1).
        chunk = make_chunk(null_loss, None, steps, goal_table=False)
        t, c_s, _ = timed(chunk, init_carry(null_state, k_env))
        row["env_only_rendered_goal_views"] = {**t, "compile_s": c_s}
        row["goal_table_speedup_env_only"] = t["median_s"] / row["env_only"]["median_s"]
        # The model alone: the config's train step on a fixed batch, `steps` times per call.
        state = tc.init_state(learner, args)  # the chunk consumed the first one
        compiled, c_s, cached = tc.compile_step(learner, state, first_batch, args, k_run)
        keys = list(jax.random.split(k_run, steps))
        t, _, _ = tc.time_steps(compiled, state, first_batch, keys, weights, repeats)
        row["model_only"] = {**t, "compile_s": c_s, "compile_shared_with_step_part": cached}
    env_s, model_s = row["env_only"]["median_s"], row["model_only"]["median_s"]
    row["env_only_frames_per_s"] = num_envs * steps / env_s
    row["model_only_samples_per_s"] = num_envs * steps / model_s
    row["env_fraction"] = env_s / (env_s + model_s)
    row["model_fraction"] = model_s / (env_s + model_s)
    row["e2e_over_sum"] = row["e2e"]["median_s"] / (env_s + model_s)
    ro = render_ops(cfg.env.image_size, env.bank.max_boxes)
    row["render_ops_per_env_step"] = ro["ops_per_image"] * IMAGES_PER_CHUNK_STEP
    row["env_only_render_ops_per_s"] = row["render_ops_per_env_step"] * row["env_only_frames_per_s"]
    gc.collect()
    return row


def e2e_part(args, budget: tc.Budget) -> dict[str, Any]:
    """`e2e_one` for every ``--e2e-configs`` x ``--e2e-num-envs``, within the budget."""
    configs = [c for c in args.e2e_configs.split(",") if c]
    sizes = [int(s) for s in (args.e2e_num_envs or ("4" if args.quick else "256,1024")).split(",")]
    rows, cache = [], {}
    for n in sizes:  # every config at the first size before any at the next
        for name in configs:
            if not budget.allows("e2e"):
                rows.append({"config": name, "num_envs": n, **tc.skipped("e2e", budget)})
                continue
            with budget.item("e2e"):
                row = e2e_one(name, n, args, cache)
            rows.append(row)
            print(
                f"[train] e2e {name:9s} envs {n:6d}: {row['frames_per_s']:,.0f} frames/s; "
                f"env alone {row['env_only_frames_per_s']:,.0f}/s, model alone "
                f"{row['model_only_samples_per_s']:,.0f}/s, env {row['env_fraction']:.0%} of "
                f"the sum; goal-view lookup {row['goal_table_speedup_env_only']:.2f}x the "
                f"rendered goal views (env alone)  ({budget.elapsed():.0f} s)",
                flush=True,
            )
    return {"rows": rows}
