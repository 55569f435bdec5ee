"""Write the episodes a config's evaluation runs as an episode file (`neonav_jax.env.episodes`):

    python -m experiments.make_episodes --config experiments/configs/default.py \
        --split test --out experiments/episodes/test.json [--config.KEY=VALUE ...]

The episodes are those the final evaluation of a run of this config draws on `--split`
(default ``data.test_split``): ``eval.episodes`` of them (or `--episodes`) from
``PRNGKey(eval.seed)`` with the evaluation's env params, in the rooms of ``data`` and the
env of ``env`` (`train.evaluation.evaluation_episodes`). Per episode the file holds the
room, the target, the start and goal poses and the start's geodesic length in the expert's
actions and in metres; ``meta`` holds the draw's settings and this command line.
`python -m experiments.evaluate --workdir W --episodes-file FILE` runs a run on them.
"""

from __future__ import annotations

import shlex
import sys

from neonav_jax.cli import Parser
from neonav_jax.options import decode


def main(argv: list[str] | None = None) -> int:
    p = Parser(prog="python -m experiments.make_episodes", description=__doc__)
    p.add_argument("--config", required=True, help="the config whose evaluation draws them")
    p.add_argument("--split", default=None, help="default: the config's data.test_split")
    p.add_argument("--episodes", type=int, default=None, help="default: config.eval.episodes")
    p.add_argument("--out", required=True, help="the episode file to write (JSON)")
    from neonav_jax.config import ConfigError, apply_overrides, load_config, split_overrides

    args, rest = p.parse_known_args(argv)
    overrides = split_overrides(p, rest)
    if args.episodes is not None and args.episodes <= 0:
        p.error(f"--episodes must be positive; got {args.episodes}")
    try:
        config = apply_overrides(load_config(args.config), overrides)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2

    from neonav_jax import evaluation
    from neonav_jax.env import EnvConfig, EnvParams, NavEnv, episodes
    from neonav_jax.scenes.ithor import SPLITS
    from neonav_jax.train import build

    split = args.split or config.data.test_split
    if split not in SPLITS:
        print(f"error: --split {split!r}: one of {', '.join(SPLITS)}", file=sys.stderr)
        return 2
    env = NavEnv(
        build.build_bank(decode(config).data, split, config.seed), EnvConfig(**config.env.to_dict())
    )
    env_params = EnvParams(**config.env_params.to_dict())
    drawn = evaluation.evaluation_episodes(decode(config), env, env_params, args.episodes)
    params = evaluation.eval_params(decode(config), env_params)
    command = shlex.join(["python", "-m", "experiments.make_episodes", *(argv or sys.argv[1:])])
    meta = {
        "split": split,
        "seed": int(config.eval.seed),
        "key": "jax.random.PRNGKey(seed): rollouts.draw_episodes, as the final evaluation",
        "config": args.config,
        "overrides": overrides,
        "min_start_distance": int(params.min_start_distance),
        "max_start_distance": int(params.max_start_distance),
        "rooms": list(env.bank.scene_names),
        "command": command,
    }
    path = episodes.write(args.out, episodes.document(env, drawn, meta))
    print(f"wrote {path}: {drawn.size} episodes in {env.bank.num_scenes} {split} rooms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
