"""Run a sweep: `python -m experiments.sweep --config experiments/configs/sweeps/<name>.py`.

    python -m experiments.sweep --config experiments/configs/sweeps/seeds_weights.py \
        --workdir runs/sweep_seeds_weights [--config.base.total_steps=200 ...] [--force]

The numeric axes of the config (seeds, loss weights, learning rate) train together in one
compiled program per structural group (`neonav_jax.train.sweep`). Rerunning on an existing
workdir resumes every group from its latest checkpoint. Writes `W/summary.{md,json,csv}` and a
single-run workdir per run under `W/<group>/<run>/`. A bad key or value exits with status 2.
"""

from __future__ import annotations

import argparse
import sys

from experiments import multihost


def parse_args(argv: list[str] | None = None):
    parser = argparse.ArgumentParser(
        prog="python -m experiments.sweep",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--config", required=True, help="sweep config file with get_config()")
    parser.add_argument("--workdir", required=True, help="sweep folder (resumed if it exists)")
    parser.add_argument(
        "--force", action="store_true", help="start over in a workdir of another config"
    )
    multihost.add_args(parser)
    args, rest = parser.parse_known_args(argv)
    from neonav_jax.train.config import split_overrides

    return args, split_overrides(parser, rest)


def main(argv: list[str] | None = None) -> int:
    args, overrides = parse_args(argv)
    from neonav_jax.train.config import ConfigError, apply_overrides, load_config

    try:
        config = apply_overrides(load_config(args.config), overrides)
        from neonav_jax.train import sweep

        for group in sweep.group_names(config):
            sweep.expand_runs(config, group)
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
        sweep.run_sweep(config, args.workdir, force=args.force)
    except (trainer.WorkdirError, ConfigError, CheckpointError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
