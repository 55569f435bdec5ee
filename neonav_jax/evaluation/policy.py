"""A learner's closed-loop evaluation: its policy, tables on held-out scenes beside the random
walk, probes of what it uses, and episode strips. Depends on the env and the episode runner
(`neonav_jax.rollouts`) only; `evaluation.workdir` restores a run folder's policy and calls it.

The learner and the random walk run on the same episodes (same key, same env params), so
their rows compare like with like: drawn from ``PRNGKey(config.eval.seed)`` (`eval_key`,
`evaluation_episodes` draws them without running them), or given (``episode_set``, e.g. an
episode file's: `neonav_jax.env.episodes`), run with the steps' keys of the same key.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from neonav_jax import rollouts
from neonav_jax.options import expect
from neonav_jax.scenes import categories

__all__ = [
    "PROBES",
    "make_policy",
    "probe_evaluation",
    "eval_params",
    "eval_key",
    "evaluation_episodes",
    "evaluate_policy",
    "final_evaluation",
    "policy_tables",
    "rollout_trace",
    "draw_strip",
]


#: Probes of what the policy uses (`make_policy(probe=...)`): "goal_shuffle" shows each
#: episode the goal view of the next episode in the batch (a goal the agent is not after),
#: "no_prev_action" hides the previous action (the "none" input, -1) at every step.
PROBES = ("goal_shuffle", "no_prev_action")


def make_policy(act_fn, train_state, greedy: bool = True, probe: str | None = None):
    """Adapter from the learner to the `rollouts.run_episodes` policy interface; `probe` (one
    of `PROBES`) alters what the learner sees, not the episode (its goal, success test and
    expert stay the real ones)."""
    if probe is not None and probe not in PROBES:
        raise ValueError(f"probe must be one of {PROBES}, got {probe!r}")

    def policy(policy_state, obs, prev_action, key):
        if probe == "goal_shuffle":  # the goal's view or its features (goal_rgb, goal_feat)
            obs = {k: jnp.roll(v, 1, axis=0) if k.startswith("goal") else v for k, v in obs.items()}
        elif probe == "no_prev_action":
            prev_action = jnp.full_like(prev_action, -1)
        logits = act_fn(train_state.params, train_state.batch_stats, obs, prev_action)
        action = jnp.argmax(logits, -1) if greedy else jax.random.categorical(key, logits)
        return action.astype(jnp.int32), policy_state

    return policy


def eval_params(opts, env_params, max_steps: int | None = None):
    """Training env params with the evaluation episode limit."""
    steps = int(max_steps or opts.eval.max_steps)
    return env_params.replace(max_steps=steps)


def eval_key(opts) -> jax.Array:
    """The key of every evaluation's episodes and steps: ``PRNGKey(config.eval.seed)``."""
    return jax.random.PRNGKey(opts.eval.seed)


def evaluation_episodes(opts, env, env_params, episodes: int | None = None):
    """The `core.Episodes` the final evaluation (`final_evaluation`, the baselines' too) runs
    in `env`: ``config.eval.episodes`` (or `episodes`) drawn from `eval_key` with the
    evaluation's env params (`rollouts.draw_episodes`; the episode limit draws nothing)."""
    n = int(episodes or opts.eval.episodes)
    return rollouts.draw_episodes(env, eval_params(opts, env_params), eval_key(opts), n)


def evaluate_policy(opts, env, env_params, train_state, act_fn, episodes: int) -> dict:

    params = eval_params(opts, env_params)
    records = rollouts.run_episodes(
        env,
        params,
        make_policy(act_fn, train_state, opts.eval.greedy),
        eval_key(opts),
        episodes,
        params.max_steps,
    )
    return rollouts.summary_tables(records, env.bank)


