"""The `train` suite's ``memory`` part: per backbone x dtype, the largest batch whose training
step compiles and runs (an OOM caught), found by doubling from the step batch, the first probe
and the compiled memory analysis predicting the limit.

A helper of `experiments/bench/train.py`, not a suite.
"""

from __future__ import annotations

import gc
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from experiments.bench.train_parts import common as tc

__all__ = ["OOM_MARKERS", "search_max_batch", "maxbatch_one", "memory_part"]

OOM_MARKERS = ("RESOURCE_EXHAUSTED", "Out of memory", "out of memory", "OOM")


def _is_oom(e: BaseException) -> bool:
    return any(m in str(e) for m in OOM_MARKERS)


def _try_batch(b: int, args, learner) -> dict[str, Any]:
    """Compile and run one step at batch b: ``{"ok": bool, ...}``; an OOM is caught."""
    key = jax.random.key(args.seed)
    size = tc.step_image_size(args)
    t = time.perf_counter()
    state = batch = compiled = None
    try:
        state = tc.init_state(learner, args)
        batch_np = tc.random_batch(np.random.default_rng(b), b, size)
        batch = jax.tree.map(jnp.asarray, batch_np)
        compiled, _, _ = tc.compile_step(learner, state, batch, args, key)
        mem = tc.memory_analysis(compiled)
        state, metrics = compiled(state, batch, key, learner[4])
        jax.block_until_ready(metrics["loss"])
        res = {"ok": True, "memory_analysis": mem}
    except Exception as e:  # noqa: BLE001 - only OOMs are expected; others re-raised
        if not _is_oom(e):
            raise
        res = {"ok": False, "error": str(e).splitlines()[0][:300]}
    finally:
        tc.forget_step(learner, (b, size, size, 3))  # one-off programs
    del state, batch, compiled
    gc.collect()
    res["batch"], res["seconds"] = b, time.perf_counter() - t
    return res


def search_max_batch(
    try_fn, start: int, limit: int, over, *, bytes_limit=None, start_total=None
) -> dict[str, Any]:
    """Largest batch in ``start * 2**k`` (<= ``limit``) for which ``try_fn(b)["ok"]``.

    ``start`` is known to fit. Doubles from it; after the first probe (``2 * start``), a line
    through the memory-analysis totals of ``start`` (``start_total``) and of that probe, against
    ``bytes_limit``, predicts the largest batch, and the next probe jumps to the largest
    doubling under the prediction. A failed probe halves back towards the largest success.
    Stops when a success and a failure at twice it bracket the answer, at ``limit``, or when
    ``over()``. Returns the largest success, the smallest failure and every probe.
    """
    ok, bad, predicted, tries = start, None, None, []
    b = 2 * start
    while b is not None and b <= limit and not over():
        r = try_fn(b)
        tries.append(r)
        if r["ok"]:
            ok = max(ok, b)
            total = (r.get("memory_analysis") or {}).get("total")
            if len(tries) == 1 and start_total and total and bytes_limit and total > start_total:
                per = (total - start_total) / (b - start)
                predicted = int(start + (bytes_limit - start_total) / per)
            nxt = 2 * b
            if len(tries) == 1 and predicted:
                while 2 * nxt <= min(predicted, limit):
                    nxt *= 2
            b = nxt if bad is None or nxt < bad else None
        else:
            bad = b if bad is None else min(bad, b)
            b = b // 2 if b // 2 > ok else None
    bracketed = bad is not None and bad <= 2 * ok
    if bracketed:
        stopped = None
    elif b is not None and b > limit:
        stopped = "limit"
    else:
        stopped = "time budget"
    return {
        "largest_ok": ok,
        "smallest_failed": bad,
        "bracketed": bracketed,
        "stopped_by": stopped,
        "predicted_from_memory_analysis": predicted,
        "tries": tries,
    }


def maxbatch_one(backbone: str, dtype: str, args, budget: tc.Budget, known: dict | None) -> dict:
    """`search_max_batch` from the step batch, one compiled and run step per probe."""
    learner = tc.backbone_learner(backbone, dtype, args)
    limit = args.maxbatch_limit or (4 * args.batch if args.quick else 1 << 16)
    bytes_limit = (tc.device_memory() or {}).get("bytes_limit")
    t0 = time.perf_counter()

    def try_fn(b):
        with budget.item("maxbatch"):
            return _try_batch(b, args, learner)

    def over():
        return time.perf_counter() - t0 > args.maxbatch_budget_s or not budget.allows("maxbatch")

    res = search_max_batch(
        try_fn,
        args.batch,
        limit,
        over,
        bytes_limit=bytes_limit,
        start_total=((known or {}).get("memory_analysis") or {}).get("total"),
    )
    return {
        "backbone": backbone,
        "dtype": dtype,
        **res,
        "bytes_limit": bytes_limit,
        "seconds": time.perf_counter() - t0,
    }


def memory_part(args, budget: tc.Budget, step_rows: list[dict], backbones, dtypes) -> dict:
    """`maxbatch_one` per ``--maxbatch-configs`` entry (default: every step config), seeded
    by the step part's memory analysis of the same config."""
    if args.maxbatch_configs:
        pairs = [tuple(s.split(":")) for s in args.maxbatch_configs.split(",") if s]
    else:
        pairs = [(b, d) for b in backbones for d in dtypes]
    tc.free_device_memory()
    known = {(r["backbone"], r["dtype"]): r["jax"] for r in step_rows}
    rows = []
    for backbone, dtype in pairs:
        if not budget.allows("maxbatch"):
            rows.append({"backbone": backbone, "dtype": dtype, **tc.skipped("maxbatch", budget)})
            continue
        row = maxbatch_one(backbone, dtype, args, budget, known.get((backbone, dtype)))
        rows.append(row)
        print(
            f"[train] max batch {backbone:14s} {dtype:8s}: fits {row['largest_ok']}, "
            f"fails {row['smallest_failed']}, predicted {row['predicted_from_memory_analysis']} "
            f"({row['seconds']:.0f} s; {budget.elapsed():.0f} s)",
            flush=True,
        )
    return {"rows": rows}
