"""The trainers by name, for the commands that take any run folder: each trainer's
`Restore` (`evaluation.workdir`), so that evaluation and videos restore a policy without
importing a trainer themselves.

    out = evaluate_workdir("runs/default", episodes=100)      # experiments.evaluate
    videos = workdir_videos("runs/default", 4)                # experiments.evaluate --video
"""

from __future__ import annotations

from pathlib import Path

from neonav_jax.evaluation import video
from neonav_jax.evaluation import workdir as workdir_eval
from neonav_jax.options import Options, decode
from neonav_jax.tables.frozen import learner_env
from neonav_jax.train.actor_critic import baselines
from neonav_jax.train.imitation import restore as imitation

__all__ = [
    "RESTORE",
    "evaluate_run",
    "evaluate_workdir",
    "learner_env",
    "restore",
    "workdir_videos",
]

#: ``config.trainer`` -> its `evaluation.workdir.Restore`
RESTORE = {"imitation": imitation.restore, "rl": baselines.restore, "none": baselines.restore}


def restore(opts: Options, workdir: Path, split: str, env_params, checkpoint: int | None = None):
    """The run's policy, restored by the trainer ``config.trainer`` names."""
    name = opts.trainer
    if name not in RESTORE:
        raise ValueError(f"config.trainer={name!r}: not one of {sorted(RESTORE)}")
    return RESTORE[name](opts, workdir, split, env_params, checkpoint)


def evaluate_workdir(workdir: str | Path, **kwargs) -> Path:
    """`evaluation.workdir.evaluate_workdir` with the run's own trainer's restore."""
    return workdir_eval.evaluate_workdir(Path(workdir), restore=restore, **kwargs)


def evaluate_run(config, run_dir: str | Path, **kwargs) -> Path:
    """`evaluation.workdir.evaluate_run` (a config already read: a ConfigDict or `Options`)
    with its trainer's restore."""
    return workdir_eval.evaluate_run(decode(config), Path(run_dir), restore=restore, **kwargs)


def workdir_videos(run_dir: str | Path, num_episodes: int, **kwargs) -> list[Path]:
    """`evaluation.video.workdir_videos` with the run's own trainer's restore."""
    return video.workdir_videos(run_dir, num_episodes, restore=restore, **kwargs)