def policy_tables(
    opts,
    env,
    env_params,
    policy,
    out: Path,
    *,
    policy_state=None,
    random_walk: bool = True,
    episodes: int | None = None,
    max_steps: int | None = None,
    name: str | None = None,
    where: str = "held-out",
    verbose: bool = True,
    episode_set=None,
    source: dict | None = None,
) -> dict:
    """`policy` (a `rollouts.run_episodes` policy; `policy_state`: ``n -> its initial carry``
    for a recurrent one) and, with `random_walk`, the random walk on the same episodes:
    ``config.eval.episodes`` (or `episodes`) of `eval_key` under `eval_params`, or the given
    `episode_set` (`core.Episodes`; `source`, what they are, goes into the tables'
    ``meta["episodes_file"]``). Tables printed and written by `write_tables`. Every trainer's
    final tables are these."""
    opts = expect(opts, "policy_tables")
    episodes = episode_set.size if episode_set is not None else int(episodes or opts.eval.episodes)
    params = eval_params(opts, env_params, max_steps)
    key = eval_key(opts)
    state = None if policy_state is None else policy_state(episodes)
    t0 = time.perf_counter()
    learner = rollouts.run_episodes(
        env, params, policy, key, episodes, params.max_steps, state, episodes=episode_set
    )
    learner_s = time.perf_counter() - t0
    rw = None
    if random_walk:
        rw = rollouts.run_episodes(
            env, params, rollouts.random_policy, key, episodes, params.max_steps,
            episodes=episode_set,
        )  # fmt: skip
    return write_tables(
        out,
        name or opts.model.variant,
        learner,
        rw,
        env,
        params,
        learner_s,
        where=where,
        verbose=verbose,
        source=source,
    )


def final_evaluation(
    opts,
    env,
    env_params,
    train_state,
    act_fn,
    out: Path,
    *,
    episodes: int | None = None,
    max_steps: int | None = None,
    name: str | None = None,
    verbose: bool = True,
    train_env=None,
    episode_set=None,
    source: dict | None = None,
) -> dict:
    """The imitation learner's `policy_tables` (beside the random walk). With `train_env`
    and ``config.eval.train_episodes > 0`` the learner also runs on the training rooms
    (``tables["train_rooms"]``: SR, SPL, action accuracy), printed beside."""
    policy = make_policy(act_fn, train_state, opts.eval.greedy)
    tables = policy_tables(
        opts,
        env,
        env_params,
        policy,
        out,
        episodes=episodes,
        max_steps=max_steps,
        name=name,
        verbose=verbose,
        episode_set=episode_set,
        source=source,
    )
    n_train = int(opts.eval.train_episodes)
    if train_env is not None and n_train:
        params = eval_params(opts, env_params, max_steps)
        key = eval_key(opts)
        rec = rollouts.run_episodes(train_env, params, policy, key, n_train, params.max_steps)
        seen = rollouts.summary_tables(rec, train_env.bank)["overall"]
        tables["train_rooms"] = {k: float(seen[k]) for k in ("sr", "spl", "action_accuracy")}
        tables["train_rooms"]["episodes"] = n_train
        (Path(out) / "tables.json").write_text(json.dumps(tables, indent=2, default=float))
        if verbose:
            print(
                f"\nOn the {len(train_env.bank.scene_names)} training rooms ({n_train} episodes, "
                f"same limits): SR {100 * seen['sr']:.1f} %, SPL {100 * seen['spl']:.1f} %, "
                f"action accuracy {100 * seen['action_accuracy']:.1f} %"
            )
    return tables


def probe_evaluation(
    opts,
    env,
    env_params,
    policy_of,
    out: Path,
    episodes: int,
    probes=PROBES,
    episode_set=None,
) -> dict:
    """The learner on the same episodes as it is and under each probe (`PROBES`;
    ``policy_of(probe)`` is its policy under it, ``policy_of(None)`` as trained, e.g.
    ``lambda p: make_policy(act_fn, train_state, greedy, p)``): SR, SPL and action accuracy
    per row, written to ``out/probes.{json,md}`` and returned. A policy that uses its goal
    loses SR and accuracy when the goal is shuffled; one that lives on the previous action
    loses them when it is hidden. `episode_set`: given episodes instead."""

    params = eval_params(opts, env_params)
    key = eval_key(opts)
    if episode_set is not None:
        episodes = episode_set.size
    rows = {}
    for probe in (None, *probes):
        policy = policy_of(probe)
        rec = rollouts.run_episodes(
            env, params, policy, key, episodes, params.max_steps, episodes=episode_set
        )
        o = rollouts.summary_tables(rec, env.bank)["overall"]
        rows[probe or "as trained"] = {
            k: float(o[k]) for k in ("sr", "spl", "action_accuracy", "collision_rate")
        }
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "probes.json").write_text(json.dumps(rows, indent=2))
    lines = ["| input | SR % | SPL % | action accuracy % | collisions % |", "|---|---|---|---|---|"]
    for name, r in rows.items():
        lines.append(
            f"| {name} | {100 * r['sr']:.1f} | {100 * r['spl']:.1f} | "
            f"{100 * r['action_accuracy']:.1f} | {100 * r['collision_rate']:.1f} |"
        )
    (out / "probes.md").write_text("\n".join(lines) + "\n")
    return rows


