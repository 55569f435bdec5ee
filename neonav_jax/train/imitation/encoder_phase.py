"""The "imitation" recipe of the frozen encoder (`tables.encoder`): a short end-to-end
imitation phase of the variant, whose backbone is then kept. It lives with the trainer it
runs; `tables.encoder.make_encoder` takes it as ``imitation_phase=train_phase``."""

from __future__ import annotations

import math
from pathlib import Path

import flax.linen as nn
import jax

from neonav_jax.options import derive
from neonav_jax.tables.encoder import Encoder, encoder_seed
from neonav_jax.train import loop
from neonav_jax.train.imitation.learner import algorithm

__all__ = ["train_phase"]


def train_phase(opts, module: nn.Module, phase_dir: Path) -> Encoder:
    """Train the variant end to end for ``features.pretrain_steps`` steps in `phase_dir`
    (its own checkpoints: a killed phase resumes), then keep its backbone."""
    steps = opts.features.pretrain_steps
    e2e = derive(
        opts,
        features={"frozen": False},
        seed=encoder_seed(opts),  # as the random and dense recipes
        total_steps=steps,
        num_envs=opts.features.pretrain_envs,
        optimizer={"decay_steps": 0},
        eval_every=0,
        checkpoint_every=steps,
        eval={"at_end": False},
        chunk_loop="host",  # XLA CPU runs conv gradients in a scan slowly
        steps_per_chunk=math.gcd(steps, 50),
        curriculum={"steps": min(opts.curriculum.steps, steps)},
    )
    loop.check_chunking(e2e)
    resume = loop.prepare_workdir(e2e.source, phase_dir, force=True)
    algo = algorithm(e2e)
    state = {}
    algo = algo._replace(
        name="encoder (imitation)",
        finish=lambda c, *_: state.setdefault("ts", c.train_state),
    )
    loop.run(algo, e2e, loop.Paths.single(phase_dir), resume)
    ts = state["ts"]
    variables = {"params": ts.params["backbone"]}
    if ts.batch_stats:
        variables["batch_stats"] = ts.batch_stats["backbone"]
    return Encoder(module, jax.device_get(variables))
