"""The imitation learner of a run folder, as `evaluation.workdir` evaluates it: the
`evaluation.workdir.Restore` of the imitation trainer."""

from __future__ import annotations

from pathlib import Path

import jax

from neonav_jax.evaluation import make_policy
from neonav_jax.evaluation.workdir import Restored
from neonav_jax.tables import frozen
from neonav_jax.train import build, export

__all__ = ["restore"]


def restore(opts, workdir: Path, split: str, env_params, checkpoint: int | None = None):
    """The learner of `workdir`'s checkpoint (latest or `checkpoint`; an exported folder's
    ``policy.msgpack``), acting in its env on `split` (the pixel env, or the feature table
    of the run's own encoder), greedy unless ``config.eval.greedy`` is False; its probes and
    strips included."""
    model, _, act_fn, _ = build.build_learner(opts)
    like = build.create_train_state(model, opts, jax.random.PRNGKey(0))
    step, train_state = export.restore_train_state(workdir, like, checkpoint, opts.keep_checkpoints)
    env = frozen.learner_env(opts, workdir, split, env_params)
    greedy = opts.eval.greedy
    return Restored(
        step,
        env,
        make_policy(act_fn, train_state, greedy),
        probe=lambda probe: make_policy(act_fn, train_state, greedy, probe),
        strips=True,
    )