def write_tables(
    out: Path,
    name: str,
    learner: dict,
    rw: dict | None,
    env,
    params,
    learner_s: float,
    *,
    where: str = "held-out",
    verbose: bool = True,
    source: dict | None = None,
) -> dict:
    """Tables of a policy's episode records beside the random walk's (`rw`; None when the
    policy is the random walk), printed and written to ``out/{tables.md, tables.json,
    episodes.json, episodes_random_walk.json}``. Shared by the main job and the baselines.
    `source`: the episode file the episodes came from (``meta["episodes_file"]``)."""

    episodes = int(np.asarray(learner["success"]).shape[0])
    device = jax.devices()[0].device_kind
    tables = {
        "learner": rollouts.summary_tables(learner, env.bank),
        "random_walk": rollouts.summary_tables(learner if rw is None else rw, env.bank),
        "meta": {
            "variant": name,
            "episodes": episodes,
            "max_steps": int(params.max_steps),
            "device": device,
            "scenes": list(env.bank.scene_names),
        },
    }
    if source is not None:
        tables["meta"]["episodes_file"] = source
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "episodes.json").write_text(json.dumps(rollouts.records_to_json(learner, env.bank)))
    (out / "episodes_random_walk.json").write_text(
        json.dumps(rollouts.records_to_json(learner if rw is None else rw, env.bank))
    )
    (out / "tables.json").write_text(json.dumps(tables, indent=2, default=float))
    rows = {name: tables["learner"]}
    if rw is not None:
        rows["random walk"] = tables["random_walk"]
    md = rollouts.comparison_markdown(rows)
    detail = tables["learner"]["markdown"]
    (out / "tables.md").write_text(f"{md}\n\n## {name}: per room type and per target\n\n{detail}\n")
    if verbose:
        print(
            f"\nEvaluation on {len(env.bank.scene_names)} {where} scenes: {episodes} episodes, "
            f"max {params.max_steps} steps, {device} ({learner_s:.1f} s for {name}'s "
            f"episodes, compilation included):\n"
        )
        print(md)
        print(f"\n(per room type and per target: {out / 'tables.md'})")
    return tables


