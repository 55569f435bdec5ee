"""The random-walk row of the paper's tables, from the command line, on the learner's episodes:

    python -m neonav_jax.evaluate --policy random --split test --episodes 1000
    python -m neonav_jax.evaluate --config experiments/configs/tiny.py

The walk runs the episodes a learner's final table runs (`train.evaluation.final_evaluation`):
those drawn from ``PRNGKey(eval.seed)`` with the evaluation's env params. Without `--config`
the draw is the configs' (experiments/configs/base.py, `default.py`): `EVAL_SEED`, the test
rooms, 1000 episodes within 100 steps, the default `EnvConfig` and start distances; with
`--config FILE` that config's (its ``data``, ``env``, ``env_params`` and ``eval`` keys). A flag
given explicitly overrides the config's value (`--seed` then draws other episodes).

Episodes and tables themselves are `neonav_jax.rollouts`; a trained run folder is evaluated
by `python -m experiments.evaluate --workdir W`.
"""

from __future__ import annotations

import dataclasses
import json
import sys

import jax

from neonav_jax.cli import Parser
from neonav_jax.config import ConfigError, load_config
from neonav_jax.env import EnvConfig, EnvParams, NavEnv
from neonav_jax.evaluation import eval_params
from neonav_jax.options import decode
from neonav_jax.rollouts import make_random_policy, records_to_json, run_episodes, summary_tables
from neonav_jax.scenes.compile import compile_bank
from neonav_jax.scenes.ithor import SPLITS, load_ithor
from neonav_jax.train import build

__all__ = ["EVAL_SEED", "main", "random_walk_world"]

#: The configs' ``eval.seed`` (experiments/configs/base.py): the key of the learner's
#: evaluation episodes (tests/env/test_random_walk_episodes.py holds the two together).
EVAL_SEED = 1234
EPISODES, MAX_STEPS = 1000, 100  # default.py's eval.episodes and eval.max_steps


def random_walk_world(
    config_file: str | None = None,
    split: str | None = None,
    episodes: int | None = None,
    max_steps: int | None = None,
    seed: int | None = None,
    renderer: str | None = None,
    image_size: int | None = None,
    success_on_arrival: bool | None = None,
):
    """``(env, params, seed, episodes, split)`` of the learner's evaluation draw (its key:
    ``jax.random.PRNGKey(seed)``): from
    `config_file` when given (its ``data``, ``env``, ``env_params`` and ``eval`` keys), else
    the configs' defaults (module docstring); each argument given overrides (`renderer` and
    `image_size` change no episode)."""
    if config_file is not None:
        opts = decode(load_config(config_file))
        split = split or opts.data.test_split
        env_cfg = dataclasses.asdict(opts.env)
        bank = build.build_bank(opts.data, split, opts.seed)
        params = eval_params(opts, opts.env_params, max_steps)
        episodes = int(episodes or opts.eval.episodes)
        seed = opts.eval.seed if seed is None else seed
    else:
        split = split or "test"
        env_cfg = {}
        bank = compile_bank(load_ithor(split))
        params = EnvParams(max_steps=int(max_steps or MAX_STEPS))
        episodes = int(episodes or EPISODES)
        seed = EVAL_SEED if seed is None else seed
    given = dict(renderer=renderer, image_size=image_size, success_on_arrival=success_on_arrival)
    env_cfg.update({k: v for k, v in given.items() if v is not None})
    env = NavEnv(bank, EnvConfig(**env_cfg))
    return env, params, int(seed), episodes, split


def main(argv: list[str] | None = None) -> int:
    p = Parser(prog="python -m neonav_jax.evaluate", description=__doc__)
    p.add_argument("--policy", choices=["random", "random_no_stop"], default="random")
    p.add_argument("--config", default=None, help="the episodes of this config's evaluation")
    p.add_argument("--split", choices=SPLITS, default=None, help="default: test")
    p.add_argument("--episodes", type=int, default=None, help=f"default: {EPISODES}")
    p.add_argument("--max-steps", type=int, default=None, help=f"default: {MAX_STEPS}")
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help=f"the episodes' key (default: the learner's, eval.seed = {EVAL_SEED})",
    )
    p.add_argument("--renderer", choices=["fused", "mjx"], default=None)
    p.add_argument("--image-size", type=int, default=None, help="default: 64")
    p.add_argument(
        "--success-on-arrival",
        action="store_true",
        default=None,
        help="the no-stop variant: reaching the goal region ends the episode",
    )
    p.add_argument("--out", default=None, help="write the tables as JSON here")
    p.add_argument("--records", default=None, help="write the per-episode records here (JSON)")
    a = p.parse_args(argv)
    try:
        env, params, seed, episodes, split = random_walk_world(
            a.config,
            a.split,
            a.episodes,
            a.max_steps,
            a.seed,
            a.renderer,
            a.image_size,
            a.success_on_arrival,
        )
    except (ConfigError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    policy = make_random_policy(include_stop=a.policy == "random")
    records = run_episodes(env, params, policy, jax.random.PRNGKey(seed), episodes)
    tables = summary_tables(records, env.bank)
    arrival = env.config.success_on_arrival
    print(
        f"{a.policy} policy, {split} split ({env.bank.num_scenes} rooms), {episodes} episodes,"
        f" max {params.max_steps} steps, seed {seed}, success "
        f"{'on arrival' if arrival else 'on Stop'}, "
        f"{jax.devices()[0].device_kind}:\n"
    )
    print(tables["markdown"])
    if a.out:
        with open(a.out, "w") as f:
            json.dump({k: v for k, v in tables.items()}, f, indent=2)
    if a.records:
        with open(a.records, "w") as f:
            json.dump(records_to_json(records, env.bank), f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
