"""An outside trainer on the world: rejax's PPO, unmodified, through the gymnax adapter.

    python -m experiments.gymnax_ppo [--room-types bathroom] [--scenes-per-type 1]
        [--image-size 16] [--max-start-distance 4] [--max-steps 30] [--timesteps 200000]
        [--episodes 1000] [--seed 0] [--out ppo.json]

`rejax.PPO.create(env=GymnaxNavEnv, env_params=GymnaxParams, ...)` and `jax.jit(algo.train)`
as rejax's README shows them (its MLP actor-critic over the flattened ``[S, S, 6]`` uint8
observation, its running observation normalisation); nothing of the trainer is changed. Then
the trained policy (acting as rejax's `make_act` does: sampling from the actor) and the random
walk run on the same episodes of the same rooms (`neonav_jax.rollouts.run_episodes`, one
reset key), and their SR / SPL are printed (the project's metrics, `rollouts.summary_tables`).
docs/gymnax.md has the measured run.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp

from experiments.cli import Parser
from neonav_jax import rollouts
from neonav_jax.env import gymnax_env

__all__ = [
    "build_env",
    "make_algo",
    "train",
    "evaluate_policies",
    "Trained",
    "train_and_evaluate",
    "summary",
    "run",
    "main",
]


def build_env(args: argparse.Namespace):
    """``(env, params)``: the adapter over `args`' rooms (`gymnax_env.make`)."""
    return gymnax_env.make(
        split=args.split,
        room_types=tuple(args.room_types.split(",")) if args.room_types else None,
        scenes_per_type=args.scenes_per_type,
        image_size=args.image_size,
        max_steps=args.max_steps,
        max_start_distance=args.max_start_distance,
    )


def make_algo(env, params, args: argparse.Namespace):
    """rejax's PPO over the adapter, its own networks and training loop."""
    from rejax import PPO

    return PPO.create(
        env=env,
        env_params=params,
        total_timesteps=args.timesteps,
        eval_freq=args.eval_freq,
        num_envs=args.num_envs,
        num_steps=args.num_steps,
        num_epochs=args.epochs,
        num_minibatches=args.minibatches,
        learning_rate=args.lr,
        max_grad_norm=0.5,
        gamma=args.gamma,
        gae_lambda=0.95,
        clip_eps=0.2,
        ent_coef=args.ent_coef,
        vf_coef=0.5,
        normalize_observations=True,
        agent_kwargs={"hidden_layer_sizes": (args.hidden,) * 2, "activation": "tanh"},
    )


def train(algo, seed: int):
    """``(train_state, (lengths, returns) [E, 128], seconds)``: `jax.jit(algo.train)` and its
    wall time, compilation included (rejax evaluates 128 episodes every ``eval_freq``)."""
    t0 = time.perf_counter()
    ts, evaluation = jax.block_until_ready(jax.jit(algo.train)(jax.random.key(seed)))
    return ts, evaluation, time.perf_counter() - t0


def evaluate_policies(env, params, algo, ts, episodes: int, seed: int) -> dict[str, Any]:
    """The trained policy and the random walk on the same `episodes` (one reset key), in the
    world without auto-reset (`rollouts.run_episodes`): ``{name: summary_tables(...)}``."""
    act = jax.vmap(algo.make_act(ts))

    def ppo_policy(policy_state, obs, prev_action, key):
        keys = jax.random.split(key, prev_action.shape[0])
        action = act(gymnax_env.stack_obs(obs["rgb"], obs["goal_rgb"]), keys)
        return action.astype(jnp.int32), policy_state

    nav, nav_params = env.nav, env.nav_params(params)
    key = jax.random.key(seed + 1)
    out = {}
    for name, policy in (("ppo (rejax)", ppo_policy), ("random walk", rollouts.random_policy)):
        records = rollouts.run_episodes(nav, nav_params, policy, key, episodes)
        out[name] = rollouts.summary_tables(records, nav.bank)
    return out


