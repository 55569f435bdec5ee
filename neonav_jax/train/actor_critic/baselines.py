"""The paper's actor-critic baselines as runs: config checks, the driver's `Algorithm`, and
the final tables (the baseline and the random walk on the same episodes).

    python -m experiments.train --config experiments/configs/baselines/lstm_nav.py --workdir W

`train_and_evaluate_rl(config, workdir)` trains one (``config.trainer == "rl"``) through the
one driver (`loop.run`) or evaluates the random walk (``"none"``). The learner itself (carry,
update, policy) is `rl`; the maths is `actor_critic.nets`.
"""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np
from ml_collections import ConfigDict

from neonav_jax import rollouts
from neonav_jax.config import RULES, ConfigError, validate
from neonav_jax.env import AutoReset, NavEnv
from neonav_jax.evaluation import eval_params, policy_tables
from neonav_jax.evaluation.workdir import Restored
from neonav_jax.options import Options, decode, expect
from neonav_jax.tables import frozen
from neonav_jax.train import build, loop
from neonav_jax.train.actor_critic import rl
from neonav_jax.train.actor_critic import rollout as rl_rollout
from neonav_jax.train.imitation.trainer import feature_world

__all__ = [
    "RL_RULES",
    "algorithm",
    "carry_from_items",
    "check",
    "checkpoint_items",
    "final_evaluation",
    "restore",
    "train_and_evaluate_rl",
]


# ----------------------------------------------------------------------------- config
_pos_int = (lambda v: isinstance(v, int) and not isinstance(v, bool) and v > 0, "an int > 0")
_nonneg = (
    lambda v: isinstance(v, int | float) and not isinstance(v, bool) and v >= 0,
    "a number >= 0",
)
_prob = (lambda v: isinstance(v, int | float) and 0 <= v <= 1, "a number in [0, 1]")

#: Rules for the `rl` group, checked with `config.validate` on top of its common rules.
RL_RULES = {
    "rl.algorithm": (lambda v: v in ("a2c", "ppo"), "'a2c' or 'ppo'"),
    "rl.rollout_length": _pos_int,
    "rl.gamma": _prob,
    "rl.gae_lambda": _prob,
    "rl.ent_coef": _nonneg,
    "rl.vf_coef": _nonneg,
    "rl.clip_eps": (lambda v: isinstance(v, int | float) and v > 0, "a number > 0"),
    "rl.num_epochs": _pos_int,
    "rl.num_minibatches": _pos_int,
    "rl.bootstrap_truncated": (lambda v: isinstance(v, bool), "true or false"),
    "rl.reward_clip": _nonneg,
    "rl.sf_coef": _nonneg,
    "rl.reward_coef": _nonneg,
    "eval.train_episodes": _pos_int,
    "model.variant": (
        lambda v: v in ("td_a3c", "gla3c", "lstm_nav", "hausr", "pixel_mlp", "random_walk"),
        "one of 'td_a3c', 'gla3c', 'lstm_nav', 'hausr', 'pixel_mlp', 'random_walk'",
    ),
}


def check(config) -> None:
    """`validate` of the raw config with the common and the `RL_RULES`, then the checks
    across keys on its decoded options (a `ConfigError` naming the key)."""
    validate(config, {**RULES, **RL_RULES})
    check_options(decode(config))


def check_options(opts: Options) -> None:
    """The checks across a baseline's keys: trainer and variant agree, successor-feature
    terms only for HAUSR, a frozen encoder that is not the imitation phase, whole chunks and
    minibatches."""
    if opts.trainer not in ("rl", "none"):
        raise ConfigError(
            f"config.trainer={opts.trainer!r}: train_and_evaluate_rl runs 'rl' "
            "or 'none' (random walk)"
        )
    if (opts.trainer == "none") != (opts.model.variant == "random_walk"):
        raise ConfigError(
            f"config.trainer={opts.trainer!r} with config.model.variant="
            f"{opts.model.variant!r}: 'none' goes with 'random_walk' only"
        )
    if opts.trainer == "none":
        return
    sf = {k: getattr(opts.rl, k) for k in ("sf_coef", "reward_coef")}
    if opts.model.variant != "hausr" and any(v > 0 for v in sf.values()):
        raise ConfigError(
            f"config.rl.sf_coef / reward_coef = {sf}: the successor-feature losses need "
            "successor features, which only model.variant='hausr' has; set them to 0"
        )
    if build.frozen_features(opts) and opts.features.encoder == "imitation":
        raise ConfigError(
            "config.features.encoder='imitation' trains an imitation variant end to end; a "
            "baseline's frozen encoder is 'dense' or 'random' (features.backbone names it)"
        )
    loop.check_chunking(opts)
    mb = opts.rl.num_minibatches if opts.rl.algorithm == "ppo" else 1
    if opts.num_envs % mb:
        raise ConfigError(
            f"config.num_envs={opts.num_envs} must be a multiple of config.rl.num_minibatches={mb}"
        )


