"""The random-walk row of the paper's tables, from the command line:

    python -m neonav_jax.evaluate --policy random --split test --episodes 1000

Episodes and tables themselves are `neonav_jax.rollouts`; a trained run folder is evaluated
by `python -m experiments.evaluate --workdir W`.
"""

from __future__ import annotations

import argparse
import json
import sys

import jax

from neonav_jax.env import EnvConfig, NavEnv
from neonav_jax.rollouts import make_random_policy, run_episodes, summary_tables
from neonav_jax.scenes.compile import compile_bank
from neonav_jax.scenes.ithor import SPLITS, load_ithor

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m neonav_jax.evaluate",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--policy", choices=["random", "random_no_stop"], default="random")
    p.add_argument("--split", choices=SPLITS, default="test")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--max-steps", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--renderer", choices=["fused", "mjx"], default="fused")
    p.add_argument("--image-size", type=int, default=64)
    p.add_argument(
        "--success-on-arrival",
        action="store_true",
        help="the no-stop variant: reaching the goal region ends the episode",
    )
    p.add_argument("--out", default=None, help="write the tables as JSON here")
    a = p.parse_args(argv)
    bank = compile_bank(load_ithor(a.split))
    env = NavEnv(
        bank,
        EnvConfig(
            renderer=a.renderer, image_size=a.image_size, success_on_arrival=a.success_on_arrival
        ),
    )
    params = env.default_params.replace(max_steps=a.max_steps)
    policy = make_random_policy(include_stop=a.policy == "random")
    records = run_episodes(env, params, policy, jax.random.key(a.seed), a.episodes)
    tables = summary_tables(records, bank)
    print(
        f"{a.policy} policy, {a.split} split ({bank.num_scenes} rooms), {a.episodes} episodes,"
        f" max {a.max_steps} steps, seed {a.seed}, success "
        f"{'on arrival' if a.success_on_arrival else 'on Stop'}, "
        f"{jax.devices()[0].device_kind}:\n"
    )
    print(tables["markdown"])
    if a.out:
        with open(a.out, "w") as f:
            json.dump({k: v for k, v in tables.items()}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
