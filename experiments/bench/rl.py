"""The actor-critic baselines' update on this device, at the sizes the CPU reproduction trains.

    python -m experiments.benchmark rl [--baselines td_a3c,gla3c,lstm_nav,hausr] [--repeats 5]
    python -m experiments.benchmark rl --quick      # TD-A3C only, 3 repeats

For each baseline (its config with `experiments.configs.baselines.common.cpu`: 32x32 views,
the width-8 backbone, 16 envs) one A2C update (`rl.make_update`: the rollout of
``rl.rollout_length`` steps, GAE and the gradient step) is compiled twice in this process:
``unrolled``, the gradient step at the top level of the program (``grad_loop="unrolled"``,
what training runs on a CPU), and ``scan``, the same step inside the one-trip epoch and
minibatch scans (``grad_loop="scan"``, the form before the change and the GPU default).
Reported per baseline: milliseconds per update (median), frames/s (envs x rollout length per
update) and ``speedup_unrolled`` = scan_ms / unrolled_ms. Both forms give the same update (tested in
tests/train/test_rl.py); on XLA CPU a convolution's gradient inside a while body keeps a slow
layout (docs/performance.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import jax

from experiments.bench.common import time_fn
from neonav_jax.options import decode

ROOT = Path(__file__).resolve().parents[2]
BASELINES = ("td_a3c", "gla3c", "lstm_nav", "hausr")


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--baselines", default=",".join(BASELINES), help="comma-separated")
    parser.add_argument("--repeats", type=int, default=5, help="timed updates per form")


def measure(name: str, repeats: int) -> dict[str, Any]:
    from experiments.configs.baselines import common
    from neonav_jax.config import apply_overrides, load_config
    from neonav_jax.env import AutoReset
    from neonav_jax.train import build
    from neonav_jax.train.actor_critic import rl
    from neonav_jax.train.actor_critic import rollout as rl_rollout

    cfg = load_config(ROOT / "experiments" / "configs" / "baselines" / f"{name}.py")
    cfg = decode(apply_overrides(cfg, common.cpu(cfg)))  # the typed options from here on
    train_env, _, env_params = build.build_world(cfg)
    model = rl.build_model(cfg)
    views = train_env.goal_view_table(env_params)
    env = rl.WithRoomType(
        AutoReset(train_env, keep_final_obs=cfg.rl.bootstrap_truncated, goal_views=views)
    )
    key = jax.random.PRNGKey(0)
    state = rl.create_train_state(model, cfg.optimizer, key, rl.sample_obs(cfg))
    carry = rl_rollout.init_carry(env, env_params, model, state, key, cfg.num_envs)
    cur = build.curriculum_of(cfg)
    out: dict[str, Any] = {"num_envs": cfg.num_envs, "rollout_length": cfg.rl.rollout_length}
    frames = cfg.num_envs * cfg.rl.rollout_length
    for form in ("unrolled", "scan"):
        update = jax.jit(rl.make_update(cfg.rl, env, env_params, model, cur, grad_loop=form))
        compiled = update.lower(carry, key).compile()
        t = time_fn(lambda c=compiled: jax.block_until_ready(c(carry, key)), repeats=repeats)
        out[f"{form}_ms"] = t["median_s"] * 1e3
        out[f"{form}_frames_per_s"] = frames / t["median_s"]
    out["speedup_unrolled"] = out["scan_ms"] / out["unrolled_ms"]
    return out


def run(args) -> dict[str, Any]:
    names = ["td_a3c"] if args.quick else [n for n in args.baselines.split(",") if n]
    repeats = 3 if args.quick else args.repeats
    unknown = set(names) - set(BASELINES)
    if unknown:
        raise SystemExit(f"--baselines: unknown {sorted(unknown)} (known: {', '.join(BASELINES)})")
    out = {}
    for n in names:
        r = measure(n, repeats)
        print(
            f"[rl {n}] update of {r['num_envs']} envs x {r['rollout_length']} steps: unrolled "
            f"{r['unrolled_ms']:.0f} ms ({r['unrolled_frames_per_s']:.0f} frames/s), scanned "
            f"{r['scan_ms']:.0f} ms: x{r['speedup_unrolled']:.2f}",
            flush=True,
        )
        out[n] = r
    return out
