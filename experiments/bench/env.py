"""Env steps per second with observations (RGB + depth + semantic, goal view), per renderer and
batch size, on the iTHOR bank.

    python -m experiments.benchmark env [--quick] [--batch-sizes 1024,4096] [--renderers fused]

One measurement is a jitted `lax.scan` of `--steps` steps of B vmapped envs taking uniform
random actions; the observations are reduced into the scan's carry so nothing is optimised
away. Two modes: ``step`` (NavEnv.step: one image per env step) and ``auto_reset`` (the
AutoReset wrapper: the goal view of a would-be new episode is rendered every step too) and
``auto_reset_table`` (AutoReset looking goal views up in `NavEnv.goal_view_table`, rendered
once before the timed calls: one image per step again).

A peer, timed the same way in the same run (``--peers navix``, the default): Navix's
grid-world navigation (`navix`, MiniGrid in JAX; ``Navix-Empty-Random-8x8-v0``: reach the goal
square from a random start) with RGB observations, the full 64x64 grid image (``rgb``) and the
56x56 first-person crop (``rgb_first_person``), at the fused renderer's batch sizes. Navix's
`step` auto-resets (a `lax.cond`, a select under vmap), so its rows compare with
``auto_reset_table``; ``ratios`` in the JSON divide the fused rows by Navix's at each batch
size. Without navix installed the row says ``"skipped": "navix not installed"``.
"""

from __future__ import annotations

import argparse
import importlib.util
from typing import Any

import jax
import jax.numpy as jnp

from experiments.bench import common

QUICK_SIZES = (1, 16, 64)
FULL_SIZES = (256, 1024, 4096, 16384)
QUICK_MJX_SIZES = (1, 16)
FULL_MJX_SIZES = (64, 256, 1024)
NAVIX_ENV = "Navix-Empty-Random-8x8-v0"


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--batch-sizes", default=None, help="comma-separated, fused renderer")
    parser.add_argument("--mjx-batch-sizes", default=None, help="comma-separated, mjx renderer")
    parser.add_argument("--renderers", default="fused,mjx")
    parser.add_argument("--modes", default="step,auto_reset,auto_reset_table")
    parser.add_argument("--steps", type=int, default=None, help="env steps per timed call")
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--split", default="all", choices=("train", "test", "all", "fit", "val"))
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--peers", default="navix", help="'navix' or '' (none)")
    parser.add_argument("--navix-env", default=NAVIX_ENV)
    parser.add_argument("--navix-obs", default="rgb,rgb_first_person", help="navix.observations")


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


def _navix_rollout_fn(env, batch: int, steps: int):
    """The same measurement for a Navix env: B vmapped envs, uniform random actions, `steps`
    steps of `env.step` (which auto-resets) in a jitted scan, observations reduced into the
    carry."""
    n_actions = len(env.action_set)

    def run(key):
        k0, k1 = jax.random.split(key)
        timestep = jax.vmap(env.reset)(jax.random.split(k0, batch))

        def body(carry, k):
            timestep, acc = carry
            action = jax.random.randint(k, (batch,), 0, n_actions, jnp.int32)
            timestep = jax.vmap(env.step)(timestep, action)
            obs = timestep.observation
            acc = acc + jnp.sum(obs[:, 0].astype(jnp.float32)) + jnp.sum(timestep.reward)
            return (timestep, acc), None

        (timestep, acc), _ = jax.lax.scan(
            body, (timestep, jnp.float32(0)), jax.random.split(k1, steps)
        )
        return acc + jnp.sum(timestep.t)

    return jax.jit(run)


def _time_rows(make_fn, sizes, steps: int, repeats: int, row: dict, label: str) -> list[dict]:
    """One row per batch size: median seconds of a call and env steps per second."""
    rows = []
    for b in sizes:
        fn = make_fn(b)
        key = jax.random.key(0)
        t = common.time_fn(
            lambda fn=fn, key=key: jax.block_until_ready(fn(key)), warmup=1, repeats=repeats
        )
        r = dict(row, batch=b, steps=steps, median_s=t["median_s"])
        r["env_steps_per_s"] = b * steps / t["median_s"]
        rows.append(r)
        print(f"[env] {label} batch {b:6d}: {r['env_steps_per_s']:12,.0f} env steps/s", flush=True)
    return rows


def navix_rows(args: Any, sizes: list[int], steps: int) -> list[dict]:
    """Navix's rows (`_navix_rollout_fn`), or one row saying why there are none."""
    if importlib.util.find_spec("navix") is None:
        print("[env] navix: skipped (navix not installed; pip install 'neonav-jax[gymnax]')")
        return [{"renderer": "navix", "skipped": "navix not installed"}]
    from importlib.metadata import version

    import navix as nx

    rows = []
    for obs_name in args.navix_obs.split(","):
        env = nx.make(args.navix_env, observation_fn=getattr(nx.observations, obs_name))
        shape = tuple(int(d) for d in env.reset(jax.random.key(0)).observation.shape)
        row = {
            "renderer": "navix",
            "mode": obs_name,
            "env": args.navix_env,
            "navix_version": version("navix"),
            "observation": f"{'x'.join(map(str, shape))} uint8",
        }
        label = f"navix {obs_name} ({row['observation']}, {jax.devices()[0].device_kind})"
        rows += _time_rows(
            lambda b, env=env: _navix_rollout_fn(env, b, steps),
            sizes,
            steps,
            args.repeats,
            row,
            label,
        )
    return rows


def ratios(rows: list[dict]) -> dict[str, dict[str, float]]:
    """``{"<fused mode> / navix <obs>": {batch: ratio}}``: our env steps/s over Navix's at
    the same batch size (below 1: Navix is faster)."""
    ok = [r for r in rows if "env_steps_per_s" in r]
    out: dict[str, dict[str, float]] = {}
    for ours in (r for r in ok if r["renderer"] == "fused"):
        for peer in (r for r in ok if r["renderer"] == "navix" and r["batch"] == ours["batch"]):
            key = f"fused {ours['mode']} / navix {peer['mode']}"
            out.setdefault(key, {})[str(ours["batch"])] = (
                ours["env_steps_per_s"] / peer["env_steps_per_s"]
            )
    return out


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
    if "navix" in getattr(args, "peers", "navix").split(","):
        results += navix_rows(
            args, _sizes(args.batch_sizes, QUICK_SIZES if quick else FULL_SIZES), steps
        )
    best = {}
    for r in results:
        if r.get("oom") or "env_steps_per_s" not in r:
            continue
        k = f"{r['renderer']}/{r['mode']}"
        best[k] = max(best.get(k, 0.0), r["env_steps_per_s"])
    return {
        "device": jax.devices()[0].device_kind,
        "scenes": bank.num_scenes,
        "max_boxes": bank.max_boxes,
        "rows": results,
        "best_env_steps_per_s": best,
        "ratios": ratios(results),
    }
