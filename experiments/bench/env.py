"""Env steps per second with observations (RGB + depth + semantic, goal view), per renderer and
batch size, on the iTHOR bank.

    python -m experiments.benchmark env [--quick] [--batch-sizes 1024,4096] [--renderers fused]

One measurement is a jitted `lax.scan` of `--steps` steps of B vmapped envs taking uniform
random actions; the observations are reduced into the scan's carry so nothing is optimised
away. Two modes: ``step`` (NavEnv.step: one image per env step) and ``auto_reset`` (the
AutoReset wrapper: the goal view of a would-be new episode is rendered every step too) and
``auto_reset_table`` (AutoReset looking goal views up in `NavEnv.goal_view_table`, rendered
once before the timed calls: one image per step again).
"""

from __future__ import annotations

import argparse
from typing import Any

import jax
import jax.numpy as jnp

from experiments.bench import common

QUICK_SIZES = (1, 16, 64)
FULL_SIZES = (256, 1024, 4096, 16384)
QUICK_MJX_SIZES = (1, 16)
FULL_MJX_SIZES = (64, 256, 1024)


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--batch-sizes", default=None, help="comma-separated, fused renderer")
    parser.add_argument("--mjx-batch-sizes", default=None, help="comma-separated, mjx renderer")
    parser.add_argument("--renderers", default="fused,mjx")
    parser.add_argument("--modes", default="step,auto_reset,auto_reset_table")
    parser.add_argument("--steps", type=int, default=None, help="env steps per timed call")
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--split", default="all", choices=["train", "test", "all"])
    parser.add_argument("--repeats", type=int, default=3)


def _sizes(text: str | None, default: tuple[int, ...]) -> list[int]:
    return [int(s) for s in text.split(",")] if text else list(default)


def _rollout_fn(env, batch: int, steps: int, mode: str):
    from neonav_jax.env import AutoReset

    params = env.default_params
    if mode == "step":
        world = env
    elif mode == "auto_reset":
        world = AutoReset(env)
    elif mode == "auto_reset_table":
        world = AutoReset(env, goal_views=env.goal_view_table(params))
    else:
        raise SystemExit(f"unknown --modes entry {mode!r}: step, auto_reset, auto_reset_table")

    def run(key):
        k0, k1 = jax.random.split(key)
        _, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k0, batch), params)
        step = jax.vmap(world.step, in_axes=(0, 0, 0, None))

        def body(carry, k):
            state, acc = carry
            ka, ks = jax.random.split(k)
            action = jax.random.randint(ka, (batch,), 0, 7, jnp.int32)
            obs, state, reward, *_ = step(jax.random.split(ks, batch), state, action, params)
            acc = acc + jnp.sum(obs["depth"][:, 0]) + jnp.sum(obs["rgb"][:, 0].astype(jnp.float32))
            acc = acc + jnp.sum(obs["goal_rgb"][:, 0, 0].astype(jnp.float32)) + jnp.sum(reward)
            return (state, acc), None

        (state, acc), _ = jax.lax.scan(body, (state, jnp.float32(0)), jax.random.split(k1, steps))
        return acc + jnp.sum(state.time)

    return jax.jit(run)


def run(args: Any) -> dict:
    from neonav_jax.env import EnvConfig, NavEnv
    from neonav_jax.scenes.compile import compile_bank
    from neonav_jax.scenes.ithor import load_ithor

    quick = getattr(args, "quick", False)
    steps = args.steps or (10 if quick else 100)
    bank = compile_bank(load_ithor(args.split))
    results = []
    for renderer in args.renderers.split(","):
        if renderer == "fused":
            sizes = _sizes(args.batch_sizes, QUICK_SIZES if quick else FULL_SIZES)
        else:
            sizes = _sizes(args.mjx_batch_sizes, QUICK_MJX_SIZES if quick else FULL_MJX_SIZES)
        env = NavEnv(bank, EnvConfig(renderer=renderer, image_size=args.image_size))
        for mode in args.modes.split(","):
            for b in sizes:
                fn = _rollout_fn(env, b, steps, mode)
                key = jax.random.key(0)
                try:
                    t = common.time_fn(
                        lambda fn=fn, key=key: jax.block_until_ready(fn(key)),
                        warmup=1,
                        repeats=args.repeats,
                    )
                except Exception as e:  # noqa: BLE001 (an OOM at one size keeps the others)
                    if "RESOURCE_EXHAUSTED" not in str(e) and "out of memory" not in str(e):
                        raise
                    results.append({"renderer": renderer, "mode": mode, "batch": b, "oom": True})
                    print(f"[env] {renderer:5s} {mode:10s} batch {b:6d}: out of memory")
                    continue
                row = {
                    "renderer": renderer,
                    "mode": mode,
                    "batch": b,
                    "steps": steps,
                    "image_size": args.image_size,
                    "median_s": t["median_s"],
                    "env_steps_per_s": b * steps / t["median_s"],
                }
                results.append(row)
                print(
                    f"[env] {renderer:5s} {mode:10s} batch {b:6d}: "
                    f"{row['env_steps_per_s']:12,.0f} env steps/s ({args.image_size}x"
                    f"{args.image_size} RGB+depth, {jax.devices()[0].device_kind})",
                    flush=True,
                )
    best = {}
    for r in results:
        if r.get("oom"):
            continue
        k = f"{r['renderer']}/{r['mode']}"
        best[k] = max(best.get(k, 0.0), r["env_steps_per_s"])
    return {
        "device": jax.devices()[0].device_kind,
        "scenes": bank.num_scenes,
        "max_boxes": bank.max_boxes,
        "rows": results,
        "best_env_steps_per_s": best,
    }
