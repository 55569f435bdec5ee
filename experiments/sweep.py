"""Run a sweep: `python -m experiments.sweep --config experiments/configs/sweeps/<name>.py`.

    python -m experiments.sweep --config experiments/configs/sweeps/seeds_weights.py \
        --workdir runs/sweep_seeds_weights [--config.base.total_steps=200 ...] [--force]
        [--groups neonav,improved]

The numeric axes of the config (seeds, loss weights, learning rate) train together in one
compiled program per structural group (`neonav_jax.train.sweeps.sweep`). Rerunning on an existing
workdir resumes every group from its latest checkpoint. Writes `W/summary.{md,json,csv}` and a
single-run workdir per run under `W/<group>/<run>/`. A bad key or value exits with status 2.
`--groups` trains only the named groups: processes of one group each, each with its own
workdir, can share one GPU (`experiments.reproduce --results` reads them all).
"""

from __future__ import annotations

import sys

from experiments import cli


def _add_args(parser) -> None:
    parser.add_argument(
        "--groups", default="", help="comma-separated groups to train (default: every group)"
    )


def _checked(groups: str):
    def check(config):
        from neonav_jax.train.sweeps.config import expand_runs, group_names, select_groups

        if groups:
            config = select_groups(config, [g for g in groups.split(",") if g])
        for group in group_names(config):
            expand_runs(config, group)
        return config

    return check


def main(argv: list[str] | None = None) -> int:
    args, overrides = cli.parse(
        "python -m experiments.sweep", __doc__, argv, what="sweep", add_args=_add_args
    )
    config = cli.load(args, overrides, _checked(args.groups))
    if config is None:
        return 2
    from neonav_jax.train.sweeps import sweep

    return cli.run(args, lambda: sweep.run_sweep(config, args.workdir, force=args.force))


if __name__ == "__main__":
    sys.exit(main())
