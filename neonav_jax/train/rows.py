"""A batched function computed for the rows that need it, with the result of computing all.

The training step's auto-reset keeps a new episode's start where an episode ended: 7-20 % of
256 envs a step in make train's run (51 a step at first, 18 at the end). Drawing starts for
all B envs and selecting (`where_rows`) pays for all B; `map_rows` gathers the selected rows,
`block` at a time, and scatters the results back. The same rows get the same keys, so the
start draw (integer and elementwise work) comes out the same, bit for bit. A matmul over a
subset of rows does not: XLA blocks it differently and rows differ by ~1e-4 relative.

    fresh = jax.vmap(lambda k: env.reset_state(k, params))
    state = map_rows(fresh, jax.random.split(key, B), done, stepped, block=32)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

__all__ = ["map_rows", "where_rows"]


def _pick(mask: jax.Array, new: Any, old: Any) -> Any:
    fn = lambda r, s: jnp.where(mask.reshape(mask.shape + (1,) * (r.ndim - 1)), r, s)
    return jax.tree_util.tree_map(fn, new, old)


def where_rows(fn: Callable, args: Any, mask: jax.Array, base: Any) -> Any:
    """The reference: ``fn(args)`` on all B rows, kept where `mask`.

    ``fn`` maps a batch (a tree of ``[k, ...]`` leaves) to a tree shaped like `base` with
    leading axis k, row by row; ``args`` and ``base`` have leading axis B, ``mask [B] bool``.
    Returns `base` with row i replaced by ``fn(args)[i]`` where ``mask[i]``."""
    return _pick(mask, fn(args), base)


def map_rows(fn: Callable, args: Any, mask: jax.Array, base: Any, block: int) -> Any:
    """`where_rows`'s result, computing `fn` for the masked rows only, `block` at a time.

    The masked rows are taken in index order, `block` per pass of a `lax.while_loop` that
    stops once all are done: one pass where at most `block` are masked (under `vmap` the loop
    runs as many passes as the busiest member needs). ``block <= 0`` or ``block >= B``:
    `where_rows`. `fn` must treat rows independently (a vmapped function, or dense layers
    over a batch)."""
    b = mask.shape[0]
    if block <= 0 or block >= b:
        return where_rows(fn, args, mask, base)
    n = jnp.sum(mask, dtype=jnp.int32)
    order = jnp.argsort(~mask, stable=True).astype(jnp.int32)  # masked rows first, in order
    order = jnp.concatenate([order, jnp.zeros((-b % block,), jnp.int32)])  # whole blocks

    def body(carry):
        i, tree = carry
        slot = i * block + jnp.arange(block, dtype=jnp.int32)
        rows = jax.lax.dynamic_slice(order, (i * block,), (block,))
        out = fn(jax.tree_util.tree_map(lambda a: a[rows], args))
        target = jnp.where(slot < n, rows, b + slot)  # past the masked rows: dropped
        put = lambda s, f: s.at[target].set(f, mode="drop", unique_indices=True)
        return i + 1, jax.tree_util.tree_map(put, tree, out)

    _, out = jax.lax.while_loop(lambda c: c[0] * block < n, body, (jnp.int32(0), base))
    return out
