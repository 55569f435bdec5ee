"""N runs vmapped in one program against the same N runs one after another.

    python -m experiments.benchmark sweep [--runs 4 --chunks 3 --models tiny,full]
    python -m experiments.benchmark sweep --quick      # CPU: the tiny model, 2 runs, 2 chunks

For each model size the N runs (seeds 0..N-1, the sweep's own initialisation,
`neonav_jax.train.sweeps.sweep.init_group`) train `--chunks` chunks of `steps_per_chunk` steps:
once as one vmapped program (`sweep.make_group_chunk`), once as N single-run programs called one
after another (the program `trainer.train_and_evaluate` runs). Reported per size: compile
seconds of each, wall seconds of the timed chunks (compilation excluded) and
``sequential_s / vmapped_s``, the speed-up of vmapping (> 1: the sweep is faster). With several
local devices also ``sharded_s``, the vmapped program with its runs split over them, and
``vmapped_s / sharded_s`` (the sweep's scaling over devices; --runs a multiple of the devices).
"tiny" is `experiments/configs/tiny.py`; "full" is `experiments/configs/neonav.py` (full ResNet-50,
64x64, 400-D latent) with `--full-envs` envs per run.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np

from neonav_jax.options import decode

ROOT = Path(__file__).resolve().parents[2]


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--runs", type=int, default=4, help="N runs")
    parser.add_argument("--chunks", type=int, default=3, help="timed chunks per run")
    parser.add_argument("--steps-per-chunk", type=int, default=10)
    parser.add_argument(
        "--models", default="tiny,full", help="comma-separated: tiny, default, full"
    )
    parser.add_argument(
        "--eval-episodes",
        type=int,
        default=0,
        help="also time the group's evaluation (E episodes of eval.max_steps steps), vmapped "
        "against one run after another (0: skip)",
    )
    parser.add_argument("--full-envs", type=int, default=64, help="envs per run, full model")


def _config(model: str, args):
    from neonav_jax.config import load_config

    name = {"tiny": "tiny.py", "default": "end_to_end.py", "full": "neonav.py"}[model]
    cfg = load_config(ROOT / "experiments" / "configs" / name)
    cfg.steps_per_chunk = args.steps_per_chunk
    if model == "full":
        cfg.num_envs = args.full_envs
    return cfg


def _block(tree):
    return jax.block_until_ready(tree)


def _compiled(fn, *args):
    """`fn` compiled for `args`. A host-loop chunk (`config.chunk_loop = "host"`, a Python loop
    over one jitted step) compiles at its first call, so it is called once here, on copies
    (its carry is donated)."""
    if hasattr(fn, "lower"):
        return fn.lower(*args).compile()
    _block(fn(*jax.tree_util.tree_map(jnp.copy, args)))
    return fn


def measure(model: str, args) -> dict[str, Any]:
    from neonav_jax.train import build, parallel
    from neonav_jax.train.sweeps import sweep
    from neonav_jax.train.sweeps.config import expand_runs

    cfg = _config(model, args)
    n = args.runs
    sweep_cfg = ml_collections.ConfigDict(
        dict(base=cfg, axes=dict(seed=list(range(n))), combine="product", groups=dict(main=()))
    )
    runs = expand_runs(sweep_cfg, "main")
    opts = decode(cfg)
    train_env, test_env, env_params = build.build_world(opts)
    model_, loss_fn, act_fn, _ = build.build_learner(opts)
    carry, keys, weights = sweep.init_group(runs, train_env, env_params, model_)
    singles = [parallel.unstack(carry, i) for i in range(n)]
    single_w = [parallel.unstack(weights, i) for i in range(n)]
    step0 = jnp.asarray(0, jnp.int32)

    vm = sweep.make_group_chunk(train_env, env_params, loss_fn, act_fn, opts, vmapped=True)
    t0 = time.perf_counter()
    vm_c = _compiled(vm, carry, keys, step0, weights)
    vm_compile = time.perf_counter() - t0
    one = sweep.make_group_chunk(train_env, env_params, loss_fn, act_fn, opts, vmapped=False)
    t0 = time.perf_counter()
    one_c = _compiled(one, singles[0], keys[0], step0, single_w[0])
    one_compile = time.perf_counter() - t0

    # Warm-up call each (first-call allocations), then the timed chunks.
    carry, _ = _block(vm_c(carry, keys, step0, weights))
    singles = [_block(one_c(c, keys[i], step0, single_w[i]))[0] for i, c in enumerate(singles)]
    t0 = time.perf_counter()
    for k in range(args.chunks):
        s = jnp.asarray((k + 1) * cfg.steps_per_chunk, jnp.int32)
        carry, _ = _block(vm_c(carry, keys, s, weights))
    vm_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for i in range(n):
        c = singles[i]
        for k in range(args.chunks):
            s = jnp.asarray((k + 1) * cfg.steps_per_chunk, jnp.int32)
            c, _ = _block(one_c(c, keys[i], s, single_w[i]))
    seq_s = time.perf_counter() - t0
    frames = n * args.chunks * cfg.steps_per_chunk * cfg.num_envs
    sharded = _time_sharded(runs, opts, train_env, env_params, model_, loss_fn, act_fn, args)
    evals = {}
    if args.eval_episodes:
        evals = _time_eval(cfg, runs, carry, test_env, env_params, act_fn, args)
    if sharded:
        sharded["speedup_sharded_over_one_device"] = vm_s / sharded["sharded_s"]
        sharded["frames_per_s_sharded"] = frames / sharded["sharded_s"]
    return {
        "model": model,
        "variant": cfg.model.variant,
        "runs": n,
        "num_envs": cfg.num_envs,
        "image_size": cfg.env.image_size,
        "chunks": args.chunks,
        "steps_per_chunk": cfg.steps_per_chunk,
        "compile_vmapped_s": vm_compile,
        "compile_single_s": one_compile,
        "vmapped_s": vm_s,
        "sequential_s": seq_s,
        "speedup_sequential_over_vmapped": seq_s / vm_s,
        "frames_per_s_vmapped": frames / vm_s,
        "frames_per_s_sequential": frames / seq_s,
        **sharded,
        **evals,
    }


def _time_eval(cfg, runs, carry, test_env, env_params, act_fn, args) -> dict:
    """The final evaluation of the trained group (`sweep_eval.evaluate_group`, the held-out bank):
    the vmapped program against each run through `rollouts.run_episodes` in turn (one
    program, the learner an argument). Seconds exclude compilation."""
    from neonav_jax import evaluation, rollouts
    from neonav_jax.train import parallel
    from neonav_jax.train.sweeps import evaluation as sweep_eval

    params = evaluation.eval_params(decode(cfg), env_params)
    key = jax.random.PRNGKey(0)
    e, steps = args.eval_episodes, int(cfg.eval.max_steps)
    vm = sweep_eval.evaluate_group(test_env, params, act_fn, carry.train_state, key, e, steps)

    def policy(whole, obs, prev_action, k):
        fn = evaluation.make_policy(act_fn, whole.value, True)
        return fn(None, obs, prev_action, k)[0], whole

    seq = [
        rollouts.run_episodes(
            test_env, params, policy, key, e, steps,
            rollouts.Whole(parallel.unstack(carry.train_state, i)),
        )
        for i in range(len(runs))
    ]  # fmt: skip
    pairs = zip(vm, seq, strict=True)
    same = all(np.array_equal(a[k], b[k]) for a, b in pairs for k in ("steps", "success"))
    vm_s = sum(r["wall_time_s"] for r in vm)
    seq_s = sum(r["wall_time_s"] for r in seq)
    return {
        "eval_episodes": e,
        "eval_max_steps": steps,
        "eval_vmapped_s": vm_s,
        "eval_sequential_s": seq_s,
        "eval_speedup_sequential_over_vmapped": seq_s / vm_s,
        "eval_same_records": bool(same),
    }


def _time_sharded(runs, opts, train_env, env_params, model, loss_fn, act_fn, args) -> dict:
    """The vmapped program again with its runs split over the local devices (the sweep's
    `parallel.runs_mesh` and `over_runs`); {} on one device."""
    from neonav_jax.train import parallel
    from neonav_jax.train.sweeps import sweep

    mesh = parallel.runs_mesh(len(runs))
    if mesh.devices.size == 1:
        return {}
    carry, keys, weights = sweep.init_group(runs, train_env, env_params, model)
    carry, keys, weights = parallel.shard_batch_axis((carry, keys, weights), mesh)
    step0 = jnp.asarray(0, jnp.int32)
    fn = sweep.make_group_chunk(train_env, env_params, loss_fn, act_fn, opts, mesh=mesh)
    t0 = time.perf_counter()
    compiled = _compiled(fn, carry, keys, step0, weights)
    compile_s = time.perf_counter() - t0
    carry, _ = _block(compiled(carry, keys, step0, weights))
    t0 = time.perf_counter()
    for k in range(args.chunks):
        s = jnp.asarray((k + 1) * opts.steps_per_chunk, jnp.int32)
        carry, _ = _block(compiled(carry, keys, s, weights))
    return {
        "devices": int(mesh.devices.size),
        "compile_sharded_s": compile_s,
        "sharded_s": time.perf_counter() - t0,
    }


def run(args) -> dict[str, Any]:
    if args.quick:
        args.runs, args.chunks, args.steps_per_chunk, args.models = 2, 2, 5, "tiny"
    out = {}
    for m in [s.strip() for s in args.models.split(",") if s.strip()]:
        if m not in ("tiny", "default", "full"):
            raise SystemExit(f"--models: unknown model {m!r} (tiny, default, full)")
        r = measure(m, args)
        print(
            f"[sweep {m}] {r['runs']} runs x {r['num_envs']} envs: vmapped {r['vmapped_s']:.2f} s,"
            f" one after another {r['sequential_s']:.2f} s, ratio "
            f"{r['speedup_sequential_over_vmapped']:.2f} (compile {r['compile_vmapped_s']:.0f} s"
            f" / {r['compile_single_s']:.0f} s)"
            + (
                f"; over {r['devices']} devices {r['sharded_s']:.2f} s, ratio "
                f"{r['speedup_sharded_over_one_device']:.2f}"
                if "sharded_s" in r
                else ""
            ),
            flush=True,
        )
        if "eval_vmapped_s" in r:
            print(
                f"[sweep {m}] evaluation, {r['eval_episodes']} episodes x {r['runs']} runs: "
                f"vmapped {r['eval_vmapped_s']:.2f} s, one after another "
                f"{r['eval_sequential_s']:.2f} s, ratio "
                f"{r['eval_speedup_sequential_over_vmapped']:.2f}",
                flush=True,
            )
        out[m] = r
    return out
