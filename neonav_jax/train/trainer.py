"""The main job, top to bottom: config -> workdir -> imitation algorithm -> the one driver.

`train_and_evaluate(config, workdir)` is what `python -m experiments.train` calls for an
imitation config; `imitation.algorithm` builds the world, the learner and the jitted chunk,
`loop.run` trains, checkpoints and evaluates. The world and learner builders live in
`train/build.py`, the chunk and checkpoint items in `train/imitation.py`, the workdir rules in
`train/loop.py`.
"""

from __future__ import annotations

from pathlib import Path

from neonav_jax.train import imitation, loop

__all__ = ["train_and_evaluate"]


def train_and_evaluate(config, workdir: str | Path, force: bool = False, *, world=None) -> dict:
    """Train the imitation learner of `config` in `workdir` (resumed if it holds a run of the
    same config), then evaluate it on the held-out rooms beside the random walk.

    Returns the final tables (`evaluation.final_evaluation`), ``{}`` with
    ``config.eval.at_end = False``, or ``{"interrupted_at": step}`` after Ctrl-C.
    """
    workdir = Path(workdir)
    loop.check_chunking(config)  # before the workdir is touched
    resume = loop.prepare_workdir(config, workdir, force)
    algo = imitation.algorithm(config, world)
    return loop.run(algo, config, loop.Paths.single(workdir), resume)