# ----------------------------------------------------------------------------- evaluation
def final_evaluation(opts, env, env_params, policy, out: Path, **kwargs) -> dict:
    """The baseline and the random walk on the same episodes: `evaluation.policy_tables`
    (its keywords: episodes, max_steps, name, where, episode_set, source) with the policy's
    initial state, as the main job's; tables printed and written to ``out/{tables.md,
    tables.json, episodes.json, episodes_random_walk.json}``. A random-walk config
    (``trainer = "none"``) is the walk: no second one beside it."""
    policy_state = getattr(policy, "initial_state", None)
    random_walk = opts.trainer != "none"
    return policy_tables(
        opts, env, env_params, policy, out, policy_state=policy_state, random_walk=random_walk,
        **kwargs,
    )  # fmt: skip


def restore(opts, workdir: Path, split: str, env_params, checkpoint: int | None = None):
    """The baseline of a run folder (`rl.restore_policy`) and the env it acts in on `split`,
    wrapped to show the room type (TD-A3C's heads): the `evaluation.workdir.Restore` of the
    actor-critic trainer and of the random walk."""
    policy, step = rl.restore_policy(opts, workdir, checkpoint)
    if opts.trainer == "rl" and build.frozen_features(opts):
        env = rl.WithRoomType(frozen.learner_env(opts, workdir, split, env_params))
    else:
        bank = build.build_bank(opts.data, split)
        env = rl.WithRoomType(NavEnv(bank, opts.env))
    return Restored(
        step,
        env,
        policy,
        policy_state=getattr(policy, "initial_state", None),
        random_walk=opts.trainer != "none",
    )


# ----------------------------------------------------------------------------- the run
def checkpoint_items(carry: rl_rollout.RLCarry) -> dict:
    """The learner and the world as separate checkpoint items (evaluation reads the first),
    the layout of the main job's checkpoints."""
    world = dict(
        env_state=carry.env_state,
        obs=carry.obs,
        prev_action=carry.prev_action,
        reset=carry.reset,
        rnn=carry.rnn,
    )
    return {"train_state": carry.train_state, "world": world}


def carry_from_items(items: dict) -> rl_rollout.RLCarry:
    return rl_rollout.RLCarry(train_state=items["train_state"], **items["world"])


def summarise(metrics: dict) -> dict:
    """Chunk means of the per-update metrics; episode counts summed, SR and mean return/length
    over the episodes that ended in the chunk."""
    sums = ("episodes_done", "success", "return_sum", "length_sum")
    out = {k: float(np.asarray(v).mean()) for k, v in metrics.items() if k not in sums}
    n = float(np.asarray(metrics["episodes_done"]).sum())
    out["episodes_done"] = n
    out["sr"] = float(np.asarray(metrics["success"]).sum()) / max(n, 1.0)
    out["episode_return"] = float(np.asarray(metrics["return_sum"]).sum()) / max(n, 1.0)
    out["episode_length"] = float(np.asarray(metrics["length_sum"]).sum()) / max(n, 1.0)
    return out


