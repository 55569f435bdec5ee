"""The denominators of the `train` suite's fractions: the rates this device reaches on simple
kernels (``ceilings``) and the arithmetic of the renderer per image (``render_ops``).

A helper of `experiments/bench/train.py`, not a suite.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from experiments.bench import common

__all__ = ["SLAB_OPS", "ceilings", "render_ops"]

#: Operations per (ray, box) pair of `neonav_jax.env.render.cast_fused`, by kind.
SLAB_OPS = {
    "slab_mul": 6,  # t1, t2 = inv * lo, inv * hi per axis
    "slab_minmax": 6,  # near = min(t1, t2), far = max(t1, t2) per axis
    "combine_minmax": 4,  # t_near = max over axes, t_far = min over axes
    "hit_test": 3,  # max(t_near, 0), t_far >= it, & valid
    "select": 3,  # t_near >= 0, where(., t_near, t_far), where(hit, ., inf)
    "reduce": 4,  # min over boxes (1) and argmin (compare, select value, select index)
}


def ceilings(args) -> dict[str, Any]:
    """Rates this device reaches on simple kernels (the denominators of the fractions)."""
    quick = args.quick
    n = 256 if quick else 8192
    elems = 1 << (16 if quick else 28)
    repeats = 2 if quick else 10
    key = jax.random.key(1)
    out: dict[str, Any] = {}
    for dt, prec in (("bfloat16", "default"), ("float32", "tensorfloat32"), ("float32", "highest")):
        a = jax.random.normal(key, (n, n), jnp.float32).astype(dt)
        b = jax.random.normal(jax.random.fold_in(key, 1), (n, n), jnp.float32).astype(dt)
        mm = jax.jit(lambda a, b, p=prec: jnp.matmul(a, b, precision=p))
        t = common.time_fn(
            lambda mm=mm, a=a, b=b: jax.block_until_ready(mm(a, b)), warmup=2, repeats=repeats
        )
        out[f"matmul_{dt}_{prec}_flops_per_s"] = 2 * n**3 / t["median_s"]
    x = jax.random.normal(key, (elems,), jnp.float32)
    copy = jax.jit(lambda x: x * 1.0 + 1.0)  # one read, one write, one fused loop
    t = common.time_fn(lambda: jax.block_until_ready(copy(x)), warmup=2, repeats=repeats)
    out["copy_bytes_per_s"] = 8 * elems / t["median_s"]
    iters = 128

    def chain(x):  # 4 ops per iteration: mul, min, max, add; one fused elementwise loop
        y = x
        for i in range(iters):
            y = jnp.maximum(jnp.minimum(y * 1.0001, 3.0 + i * 1e-3), -3.0) + 1e-4
        return y

    chain = jax.jit(chain)
    t = common.time_fn(lambda: jax.block_until_ready(chain(x)), warmup=2, repeats=repeats)
    out["f32_elementwise_ops_per_s"] = 4 * iters * elems / t["median_s"]
    out["sizes"] = {"matmul_n": n, "elements": elems, "chain_ops_per_element": 4 * iters}
    print(
        "[train] ceilings: "
        + ", ".join(f"{k} {v:.3g}" for k, v in out.items() if isinstance(v, float)),
        flush=True,
    )
    return out


def render_ops(image_size: int, num_boxes: int) -> dict[str, Any]:
    """Arithmetic of `cast_fused` per image: S*S rays x K boxes x `SLAB_OPS` per pair, plus
    the per-ray reciprocal (3 + 6 guard ops) and per-box slab bounds (12)."""
    per_pair = sum(SLAB_OPS.values())
    pairs = image_size * image_size * num_boxes
    return {
        "image_size": image_size,
        "num_boxes": num_boxes,
        "ops_per_pair": per_pair,
        "ops_per_pair_by_kind": dict(SLAB_OPS),
        "pairs_per_image": pairs,
        "ops_per_image": pairs * per_pair + image_size * image_size * 9 + num_boxes * 12,
    }
