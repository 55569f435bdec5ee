"""The frozen-feature world of a run folder: its encoder made once (or loaded from
``<workdir>/encoder.msgpack``), then every training and held-out view encoded once.

    train_env, test_env, env_params = feature_world(config, workdir)   # training
    env = learner_env(config, workdir, split, env_params)              # evaluation
"""

from __future__ import annotations

import shutil
from pathlib import Path

from neonav_jax.env import EnvParams
from neonav_jax.options import expect
from neonav_jax.tables import encoder, world

__all__ = ["feature_world", "learner_env"]


def feature_world(opts, workdir: Path, resume: bool = True, *, imitation_phase=None):
    """The frozen-feature path's world: phase one makes the encoder (or loads the one this
    workdir made), then every training and held-out view is encoded once.
    Returns ``(train_env, test_env, env_params)`` as `world.build_world` does.
    `imitation_phase`: the imitation recipe's phase (`encoder.make_encoder`)."""
    opts = expect(opts, "feature_world")
    if not resume:  # a new config in this workdir: its encoder is not ours
        (workdir / encoder.ENCODER_FILE).unlink(missing_ok=True)
        shutil.rmtree(workdir / "encoder_phase", ignore_errors=True)
    params = opts.env_params
    pixels = None
    dense = opts.features.encoder == "dense"
    if dense and not (workdir / encoder.ENCODER_FILE).exists():
        pixels = encoder.pretrain_env(opts)  # the heads' rooms (view table), or more
    enc = encoder.make_encoder(opts, workdir, pixels, params, imitation_phase=imitation_phase)
    train_env = world.build_feature_env(opts, opts.data.train_split, enc, params)
    test_env = world.build_feature_env(opts, opts.data.test_split, enc, params)
    return train_env, test_env, params


def learner_env(opts, workdir: Path, split: str, env_params: EnvParams):
    """The env an imitation run's learner acts in on `split`: the pixel env end to end; on
    the frozen path the feature table of the run's own encoder (``<workdir>/encoder.msgpack``,
    its features of `split` made again, or read from the render cache)."""
    opts = expect(opts, "learner_env")
    if not world.frozen_features(opts):
        return world.build_env(opts, split)
    if not (Path(workdir) / encoder.ENCODER_FILE).exists() and opts.features.encoder == "file":
        enc = encoder.read_exported(opts, workdir)  # an exported policy: the shipped file
        return world.build_feature_env(opts, split, enc, env_params)
    if not (Path(workdir) / encoder.ENCODER_FILE).exists():
        raise encoder.EncoderError(
            f"{Path(workdir) / encoder.ENCODER_FILE} is missing: this frozen-feature run's "
            "encoder is gone; rerun the training command on this workdir to make it again"
        )
    enc = encoder.make_encoder(opts, workdir)  # loads <workdir>/encoder.msgpack
    return world.build_feature_env(opts, split, enc, env_params)