# ----------------------------------------------------------------------------- strips
def rollout_trace(
    env, params, policy_fn, key, num_episodes: int, max_steps: int, policy_state=None
) -> list[dict]:
    """A few episodes step by step on the host, every frame kept (for strips and videos, not
    for metrics); finished episodes stay frozen while the others go on.

    `policy_fn` is a `rollouts.run_episodes` policy, `policy_state` its initial carry (e.g.
    ``policy.initial_state(num_episodes)`` for a recurrent baseline). Returns one dict per
    episode: ``scene``, ``target``, ``goal`` (slot) int, ``frames [T+1, S, S, 3] uint8`` (the
    view after each action, the first at the start), ``goal_rgb [S, S, 3] uint8``, ``poses
    [T+1, 3]`` (row, col, heading), ``actions [T]`` int, ``success`` bool.
    """
    reset = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    policy = jax.jit(policy_fn)
    k_reset, k_run = jax.random.split(key)
    obs, state = reset(jax.random.split(k_reset, num_episodes), params)
    first = state
    prev = jnp.full((num_episodes,), -1, jnp.int32)
    # A feature env (`features.FeatureTableEnv`) has no image in its obs: render the frames.
    render = jax.jit(jax.vmap(lambda s: env.render_pose(s.scene, s.pos, s.heading, params)[0]))
    view = lambda obs, st: np.asarray(obs["rgb"] if "rgb" in obs else render(st))
    frames, poses, actions = [view(obs, state)], [_pose(state)], []
    done_at = np.full(num_episodes, -1)
    success = np.zeros(num_episodes, bool)
    pstate = policy_state
    for t in range(max_steps):
        k_act, k_step = jax.random.split(jax.random.fold_in(k_run, t))
        action, pstate = policy(pstate, obs, prev, k_act)
        obs, state, _, term, trunc, info = step(
            jax.random.split(k_step, num_episodes), state, action, params
        )
        frames.append(view(obs, state))
        poses.append(_pose(state))
        actions.append(np.asarray(action))
        done = np.asarray(term | trunc)
        newly = done & (done_at < 0)
        success[newly] = np.asarray(info["success"])[newly]
        done_at[newly] = t + 1
        prev = action
        if (done_at >= 0).all():
            break
    frames, poses, actions = (np.stack(x, 1) for x in (frames, poses, actions))
    goal_rgb = np.asarray(
        first.goal_rgb if "rgb" in obs else jax.vmap(lambda s: env.goal_view(s, params))(first)
    )
    out = []
    for i in range(num_episodes):
        end = done_at[i] if done_at[i] >= 0 else frames.shape[1] - 1
        out.append(
            dict(
                scene=int(first.scene[i]),
                target=int(first.target[i]),
                goal=int(first.goal[i]),
                frames=frames[i, : end + 1],
                poses=poses[i, : end + 1],
                actions=actions[i, :end],
                goal_rgb=goal_rgb[i],
                success=bool(success[i]),
            )
        )
    return out


def _pose(state) -> np.ndarray:
    return np.concatenate([np.asarray(state.pos), np.asarray(state.heading)[:, None]], -1)


def draw_strip(bank, episodes: list[dict], out: Path, frames_per_episode: int = 5) -> Path:
    """One row per episode: the goal view, first-person frames along the way, and the top-down
    path over the free cells (like the paper's Figure 13)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(episodes)
    cols = frames_per_episode + 2
    fig, axes = plt.subplots(n, cols, figsize=(1.9 * cols, 2.0 * n), squeeze=False)
    for row, ep in zip(axes, episodes, strict=True):
        s = ep["scene"]
        name = bank.scene_names[s] if bank.scene_names else str(s)
        tcat = int(np.asarray(bank.target_category)[s, ep["target"]])
        tname = categories.CATEGORIES[tcat] if tcat >= 0 else "?"
        row[0].imshow(ep["goal_rgb"])
        row[0].set_title(f"goal: {tname}", fontsize=7)
        idx = np.linspace(0, len(ep["frames"]) - 1, frames_per_episode).round().astype(int)
        for ax, t in zip(row[1:-1], idx, strict=True):
            ax.imshow(ep["frames"][t])
            ax.set_title(f"t={t}", fontsize=7)
        ax = row[-1]
        free = np.asarray(bank.free[s])
        ax.imshow(free, origin="lower", cmap="Greys_r", vmin=-0.5, vmax=1.2)
        p = ep["poses"]
        ax.plot(p[:, 1], p[:, 0], "-", color="tab:blue", lw=1.5)
        ax.plot(p[0, 1], p[0, 0], "o", color="tab:green", ms=4)
        ax.plot(p[-1, 1], p[-1, 0], "x", color="tab:red", ms=5)
        g = ep["goal"]
        gp = np.asarray(bank.goal_pose)[s, ep["target"], int(g)] if np.ndim(g) == 0 else g
        ax.plot(gp[1], gp[0], "*", color="gold", ms=8, mec="k", mew=0.4)
        ax.set_title(f"{name} {'success' if ep['success'] else 'fail'}", fontsize=7)
        for a in row:
            a.set_xticks([])
            a.set_yticks([])
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
