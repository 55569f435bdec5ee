"""The main job, top to bottom: config -> workdir -> imitation algorithm -> the one driver.

`train_and_evaluate(config, workdir)` is what `python -m experiments.train` calls for an
imitation config; `imitation.algorithm` builds the world, the learner and the jitted chunk,
`loop.run` trains, checkpoints and evaluates. The world and learner builders live in
`train/build.py`, the chunk and checkpoint items in `train/imitation.py`, the workdir rules in
`train/loop.py`.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from neonav_jax.env import EnvParams
from neonav_jax.train import build, encoder, imitation, loop

__all__ = ["feature_world", "train_and_evaluate"]


def feature_world(config, workdir: Path, resume: bool = True):
    """The frozen-feature path's world: phase one makes the encoder (or loads the one this
    workdir made), then every training and held-out view is encoded once.
    Returns ``(train_env, test_env, env_params)`` as `build.build_world` does."""
    if not resume:  # a new config in this workdir: its encoder is not ours
        (workdir / encoder.ENCODER_FILE).unlink(missing_ok=True)
        shutil.rmtree(workdir / "encoder_phase", ignore_errors=True)
    params = EnvParams(**config.env_params.to_dict())
    pixels = None
    dense = config.features.encoder == "dense"
    if dense and not (workdir / encoder.ENCODER_FILE).exists():
        pixels = encoder.pretrain_env(config)  # the heads' rooms (view table), or more
    enc = encoder.make_encoder(config, workdir, pixels, params)
    train_env = build.build_feature_env(config, config.data.train_split, enc, params)
    test_env = build.build_feature_env(config, config.data.test_split, enc, params)
    return train_env, test_env, params


def train_and_evaluate(config, workdir: str | Path, force: bool = False, *, world=None) -> dict:
    """Train the imitation learner of `config` in `workdir` (resumed if it holds a run of the
    same config), then evaluate it on the held-out rooms beside the random walk.

    Returns the final tables (`evaluation.final_evaluation`), ``{}`` with
    ``config.eval.at_end = False``, or ``{"interrupted_at": step}`` after Ctrl-C.
    """
    workdir = Path(workdir)
    loop.check_chunking(config)  # before the workdir is touched
    resume = loop.prepare_workdir(config, workdir, force)
    if world is None and build.frozen_features(config):
        world = feature_world(config, workdir, resume)
    algo = imitation.algorithm(config, world)
    return loop.run(algo, config, loop.Paths.single(workdir), resume)
