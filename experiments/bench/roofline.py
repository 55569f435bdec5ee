"""A roofline for this device: its two ceilings, measured, and where a program sits under them.

- ``matmul_gflops``: the float32 matmul rate (a square matmul, best of a few sizes), the
  compute ceiling a convolution network can hope for here.
- ``bandwidth_gbs``: memory bandwidth, as a jitted in-place update ``x * a + b`` of a large
  float32 buffer that is donated, so every call rewrites the same pages (a fresh output
  buffer per call measures page faults, not DRAM: about 2.2 GB/s on the 2-core CPU).
- `place(cost, seconds, ceilings)`: a compiled program's FLOPs and bytes (XLA's own cost
  analysis) at a measured time -> achieved GFLOP/s, FLOPs per byte, the roofline bound
  ``min(matmul, bandwidth x FLOPs per byte)`` and the fractions of it and of the matmul rate.

A helper of the `step` suite, not a suite (`experiments.benchmark` skips it by name).
"""

from __future__ import annotations

import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np


def _best_time(fn, *args, repeats: int = 5) -> float:
    out = fn(*args)
    jax.block_until_ready(out)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return best


def matmul_gflops(sizes=(512, 1024, 2048), repeats: int = 5) -> dict[str, Any]:
    """Best float32 ``[n, n] @ [n, n]`` rate over `sizes`, GFLOP/s (2 n^3 FLOPs a call)."""
    rates = {}
    for n in sizes:
        a = jnp.asarray(np.random.default_rng(0).normal(size=(n, n)), jnp.float32)
        f = jax.jit(lambda x, y: x @ y)
        rates[n] = 2 * n**3 / _best_time(f, a, a, repeats=repeats) / 1e9
    return {"matmul_gflops": max(rates.values()), "matmul_gflops_by_size": rates}


def bandwidth_gbs(sizes_mb=(64, 256, 512), repeats: int = 5) -> dict[str, Any]:
    """Best in-place ``x * a + b`` rate over buffers of `sizes_mb`, GB/s (read + write)."""
    rates = {}
    f = jax.jit(lambda x: x * 1.0001 + 1e-4, donate_argnums=(0,))
    for mb in sizes_mb:
        x = jnp.zeros((mb * 2**20 // 4,), jnp.float32)
        x = f(x)  # compile, and touch the pages once
        jax.block_until_ready(x)
        best = float("inf")
        for _ in range(repeats):
            t0 = time.perf_counter()
            x = f(x)
            jax.block_until_ready(x)
            best = min(best, time.perf_counter() - t0)
        rates[mb] = 2 * x.size * 4 / best / 1e9
        del x
    return {"bandwidth_gbs": max(rates.values()), "bandwidth_gbs_by_mb": rates}


def ceilings(quick: bool = False) -> dict[str, Any]:
    """Both ceilings of this device, measured now (smaller sizes with `quick`)."""
    if quick:
        return {**matmul_gflops((256,), 2), **bandwidth_gbs((16,), 2)}
    return {**matmul_gflops(), **bandwidth_gbs()}


def cost(compiled) -> dict[str, float]:
    """``{"flops", "bytes"}`` of a compiled program (XLA's cost analysis; a list on some
    versions)."""
    ca = compiled.cost_analysis()
    if isinstance(ca, list | tuple):
        ca = ca[0]
    return {"flops": float(ca.get("flops", 0.0)), "bytes": float(ca.get("bytes accessed", 0.0))}


def place(flops: float, nbytes: float, seconds: float, ceil: dict[str, Any]) -> dict[str, float]:
    """Where a program of `flops` and `nbytes` run in `seconds` sits under `ceil`."""
    achieved = flops / seconds / 1e9
    intensity = flops / max(nbytes, 1.0)
    bound = min(ceil["matmul_gflops"], ceil["bandwidth_gbs"] * intensity)
    return {
        "achieved_gflops": achieved,
        "flops_per_byte": intensity,
        "roofline_gflops": bound,
        "roofline_fraction": achieved / bound if bound else float("nan"),
        "matmul_fraction": achieved / ceil["matmul_gflops"],
    }
