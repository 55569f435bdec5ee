"""Evaluate a run folder: read its config, restore its learner from a checkpoint, and run the
final tables (beside the random walk), probes and strips on a split. What
`python -m experiments.evaluate --workdir W` calls, for any trainer (imitation, the
actor-critic baselines, the random walk)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import jax

from neonav_jax.env import EnvConfig, EnvParams, NavEnv
from neonav_jax.env import episodes as episode_files
from neonav_jax.train import baselines, build, encoder, evaluation, export, rl
from neonav_jax.train.config import read_config

# read_config lives in train/config (export reads it too); it stays importable from here.
__all__ = ["evaluate_workdir", "evaluate_workdir_rl", "learner_env", "read_config"]


def learner_env(config, workdir: Path, split: str, env_params: EnvParams):
    """The env an imitation run's learner acts in on `split`: the pixel env end to end; on
    the frozen path the feature table of the run's own encoder (``<workdir>/encoder.msgpack``,
    its features of `split` made again, or read from the render cache)."""
    if not build.frozen_features(config):
        return build.build_env(config, split)
    if not (Path(workdir) / encoder.ENCODER_FILE).exists() and config.features.encoder == "file":
        enc = encoder.read_exported(config, workdir)  # an exported policy: the shipped file
        return build.build_feature_env(config, split, enc, env_params)
    if not (Path(workdir) / encoder.ENCODER_FILE).exists():
        raise encoder.EncoderError(
            f"{Path(workdir) / encoder.ENCODER_FILE} is missing: this frozen-feature run's "
            "encoder is gone; rerun the training command on this workdir to make it again"
        )
    enc = encoder.make_encoder(config, workdir)  # loads <workdir>/encoder.msgpack
    return build.build_feature_env(config, split, enc, env_params)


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
    checkpoint: int | None = None,
    split: str | None = None,
    episodes: int | None = None,
    max_steps: int | None = None,
    strip: int = 4,
    probes: bool = False,
    greedy: bool | None = None,
    episodes_file: str | Path | None = None,
) -> Path:
    """Restore the learner of `workdir` (latest or `checkpoint`; an exported folder's
    ``policy.msgpack``) and evaluate it on `split` (default "test");
    returns the folder of the tables, ``eval/<split>-step<N>-max<M>/`` (``-greedy`` appended
    when `greedy` overrides the run's ``config.eval.greedy`` with True). With `episodes_file`
    (`neonav_jax.env.episodes`) the learner and the random walk run exactly the file's episodes,
    on its split, into ``...-episodes-<file stem>/``; a file that is malformed or does not fit
    the run's env is an `EpisodeFileError`."""
    spec, split = _episode_file(episodes_file, split, episodes)
    config = read_config(workdir)
    suffix = ""
    if greedy is not None and greedy != config.eval.get("greedy", True):
        with config.unlocked():
            config.eval.greedy = bool(greedy)
        suffix = "-greedy" if greedy else "-sampled"
    if config.get("trainer", "imitation") in ("rl", "none"):
        return evaluate_workdir_rl(config, workdir, checkpoint, split, episodes, max_steps, spec)
    model, _, act_fn, _ = build.build_learner(config)
    like = build.create_train_state(model, config, jax.random.PRNGKey(0))
    step, train_state = export.restore_train_state(
        workdir, like, checkpoint, config.keep_checkpoints
    )
    env_params = EnvParams(**config.env_params.to_dict())
    env = learner_env(config, workdir, split, env_params)
    episode_set = None if spec is None else episode_files.resolve(spec, env)
    max_steps = int(max_steps or config.eval.max_steps)
    out = Path(workdir) / "eval" / f"{split}-step{step}-max{max_steps}{suffix}{_suffix_of(spec)}"
    evaluation.final_evaluation(
        config,
        env,
        env_params,
        train_state,
        act_fn,
        out,
        episodes=episodes,
        max_steps=max_steps,
        episode_set=episode_set,
        source=None if spec is None else episode_files.describe(spec),
    )
    if probes:
        evaluation.probe_evaluation(
            config,
            env,
            env_params.replace(max_steps=max_steps),
            train_state,
            act_fn,
            out,
            int(episodes or config.eval.episodes),
            episode_set=episode_set,
        )
        print((out / "probes.md").read_text())
    if strip:
        params = evaluation.eval_params(config, env_params, max_steps)
        trace = evaluation.rollout_trace(
            env,
            params,
            evaluation.make_policy(act_fn, train_state, config.eval.get("greedy", True)),
            jax.random.PRNGKey(config.eval.seed + 1),
            strip,
            max_steps,
        )
        evaluation.draw_strip(env.bank, trace, out / "strip.png")
    (out / "checkpoint.json").write_text(
        json.dumps(
            {"step": step, **dataclasses.asdict(EnvConfig(**config.env.to_dict()))}, default=str
        )
    )
    return out


def evaluate_workdir_rl(
    config,
    workdir: Path,
    checkpoint: int | None = None,
    split: str = "test",
    episodes: int | None = None,
    max_steps: int | None = None,
    spec: episode_files.EpisodeFile | None = None,
) -> Path:
    """`evaluate_workdir` for a baseline workdir (``config.trainer`` "rl" or "none"): the
    same episodes and the same files, under ``eval/<split>-step<N>-max<M>/`` (`spec`: a read
    episode file's episodes instead, under ``...-episodes-<file stem>/``)."""
    policy, step = rl.restore_policy(config, workdir, checkpoint)
    env_params = EnvParams(**config.env_params.to_dict())
    if config.trainer == "rl" and build.frozen_features(config):
        env = rl.WithRoomType(learner_env(config, workdir, split, env_params))
    else:
        env = rl.WithRoomType(
            NavEnv(build.build_bank(config.data, split), EnvConfig(**config.env.to_dict()))
        )
    episode_set = None if spec is None else episode_files.resolve(spec, env)
    max_steps = int(max_steps or config.eval.max_steps)
    out = Path(workdir) / "eval" / f"{split}-step{step}-max{max_steps}{_suffix_of(spec)}"
    baselines.final_evaluation(
        config,
        env,
        env_params,
        policy,
        out,
        episodes=episodes,
        max_steps=max_steps,
        where=split,
        episode_set=episode_set,
        source=None if spec is None else episode_files.describe(spec),
    )
    return out