@dataclass
class Trained:
    """rejax's trained PPO and its evaluation beside the random walk (`train_and_evaluate`)."""

    env: Any
    params: Any
    algo: Any
    train_state: Any
    returns: Any  # [E, 128] rejax's own evaluation returns, every eval_freq
    seconds: float  # jit(algo.train) wall time, compilation included
    tables: dict[str, Any]  # {"ppo (rejax)", "random walk"} -> summary_tables


def train_and_evaluate(args: argparse.Namespace) -> Trained:
    """Build, train, evaluate (`experiments.peer_ppo` trains ours beside this)."""
    env, params = build_env(args)
    algo = make_algo(env, params, args)
    ts, (_, returns), seconds = train(algo, args.seed)
    tables = evaluate_policies(env, params, algo, ts, args.episodes, args.seed)
    return Trained(env, params, algo, ts, returns, seconds, tables)


def summary(args: argparse.Namespace, t: Trained) -> dict[str, Any]:
    """The numbers `main` prints (and writes with ``--out``)."""
    steps = int(t.train_state.global_step)
    return {
        "rooms": list(t.env.nav.bank.scene_names),
        "image_size": args.image_size,
        "max_steps": args.max_steps,
        "max_start_distance": args.max_start_distance,
        "timesteps": steps,
        "train_seconds": t.seconds,
        "env_steps_per_s": steps / t.seconds,
        "device": jax.devices()[0].device_kind,
        "rejax_eval_return": [float(r) for r in t.returns.mean(-1)],
        "episodes": args.episodes,
        **{
            k: {name: tab["overall"][k] for name, tab in t.tables.items()}
            for k in ("sr", "spl", "collision_rate", "path_length")
        },
    }


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Build, train, evaluate; returns the numbers `main` prints."""
    return summary(args, train_and_evaluate(args))


def parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m experiments.gymnax_ppo", description=__doc__)
    p.add_argument("--split", default="train", choices=("train", "test", "all", "fit", "val"))
    p.add_argument("--room-types", default="bathroom", help="comma-separated ('': all four)")
    p.add_argument("--scenes-per-type", type=int, default=1, help="first N rooms per type")
    p.add_argument("--image-size", type=int, default=16)
    p.add_argument("--max-steps", type=int, default=30, help="episode limit (actions)")
    p.add_argument("--max-start-distance", type=int, default=4, help="actions to the goal")
    p.add_argument("--timesteps", type=int, default=200_000, help="env steps of training")
    p.add_argument("--eval-freq", type=int, default=50_000, help="rejax's evaluation period")
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--num-steps", type=int, default=32, help="rollout length per update")
    p.add_argument("--epochs", type=int, default=4)
    p.add_argument("--minibatches", type=int, default=8)
    p.add_argument("--lr", type=float, default=5e-4)
    p.add_argument("--gamma", type=float, default=0.97)
    p.add_argument("--ent-coef", type=float, default=0.01)
    p.add_argument("--hidden", type=int, default=256, help="width of the two MLP layers")
    p.add_argument("--episodes", type=int, default=1000, help="evaluation episodes")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="write the numbers as JSON here")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    r = run(args)
    print(
        f"rejax PPO on {', '.join(r['rooms'])} ({r['image_size']}x{r['image_size']} views, "
        f"starts <= {r['max_start_distance']} actions from the goal, max {r['max_steps']} "
        f"steps, {r['device']}): {r['timesteps']:,} env steps in {r['train_seconds']:.1f} s "
        f"({r['env_steps_per_s']:,.0f} env steps/s, compilation included)"
    )
    print(
        "rejax's own evaluation (mean return of 128 episodes): "
        + ", ".join(f"{v:.2f}" for v in r["rejax_eval_return"])
    )
    print(f"\nSame {r['episodes']} episodes for both policies:\n")
    print("| policy | SR % | SPL % | collision % | path length (actions) |")
    print("|---|---:|---:|---:|---:|")
    for name in r["sr"]:
        print(
            f"| {name} | {100 * r['sr'][name]:.1f} | {100 * r['spl'][name]:.1f} | "
            f"{100 * r['collision_rate'][name]:.1f} | {r['path_length'][name]:.2f} |"
        )
    if args.out:
        with open(args.out, "w") as f:
            json.dump(r, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