def algorithm(opts, world=None) -> loop.Algorithm:
    """The baseline run of `config` (``trainer = "rl"``) as a `loop.Algorithm`.

    The train env auto-resets (`AutoReset`, the goal views looked up in a table, the final
    observation kept for truncation bootstrapping) and carries the room type (`WithRoomType`).
    On the frozen-feature path `world` is `trainer.feature_world`'s: the envs observe the
    encoder's features and the network has no backbone.
    Keys: ``PRNGKey(config.seed)`` splits into init, env reset and training keys; update i
    draws ``fold_in(k_train, i)``."""
    opts = expect(opts, "algorithm")
    train_env, test_env, env_params = world or build.build_world(opts)
    model = rl.build_model(opts)
    frozen = build.frozen_features(opts)
    # Pixels: the goal views looked up, one image per step instead of two; features: none.
    views = None if frozen else train_env.goal_view_table(env_params)
    env = rl.WithRoomType(
        AutoReset(train_env, keep_final_obs=opts.rl.bootstrap_truncated, goal_views=views)
    )
    k_init, k_env, k_train = jax.random.split(jax.random.PRNGKey(opts.seed), 3)
    state = rl.create_train_state(model, opts.optimizer, k_init, rl.sample_obs(opts))
    carry = rl_rollout.init_carry(env, env_params, model, state, k_env, opts.num_envs)
    n = opts.steps_per_chunk
    cur = build.curriculum_of(opts)  # short episodes first, as the imitation learner's
    if opts.chunk_loop == "scan":  # one lax.scan of updates
        chunk_fn = jax.jit(
            rl.make_train_chunk(opts.rl, env, env_params, model, n, cur), donate_argnums=(0,)
        )
    else:  # a host loop over one jitted update: same draws, faster on XLA CPU
        chunk_fn = rl.make_host_chunk(opts.rl, env, env_params, model, n, cur)

    def policy_of(c: rl_rollout.RLCarry) -> rl.BaselinePolicy:
        return rl.make_policy(model, rl_rollout.variables_of(c.train_state))

    def evaluate_during(c: rl_rollout.RLCarry) -> list[dict]:
        params = eval_params(opts, env_params)
        records = rl.run_policy(
            rl.WithRoomType(test_env),
            params,
            policy_of(c),
            jax.random.PRNGKey(opts.eval.seed),
            opts.eval.episodes_during_training,
            params.max_steps,
        )
        return [rollouts.summary_tables(records, test_env.bank)["overall"]]

    frames_per_update = opts.num_envs * opts.rl.rollout_length

    def finish(c: rl_rollout.RLCarry, step: int, writers, summaries) -> dict:
        label, workdir = opts.model.variant, writers[0].workdir
        frames = step * frames_per_update
        if summaries:
            s = summaries[0]
            print(
                f"{label}: {step} updates, {frames:,} frames; SR of the training episodes that "
                f"ended in the last chunk ({s['episodes_done']:.0f}): {s['sr']:.3f}"
            )
        policy = policy_of(c)
        train = final_evaluation(
            opts,
            rl.WithRoomType(train_env),
            env_params,
            policy,
            workdir / "eval" / "train",
            episodes=opts.eval.train_episodes,
            where="train",
        )
        result = final_evaluation(
            opts, rl.WithRoomType(test_env), env_params, policy, workdir / "eval"
        )
        loop.write_eval(writers[0], step, result["learner"]["overall"], "eval")
        loop.write_eval(writers[0], step, train["learner"]["overall"], "eval_train")
        return {**result, "train": train, "frames": frames}

    return loop.Algorithm(
        name=f"train {opts.model.variant}",
        carry=carry,
        chunk=lambda c, start: chunk_fn(c, k_train, start),
        to_items=checkpoint_items,
        from_items=carry_from_items,
        summarise=summarise,
        postfix=lambda s: dict(loss=f"{s['loss']:.3f}", sr=f"{s['sr']:.2f}"),
        frames_per_step=frames_per_update,
        evaluate=evaluate_during,
        finish=finish,
    )


def train_and_evaluate_rl(
    config: ConfigDict | Options, workdir: str | Path, force: bool = False, *, world=None
) -> dict:
    """Train a baseline (``config.trainer == "rl"``) or evaluate the random walk ("none").

    The workdir layout, resume, SIGINT and non-finite handling are the driver's (`loop.run`):
    ``config.json``, ``checkpoints/`` (items ``train_state`` and ``world``), ``metrics.jsonl``,
    ``timing.jsonl``, ``tensorboard/``, ``learning_curves.png``, ``eval/``. At the end the
    policy and the random walk run on the same episodes of the train rooms (``eval/train/``,
    ``config.eval.train_episodes``) and of the test rooms (``eval/``, ``config.eval.episodes``);
    both tables are printed.

    Args:
      config: a baselines config (experiments/configs/baselines/*.py).
      workdir: the run folder; an existing one of the same config is resumed.
      force: start over in a workdir made by another config.
      world: ``(train_env, test_env, env_params)`` instead of `build.build_world(config)`
        (or, with ``config.features.frozen``, `trainer.feature_world`: encoder, then tables).
    Returns:
      ``{"learner": ..., "random_walk": ..., "meta": ...}`` test tables plus ``train`` (the
      same on the train rooms) and ``frames``; or ``{"interrupted_at": step}``.
    """
    if isinstance(config, Options):
        opts = config
    else:  # the entry: the raw config checked and decoded, once
        validate(config, {**RULES, **RL_RULES})
        opts = decode(config)
    check_options(opts)
    workdir = Path(workdir)
    resume = loop.prepare_workdir(opts.source, workdir, force)
    if world is None and opts.trainer == "rl" and build.frozen_features(opts):
        world = feature_world(opts, workdir, resume)  # the imitation learners' phase one
    if opts.trainer == "none":
        train_env, test_env, params = world or build.build_world(opts)
        walk = rl.random_walk_of(opts)
        train = final_evaluation(
            opts,
            train_env,
            params,
            walk,
            workdir / "eval" / "train",
            episodes=opts.eval.train_episodes,
            where="train",
        )
        test = final_evaluation(opts, test_env, params, walk, workdir / "eval")
        return {**test, "train": train, "frames": 0}
    return loop.run(algorithm(opts, world), opts, loop.Paths.single(workdir), resume)
