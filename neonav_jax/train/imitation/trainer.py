"""The main job, top to bottom: config -> workdir -> imitation algorithm -> the one driver.

`train_and_evaluate(config, workdir)` is what `python -m experiments.train` calls for an
imitation config; `imitation.algorithm` builds the world, the learner and the jitted chunk,
`loop.run` trains, checkpoints and evaluates. The world and learner builders live in
`tables/world.py` and `train/build.py`, the chunk and checkpoint items in
`train/imitation/learner.py`, the workdir rules in `train/loop.py`.
"""

from __future__ import annotations

from pathlib import Path

from ml_collections import ConfigDict

from neonav_jax.options import Options, decode
from neonav_jax.tables import frozen
from neonav_jax.train import build, loop
from neonav_jax.train.imitation import learner as imitation
from neonav_jax.train.imitation.encoder_phase import train_phase

__all__ = ["feature_world", "train_and_evaluate"]


def feature_world(opts, workdir: Path, resume: bool = True):
    """`frozen.feature_world` with the imitation recipe's phase: the frozen-feature world of
    `workdir` whatever ``config.features.encoder`` (the baselines and sweeps build theirs
    here too, so that every recipe is open to them)."""
    return frozen.feature_world(opts, workdir, resume, imitation_phase=train_phase)


def train_and_evaluate(
    config: ConfigDict | Options, workdir: str | Path, force: bool = False, *, world=None
) -> dict:
    """Train the imitation learner of `config` in `workdir` (resumed if it holds a run of the
    same config), then evaluate it on the held-out rooms beside the random walk.

    Returns the final tables (`evaluation.final_evaluation`), ``{}`` with
    ``config.eval.at_end = False``, or ``{"interrupted_at": step}`` after Ctrl-C.
    """
    opts = decode(config)  # the entry: the config read once; below it, options
    workdir = Path(workdir)
    loop.check_chunking(opts)  # before the workdir is touched
    resume = loop.prepare_workdir(opts.source, workdir, force)
    if world is None and build.frozen_features(opts):
        world = feature_world(opts, workdir, resume)
    algo = imitation.algorithm(opts, world)
    return loop.run(algo, opts, loop.Paths.single(workdir), resume)
