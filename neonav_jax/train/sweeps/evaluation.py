"""A sweep group's evaluation: its R learners on the same episodes in one program, and the
final evaluation that writes each run's ``eval/`` folder as a single run's would be.

`make_group_eval` vmaps `rollouts.episodes_fn` over the stacked train states; `evaluate_group`
compiles it once per size (or, over `rollouts.COMPACT_EVERY` steps, plays the runs one by one);
`final_evaluation` runs each learner and the random walk at every step budget and writes the
tables that `evaluation.final_evaluation` writes for a single run.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import jax
import numpy as np

from neonav_jax import evaluation, rollouts
from neonav_jax.train import loop, parallel

__all__ = ["make_group_eval", "evaluate_group", "final_evaluation"]


def make_group_eval(env, act_fn, episodes: int, max_steps: int, greedy: bool = True, mesh=None):
    """Evaluation of R learners on the same episodes in one program.

    Returns `fn(params, key, train_states) -> records` with ``[R, E]`` arrays: the jitted
    episode loop of `rollouts.run_episodes`, vmapped over the stacked train states, which ride
    in the policy state (`evaluation.make_policy`, greedy or sampling as `config.eval.greedy`).
    """

    def policy(train_state, obs, prev_action, key):
        act, _ = evaluation.make_policy(act_fn, train_state, greedy)(None, obs, prev_action, key)
        return act, train_state

    run = rollouts.episodes_fn(env, policy, int(episodes), int(max_steps))
    return jax.jit(parallel.over_runs(run, (None, None, 0), mesh))


def evaluate_group(
    env,
    params,
    act_fn,
    train_states,
    key,
    episodes: int,
    max_steps: int,
    greedy: bool = True,
    mesh=None,
    programs: dict | None = None,
):
    """Per-run records (numpy dicts, as `rollouts.run_episodes` returns) for R stacked learners.
    ``wall_time_s`` is each run's share of the vmapped program's time (compilation excluded).
    Over `rollouts.COMPACT_EVERY` steps (Table 4's 1000) the runs go one by one through
    `rollouts.run_episodes`, which drops finished episodes from the batch as it goes.
    `programs` (a dict) keeps the compiled evaluation for the next call with the same sizes
    (a ``run_by_run`` group's next run: no second trace and compile)."""
    if max_steps > rollouts.COMPACT_EVERY:

        def policy(whole, obs, prev_action, key):  # the learner an argument: one program
            act_fn_ = evaluation.make_policy(act_fn, whole.value, greedy)
            return act_fn_(None, obs, prev_action, key)[0], whole

        n = int(jax.tree_util.tree_leaves(train_states)[0].shape[0])
        return [
            rollouts.run_episodes(
                env, params, policy, key, episodes, max_steps,
                rollouts.Whole(parallel.unstack(train_states, i)),
            )
            for i in range(n)
        ]  # fmt: skip
    programs = {} if programs is None else programs
    name = ("eval", int(episodes), int(max_steps), bool(greedy))
    if name not in programs:
        fn = make_group_eval(env, act_fn, episodes, max_steps, greedy, mesh)
        programs[name] = fn.lower(params, key, train_states).compile()
    compiled = programs[name]
    t0 = time.perf_counter()
    out = jax.block_until_ready(compiled(params, key, train_states))
    wall = time.perf_counter() - t0
    out = {k: np.asarray(v) for k, v in out.items()}  # sliced on the host, not by XLA
    n = int(jax.tree_util.tree_leaves(out)[0].shape[0])
    records = []
    for i in range(n):
        r = {k: v[i] for k, v in out.items()}
        r["max_steps"] = int(max_steps)
        r["wall_time_s"] = wall / n
        records.append(r)
    return records


def _write_eval(out: Path, name: str, learner: dict, rw: dict, bank, meta: dict) -> dict:
    """The files `evaluation.final_evaluation` writes, for one run of a sweep."""
    tables = {
        "learner": rollouts.summary_tables(learner, bank),
        "random_walk": rollouts.summary_tables(rw, bank),
        "meta": {**meta, "variant": name, "scenes": list(bank.scene_names)},
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "episodes.json").write_text(json.dumps(rollouts.records_to_json(learner, bank)))
    (out / "episodes_random_walk.json").write_text(json.dumps(rollouts.records_to_json(rw, bank)))
    (out / "tables.json").write_text(json.dumps(tables, indent=2, default=float))
    md = rollouts.comparison_markdown(
        {name: tables["learner"], "random walk": tables["random_walk"]}
    )
    detail = tables["learner"]["markdown"]
    (out / "tables.md").write_text(f"{md}\n\n## {name}: per room type and per target\n\n{detail}\n")
    return tables


def final_evaluation(
    cfg0,
    gdir: Path,
    world,
    act_fn,
    train_states,
    step: int,
    extra_budgets,
    results,
    writers,
    mesh,
    programs: dict | None = None,
    train_episodes: int = 0,
) -> None:
    """Each run and the random walk on the same test episodes, at ``config.eval.max_steps``
    and each of `extra_budgets`; tables in each run's ``eval/`` (``eval/test-step<N>-max<M>/``
    for the extra budgets), the first budget's overall metrics to its metrics.jsonl. With
    `train_episodes` (the sweep's ``train_rooms_episodes``) each run also plays that many
    episodes in the training rooms: ``tables["train_rooms"]`` (SR, SPL, action accuracy).
    `programs` (a dict shared by a group's calls) keeps the compiled evaluations and the
    random walk's records per budget: the walk's episodes are the same for every run."""
    programs = {} if programs is None else programs
    _, test_env, env_params = world
    budgets = [int(cfg0.eval.max_steps), *extra_budgets]
    key = jax.random.PRNGKey(cfg0.eval.seed)
    for budget in dict.fromkeys(budgets):
        params = evaluation.eval_params(cfg0, env_params, budget)
        per_run = evaluate_group(
            test_env,
            params,
            act_fn,
            train_states,
            key,
            cfg0.eval.episodes,
            budget,
            cfg0.eval.greedy,
            mesh,
            programs,
        )
        walk = ("random walk", int(cfg0.eval.episodes), budget)
        if walk not in programs:
            programs[walk] = rollouts.run_episodes(
                test_env, params, rollouts.random_policy, key, cfg0.eval.episodes, budget
            )
        rw = programs[walk]
        meta = {
            "episodes": int(cfg0.eval.episodes),
            "max_steps": budget,
            "device": jax.devices()[0].device_kind,
            "sweep_group": gdir.name,
        }
        for res, rec, writer in zip(results, per_run, writers, strict=True):
            run = res["run"]
            rdir = gdir / run.name
            first = budget == budgets[0]
            out = rdir / "eval" if first else rdir / "eval" / f"test-step{step}-max{budget}"
            tables = _write_eval(out, run.options.model.variant, rec, rw, test_env.bank, meta)
            if first:
                loop.write_eval(writer, step, tables["learner"]["overall"])
                res["eval"] = tables["learner"]["overall"]
            else:
                res.setdefault("eval_budgets", {})[budget] = tables["learner"]["overall"]
    if train_episodes:
        params = evaluation.eval_params(cfg0, env_params, budgets[0])
        seen = evaluate_group(
            world[0], params, act_fn, train_states, key, train_episodes, budgets[0],
            cfg0.eval.greedy, mesh, programs,
        )  # fmt: skip
        for res, rec in zip(results, seen, strict=True):
            o = rollouts.summary_tables(rec, world[0].bank)["overall"]
            rooms = {k: float(o[k]) for k in ("sr", "spl", "action_accuracy")}
            res["train_rooms"] = dict(rooms, episodes=train_episodes)
            path = gdir / res["run"].name / "eval" / "tables.json"
            tables = json.loads(path.read_text())
            tables["train_rooms"] = res["train_rooms"]
            path.write_text(json.dumps(tables, indent=2, default=float))
