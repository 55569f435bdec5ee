"""Sweeps: many imitation runs trained together inside one compiled program (PureJaxRL style).

A sweep config (`sweeps.config`: numeric axes, structural groups) expands into groups of R
runs. Every group is one compiled program: ``jax.vmap`` of `imitation.make_train_chunk` over
the stacked carries, keys and `losses.LossWeights` of its R runs (the learning rate rides in
each run's optimizer state, `optax.inject_hyperparams`). Each run starts exactly as
`trainer.train_and_evaluate` starts the same single config, so the vmapped runs equal the runs
made one by one, to float tolerance (tested). This module trains the groups one after another
(`run_sweep`); `sweeps.evaluation` evaluates a group's learners together and writes their tables;
`sweeps.summary` makes the table over settings.

Workdir layout::

    W/config.json                    the sweep config (a rerun resumes; another config refuses)
    W/summary.{md,json,csv}          one row per setting: mean and spread over seeds
    W/<group>/checkpoints/<step>/    the group's R runs, stacked (resumed exactly); with
                                     run_by_run, checkpoints/<run>/<step>/ per run
    W/<group>/runs.json, timing.jsonl
    W/<group>/<run>/                 a single-run workdir: config.json, metrics.jsonl,
                                     learning_curves.png, checkpoints/ (final), eval/tables.json,
                                     eval/test-step<N>-max<M>/ for each extra step budget

so `experiments.evaluate --workdir W/<group>/<run>` and `experiments.reproduce` read a run of a
sweep as they read a single run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from neonav_jax import evaluation, losses, rollouts
from neonav_jax.config import ConfigError
from neonav_jax.tables import encoder
from neonav_jax.train import build, imitation, loop, parallel
from neonav_jax.train.checkpoint import Checkpointer
from neonav_jax.train.imitation.trainer import feature_world
from neonav_jax.train.sweeps.config import Run, Sweep, decode_sweep
from neonav_jax.train.sweeps.evaluation import final_evaluation, make_group_eval
from neonav_jax.train.sweeps.summary import summarise_sweep, write_summary
from neonav_jax.train.writer import read_jsonl

__all__ = [
    "set_learning_rate",
    "init_group",
    "make_group_chunk",
    "algorithm",
    "run_group",
    "run_sweep",
]


# ----------------------------------------------------------------------------- a group's program
def set_learning_rate(opt_state: Any, lr: float) -> Any:
    """`opt_state` with every `inject_hyperparams` learning rate set to `lr` (same dtype)."""

    def walk(node):
        if hasattr(node, "hyperparams") and "learning_rate" in node.hyperparams:
            old = node.hyperparams["learning_rate"]
            hp = {**node.hyperparams, "learning_rate": jnp.asarray(lr, jnp.asarray(old).dtype)}
            return node._replace(hyperparams=hp)
        if isinstance(node, tuple) and not hasattr(node, "_fields"):
            return tuple(walk(n) for n in node)
        if isinstance(node, tuple):  # another NamedTuple state: walk its fields
            return node._replace(**{f: walk(getattr(node, f)) for f in node._fields})
        return node

    return walk(opt_state)


def init_group(runs: Sequence[Run], train_env, env_params, model):
    """Stacked carry, train keys and loss weights of `runs`, each run started exactly as
    `trainer.train_and_evaluate` starts its config (same key splits, same init)."""
    carries, keys, weights, tx = [], [], [], None
    for run in runs:
        cfg = run.options
        k_init, k_env, k_train = jax.random.split(jax.random.PRNGKey(cfg.seed), 3)
        state = build.create_train_state(model, cfg, k_init)
        # One optimizer object for the group (its static part); each run's learning rate is in
        # its own optimizer state, where inject_hyperparams reads it.
        tx = tx or state.tx
        state = state.replace(tx=tx)
        state = state.replace(
            opt_state=set_learning_rate(state.opt_state, cfg.optimizer.learning_rate)
        )
        carries.append(imitation.init_carry(train_env, env_params, state, k_env, cfg.num_envs))
        keys.append(k_train)
        weights.append(losses.LossWeights.create(**dict(cfg.loss.weights)))
    return parallel.stack(carries), parallel.stack(keys), parallel.stack(weights)


def make_group_chunk(train_env, env_params, loss_fn, act_fn, opts, vmapped: bool = True, mesh=None):
    """The training chunk vmapped over runs, the runs split over `mesh`
    (`parallel.over_runs`), the carry donated; ``vmapped=False`` gives the single-run program
    (benchmarks). ``config.chunk_loop``: "scan" vmaps `imitation.make_train_chunk`
    (``in_axes=(0, 0, None, 0)``); "host" loops in Python over the vmapped
    `imitation.make_one_step`. Metrics are ``[R, steps]`` either way."""
    kwargs = imitation.step_kwargs(opts)
    if opts.chunk_loop == "host":
        step = imitation.make_one_step(train_env, env_params, loss_fn, act_fn, **kwargs)
        if vmapped:
            step = parallel.over_runs(step, (0, None, 0, 0), mesh)
        return imitation.make_host_chunk(step, opts.steps_per_chunk, stack_axis=int(vmapped))
    chunk = imitation.make_train_chunk(
        train_env, env_params, loss_fn, act_fn, opts.steps_per_chunk, **kwargs
    )
    if vmapped:
        chunk = parallel.over_runs(chunk, (0, 0, None, 0), mesh)
    return jax.jit(chunk, donate_argnums=(0,))


# ----------------------------------------------------------------------------- the run
def _group_dir(workdir: Path, group: str) -> Path:
    return workdir / group


def algorithm(
    spec: Sweep,
    runs: Sequence[Run],
    world,
    learner,
    mesh,
    status: dict,
    save_status,
    gdir,
    programs: dict | None = None,
):
    """A group's R runs as one `loop.Algorithm`: the vmapped chunk, a metric folder per run, a
    run that diverges marked in `status` (``diverged_at``, ``diverged_term``) while the others
    go on, and at the end each run's final learner saved as a single-run checkpoint.

    `programs` (a dict) holds the group's jitted chunk, evaluations and random-walk records
    across calls: a ``run_by_run`` group's runs differ only in data (seed, loss weights,
    learning rate, all arrays), so its second run traces and compiles nothing again."""
    programs = {} if programs is None else programs
    cfg0 = runs[0].options
    train_env, test_env, env_params = world
    model, loss_fn, act_fn, _ = learner
    carry, train_keys, weights = init_group(runs, train_env, env_params, model)
    # The optimizer is a static field of the train state, part of the jitted chunk's cache key:
    # one object for the group's calls (the same transformation; learning rates are state).
    tx = programs.setdefault("tx", carry.train_state.tx)
    carry = carry.replace(train_state=carry.train_state.replace(tx=tx))
    train_keys, weights = parallel.shard_batch_axis((train_keys, weights), mesh)
    if "chunk" not in programs:
        programs["chunk"] = make_group_chunk(
            train_env, env_params, loss_fn, act_fn, cfg0, mesh=mesh
        )
    chunk_fn = programs["chunk"]

    def evaluate_during(c) -> list[dict]:
        params = evaluation.eval_params(cfg0, env_params)
        if "during" not in programs:  # compiled once, at the first evaluation
            programs["during"] = make_group_eval(
                test_env,
                act_fn,
                cfg0.eval.episodes_during_training,
                params.max_steps,
                cfg0.eval.greedy,
                mesh,
            )
        during = programs["during"]
        out = jax.device_get(during(params, jax.random.PRNGKey(cfg0.eval.seed), c.train_state))
        tables = []
        for i in range(len(runs)):
            rec = {k: np.asarray(v[i]) for k, v in out.items()}
            rec["max_steps"] = int(params.max_steps)
            tables.append(rollouts.summary_tables(rec, test_env.bank)["overall"])
        return tables

    def on_diverged(i: int, step: int, term: str) -> None:
        st = status[runs[i].name]
        if st.get("diverged_at") is None:
            st["diverged_at"], st["diverged_term"] = step, term
            save_status()
            print(f"[sweep {gdir.name}] run {runs[i].name}: {term!r} not finite at step {step}; "
                  "the other runs go on")  # fmt: skip

    def finish(c, step: int, writers, summaries) -> list[dict]:
        results = []
        for i, run in enumerate(runs):
            # Each run's final learner and world as a single-run checkpoint (experiments.evaluate).
            rc = Checkpointer(gdir / run.name / "checkpoints", keep=1)
            if step not in rc.all_steps():  # saved already when an evaluation was cut short
                rc.save(step, imitation.checkpoint_items(parallel.unstack(c, i)))
            rc.close()
            records = read_jsonl(gdir / run.name / "metrics.jsonl")
            trained = [r for r in records if any(k.startswith("train/") for k in r)]
            results.append({"run": run, "train": trained[-1] if trained else {}})
        if cfg0.eval.at_end:
            budgets = list(spec.extra_eval_max_steps)
            final_evaluation(
                cfg0, gdir, world, act_fn, c.train_state, step, budgets, results, writers, mesh,
                programs, train_episodes=spec.train_rooms_episodes,
            )  # fmt: skip
        return results

    def chunk(c, start):
        c, metrics = chunk_fn(c, train_keys, start, weights)
        if len(runs) == 1:  # the driver takes one run's metrics as [steps]
            metrics = jax.tree_util.tree_map(lambda m: m[0], metrics)
        return c, metrics

    label = f"{len(runs)} runs" if len(runs) > 1 else runs[0].name
    return loop.Algorithm(
        name=f"sweep {gdir.name} ({label})",
        carry=carry,
        chunk=chunk,
        to_items=imitation.checkpoint_items,
        from_items=lambda items: parallel.shard_batch_axis(imitation.carry_from_items(items), mesh),
        summarise=imitation.summarise,
        postfix=lambda s: dict(loss=f"{s['loss']:.3f}"),
        frames_per_step=cfg0.num_envs,
        evaluate=evaluate_during,
        finish=finish,
        num_runs=len(runs),
        on_diverged=on_diverged,
    )


def _world_key(opts) -> str:
    """What `build.build_world` reads: groups that agree on it share one world."""
    keys = ("data", "env", "env_params", "seed", "view_table", "view_table_max_mb")
    plain = lambda v: dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v  # noqa: E731
    world = {k: plain(getattr(opts, k)) for k in keys}
    if build.frozen_features(opts):  # the encoder is part of the world: its backbone too
        feats = {k: v for k, v in plain(opts.features).items() if k != "dropout"}  # heads'
        world.update(features=feats, variant=opts.model.variant)
        world.update(backbone=dict(opts.model.backbone_kwargs))
    return json.dumps(world, default=str, sort_keys=True)


def _build_world(opts, workdir: Path, key: str):
    """`build.build_world`, or on the frozen-feature path the encoder (made once per world
    under ``W/encoders/<digest>/``, resumable) and its feature tables."""
    if not build.frozen_features(opts):
        return build.build_world(opts)
    folder = _encoder_dir(workdir, key)
    folder.mkdir(parents=True, exist_ok=True)
    return feature_world(opts, folder)


def _encoder_dir(workdir: Path, key: str) -> Path:
    return workdir / "encoders" / hashlib.sha256(key.encode()).hexdigest()[:12]


def run_group(
    spec: Sweep, group: str, workdir: Path, resume: bool, *, verbose: bool = True, worlds=None
) -> list[dict]:
    """Train (or resume) and evaluate one group's runs together; returns one record per run.
    `worlds` (a dict) keeps the worlds built so far, so that groups of one world (the
    structural variants of a model) build its banks and view tables once."""
    runs = spec.groups[group]
    cfg0 = runs[0].options
    gdir = _group_dir(workdir, group)
    gdir.mkdir(parents=True, exist_ok=True)
    loop.check_chunking(cfg0)
    worlds = {} if worlds is None else worlds
    key = _world_key(cfg0)
    if key not in worlds:
        worlds[key] = _build_world(cfg0, workdir, key)
    world = worlds[key]
    learner = build.build_learner(cfg0)
    # The run axis split over the local devices: each device trains whole runs (identity on one).
    mesh = parallel.runs_mesh(1 if spec.run_by_run else len(runs))
    if verbose and mesh.devices.size > 1:
        print(f"[sweep {group}] {len(runs)} runs over {mesh.devices.size} devices")

    # One program for the R runs, or (``sweep.run_by_run``) the runs one after another, each
    # with its own checkpoints under checkpoints/<run>/ and its record in <run>/record.json.
    by_run = spec.run_by_run
    parts = [[r] for r in runs] if by_run else [list(runs)]
    ckpt_dir = lambda part: gdir / "checkpoints" / (part[0].name if by_run else "")

    # What the driver will resume from, to keep the runs' divergence records up to that step.
    start = {
        r.name: (Checkpointer(ckpt_dir(part)).latest_step() or 0) if resume else 0
        for part in parts
        for r in part
    }
    status_path = gdir / "runs.json"
    status = {}
    if any(start.values()) and status_path.exists():
        status = {r["name"]: r for r in json.loads(status_path.read_text())["runs"]}
    enc_file = _encoder_dir(workdir, key) / encoder.ENCODER_FILE
    for run in runs:
        (gdir / run.name).mkdir(parents=True, exist_ok=True)
        (gdir / run.name / "config.json").write_text(run.options.source)
        if enc_file.exists():  # frozen path: the run folder evaluates alone (experiments.evaluate)
            shutil.copyfile(enc_file, gdir / run.name / encoder.ENCODER_FILE)
        st = status.get(run.name, {})
        if st.get("diverged_at") is not None and st["diverged_at"] > start[run.name]:
            st = {}
        status[run.name] = {"name": run.name, "values": run.values, **st}

    def save_status():
        status_path.write_text(
            json.dumps({"group": group, "runs": [status[r.name] for r in runs]}, indent=2)
        )

    save_status()
    records, programs = [], {}  # one group's programs, shared by its parts
    for part in parts:
        done = gdir / part[0].name / "record.json"
        if by_run and resume and done.exists():  # this run finished in an earlier call
            records.append(json.loads(done.read_text()))
            continue
        algo = algorithm(spec, part, world, learner, mesh, status, save_status, gdir, programs)
        timing = gdir / part[0].name if by_run else gdir
        paths = loop.Paths(ckpt_dir(part), [gdir / r.name for r in part], timing)
        results = loop.run(algo, cfg0, paths, resume, verbose=verbose)
        if isinstance(results, dict):  # interrupted
            return [results]
        out = [_run_record(group, r, status) for r in results]
        if by_run:
            done.write_text(json.dumps(out[0], indent=2, default=float))
        records.extend(out)
    return records


def _run_record(group: str, res: dict, status: dict) -> dict:
    run = res["run"]
    train = {k[len("train/") :]: v for k, v in res["train"].items() if k.startswith("train/")}
    st = status.get(run.name, {})
    return {
        "group": group,
        "run": run.name,
        "variant": run.options.model.variant,
        "values": run.values,
        "diverged_at": st.get("diverged_at"),
        "diverged_term": st.get("diverged_term"),
        "train": train,
        "eval": res.get("eval", {}),
        "eval_budgets": {str(k): v for k, v in res.get("eval_budgets", {}).items()},
    }


def run_sweep(
    sweep,
    workdir: str | Path,
    force: bool = False,
    *,
    verbose: bool = True,
    only: list[str] | tuple[str, ...] | None = None,
) -> dict:
    """Every group of the sweep, one after another (each one compiled program), then the
    summary table; a rerun of the same sweep skips the groups that finished (their records
    in ``<group>/records.json``) and resumes the others from their checkpoints. `only`: just
    those groups, as one of several processes sharing the workdir; the summary is written by
    the call that finds every group's records there (the others return ``"pending"``)."""
    workdir = Path(workdir)
    spec = decode_sweep(sweep)  # expand (and check) everything before any work
    names = list(spec.groups)
    if only is not None and (not only or set(only) - set(names)):
        raise ConfigError(f"groups {sorted(only)}: the sweep's groups are {', '.join(names)}")
    resume = loop.prepare_workdir(spec.source, workdir, force)
    by_group, worlds = {}, {}
    done = {g: _group_dir(workdir, g) / "records.json" for g in names}
    t0 = time.perf_counter()
    for g in names if only is None else [g for g in names if g in only]:
        if resume and done[g].exists():  # trained and evaluated by an earlier call
            if verbose:
                print(f"[sweep {g}] finished earlier: {done[g]}")
            continue
        out = run_group(spec, g, workdir, resume, verbose=verbose, worlds=worlds)
        if out and "interrupted_at" in out[0]:
            return {"interrupted_at": out[0]["interrupted_at"], "group": g}
        loop.write_atomic(done[g], json.dumps(out, indent=2, default=float))  # read by others
        by_group[g] = out
    pending = [g for g in names if not done[g].exists()]
    if pending:  # other processes' groups, still training
        return {"runs": [r for out in by_group.values() for r in out], "pending": pending}
    records = [r for g in names for r in by_group.get(g) or json.loads(done[g].read_text())]
    (workdir / "runs.json").write_text(json.dumps(records, indent=2, default=float))
    table = summarise_sweep(records, seed_axis="seed")
    write_summary(table, workdir)
    if verbose:
        print(
            f"\nSweep: {len(records)} runs in {len(names)} groups, "
            f"{time.perf_counter() - t0:.0f} s ({jax.devices()[0].device_kind}):\n"
        )
        print(table["markdown"])
    return {"runs": records, "summary": table}
