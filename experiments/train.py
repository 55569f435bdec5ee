"""Train any variant: `python -m experiments.train --config experiments/configs/<name>.py`.

    python -m experiments.train --config experiments/configs/default.py --workdir runs/default \
        [--config.num_envs=64 --config.optimizer.learning_rate=3e-4 ...] [--force]

Rerunning on an existing workdir resumes from its latest checkpoint. A bad config key or value
exits with status 2 and one line naming the key.
"""

from __future__ import annotations

import sys

from experiments import cli


def main(argv: list[str] | None = None) -> int:
    args, overrides = cli.parse("python -m experiments.train", __doc__, argv)
    from neonav_jax.config import validate
    from neonav_jax.options import decode

    def check(config):  # an unknown key or a wrong type: one line, before anything is built
        decode(validate(config))

    config = cli.load(args, overrides, check)
    if config is None:
        return 2
    if config.trainer in ("rl", "none"):  # the paper's baselines (actor-critic, random walk)
        from neonav_jax.train.actor_critic.baselines import train_and_evaluate_rl as job
    else:
        from neonav_jax.train.imitation.trainer import train_and_evaluate as job
    return cli.run(args, lambda: job(config, args.workdir, force=args.force))


if __name__ == "__main__":
    sys.exit(main())
