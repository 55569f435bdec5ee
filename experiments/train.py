"""Train any variant: `python -m experiments.train --config experiments/configs/<name>.py`.

    python -m experiments.train --config experiments/configs/default.py --workdir runs/default \
        [--config.num_envs=64 --config.optimizer.learning_rate=3e-4 ...] [--force]

Rerunning on an existing workdir resumes from its latest checkpoint. A bad config key or value
exits with status 2 and one line naming the key.
"""

from __future__ import annotations

import argparse
import sys

from experiments import multihost


def parse_args(argv: list[str] | None = None):
    parser = argparse.ArgumentParser(
        prog="python -m experiments.train",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--config", required=True, help="config file with get_config()")
    parser.add_argument("--workdir", required=True, help="run folder (resumed if it exists)")
    parser.add_argument(
        "--force",
        action="store_true",
        help="use a workdir made by another config (its checkpoints are ignored)",
    )
    multihost.add_args(parser)
    args, rest = parser.parse_known_args(argv)
    from neonav_jax.train.config import split_overrides

    return args, split_overrides(parser, rest)


def main(argv: list[str] | None = None) -> int:
    args, overrides = parse_args(argv)
    from neonav_jax.train.config import ConfigError, apply_overrides, load_config, validate

    try:
        config = validate(apply_overrides(load_config(args.config), overrides))
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if multihost.initialize(args):
        return 2
    from neonav_jax.train import trainer
    from neonav_jax.train.cache import enable_compilation_cache
    from neonav_jax.train.checkpoint import CheckpointError

    enable_compilation_cache()

    try:
        if config.trainer in ("rl", "none"):  # the paper's baselines (actor-critic, random walk)
            from neonav_jax.train.baselines import train_and_evaluate_rl

            train_and_evaluate_rl(config, args.workdir, force=args.force)
        else:
            trainer.train_and_evaluate(config, args.workdir, force=args.force)
    except (trainer.WorkdirError, ConfigError, CheckpointError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except trainer.NonFiniteError as e:
        print(f"error: {e}", file=sys.stderr)
        return 3
    return 0


if __name__ == "__main__":
    sys.exit(main())
