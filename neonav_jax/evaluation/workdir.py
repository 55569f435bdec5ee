"""Evaluate a run folder: read its config, restore its policy through its trainer, and run
the final tables (beside the random walk), probes and strips on a split. What
`python -m experiments.evaluate --workdir W` calls, for any trainer (imitation, the
actor-critic baselines, the random walk).

This module imports no trainer. Each trainer provides a `Restore` function (``config,
workdir, split, env_params, checkpoint -> Restored``: `train.imitation.restore`,
`train.actor_critic.baselines.restore`), and the entry (`neonav_jax.trainers`) hands the
right one in as ``restore=``.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import jax

from neonav_jax import rollouts
from neonav_jax.config import read_config
from neonav_jax.env import episodes as episode_files
from neonav_jax.evaluation import policy as evaluation
from neonav_jax.options import decode, derive

__all__ = ["Restore", "Restored", "evaluate_run", "evaluate_workdir"]


class Restored(NamedTuple):
    """A run folder's policy as its trainer restores it.

    Attributes:
      step: the checkpoint's training step (0 for a policy that never trained).
      env: the env the policy acts in on the split (pixels, or the run's feature table).
      policy: a `rollouts.run_episodes` policy.
      policy_state: ``n -> initial carry of n episodes`` for a recurrent policy, else None.
      probe: ``probe -> the policy under that probe`` (`policy.PROBES`), None without probes.
      random_walk: whether its tables put the random walk beside it (False: it is the walk).
      strips: whether `evaluate_run` draws its strip of episodes.
    """

    step: int
    env: Any
    policy: rollouts.PolicyFn
    policy_state: Callable[[int], Any] | None = None
    probe: Callable[[str | None], rollouts.PolicyFn] | None = None
    random_walk: bool = True
    strips: bool = False


#: ``restore(config, workdir, split, env_params, checkpoint) -> Restored``
Restore = Callable[..., Restored]


def _episode_file(episodes_file, split: str | None, episodes: int | None):
    """``(spec or None, split)``: the episode file read (its form checked), and the split to
    evaluate on: the file's, which a `split` given must be."""
    if episodes_file is None:
        return None, split or "test"
    spec = episode_files.read(episodes_file)
    if episodes is not None:
        raise episode_files.EpisodeFileError(
            f"{spec.path}: a count of episodes ({episodes}) and an episode file: give one"
        )
    if split is not None and split != spec.split:
        raise episode_files.EpisodeFileError(
            f"{spec.path}: its episodes are on the {spec.split!r} split, not {split!r}"
        )
    return spec, spec.split


def _suffix_of(spec) -> str:
    return "" if spec is None else f"-episodes-{Path(spec.path).stem}"


def evaluate_workdir(
    workdir: Path,
    *,
    restore: Restore,
    checkpoint: int | None = None,
    split: str | None = None,
    episodes: int | None = None,
    max_steps: int | None = None,
    strip: int = 4,
    probes: bool = False,
    greedy: bool | None = None,
    episodes_file: str | Path | None = None,
) -> Path:
    """Restore the policy of `workdir` (latest or `checkpoint`; an exported folder's
    ``policy.msgpack``) with `restore` and evaluate it on `split` (default "test"); returns
    the folder of the tables, ``eval/<split>-step<N>-max<M>/`` (``-greedy`` appended when
    `greedy` overrides the run's ``config.eval.greedy`` with True). With `episodes_file`
    (`neonav_jax.env.episodes`) the policy and the random walk run exactly the file's
    episodes, on its split, into ``...-episodes-<file stem>/``; a file that is malformed or
    does not fit the run's env is an `EpisodeFileError`."""
    spec, split = _episode_file(episodes_file, split, episodes)
    opts = decode(read_config(workdir))
    suffix = ""
    if greedy is not None and greedy != opts.eval.greedy:
        opts = derive(opts, eval={"greedy": bool(greedy)})
        suffix = "-greedy" if greedy else "-sampled"
    return evaluate_run(
        opts,
        workdir,
        restore=restore,
        checkpoint=checkpoint,
        split=split,
        episodes=episodes,
        max_steps=max_steps,
        strip=strip,
        probes=probes,
        spec=spec,
        suffix=suffix,
    )


def evaluate_run(
    opts,
    workdir: Path,
    *,
    restore: Restore,
    checkpoint: int | None = None,
    split: str = "test",
    episodes: int | None = None,
    max_steps: int | None = None,
    strip: int = 4,
    probes: bool = False,
    spec: episode_files.EpisodeFile | None = None,
    suffix: str = "",
) -> Path:
    """`evaluate_workdir` of a config already read (`spec`: a read episode file)."""
    env_params = opts.env_params
    r = restore(opts, Path(workdir), split, env_params, checkpoint)
    episode_set = None if spec is None else episode_files.resolve(spec, r.env)
    max_steps = int(max_steps or opts.eval.max_steps)
    out = Path(workdir) / "eval" / f"{split}-step{r.step}-max{max_steps}{suffix}{_suffix_of(spec)}"
    evaluation.policy_tables(
        opts,
        r.env,
        env_params,
        r.policy,
        out,
        policy_state=r.policy_state,
        random_walk=r.random_walk,
        episodes=episodes,
        max_steps=max_steps,
        where="held-out" if split == "test" else split,
        episode_set=episode_set,
        source=None if spec is None else episode_files.describe(spec),
    )
    if probes:
        if r.probe is None:
            raise ValueError(f"{workdir}: probes need a learner that takes a goal (imitation)")
        evaluation.probe_evaluation(
            opts,
            r.env,
            env_params.replace(max_steps=max_steps),
            r.probe,
            out,
            int(episodes or opts.eval.episodes),
            episode_set=episode_set,
        )
        print((out / "probes.md").read_text())
    if strip and r.strips:
        params = evaluation.eval_params(opts, env_params, max_steps)
        trace = evaluation.rollout_trace(
            r.env, params, r.policy, jax.random.PRNGKey(opts.eval.seed + 1), strip, max_steps
        )
        evaluation.draw_strip(r.env.bank, trace, out / "strip.png")
    (out / "checkpoint.json").write_text(
        json.dumps(
            {"step": r.step, **dataclasses.asdict(opts.env)},
            default=str,
        )
    )
    return out
