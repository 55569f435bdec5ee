"""One pytree of parameters as one versioned msgpack file: the frozen encoder
(`tables/encoder.py`) and the shipped policy (`train/export.py`).

A file holds ``{"kind", "format", "meta" (JSON), "tree"}``. Reading checks, in order, that the
bytes parse, that the kind and the format version are the reader's, and that the tree has the
structure and shapes of a template; each failure raises the caller's error class with one
line naming the file, what is wrong and what to do. Writes are atomic (a temporary file, then
a rename), so a killed write never leaves a torn file under the real name.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

__all__ = ["read", "write"]


def write(path: Path, kind: str, fmt: int, tree: Any, meta: dict) -> None:
    """Write `tree` (arrays, any device) and `meta` (JSON-able) to `path` atomically."""
    payload = {
        "kind": kind,
        "format": fmt,
        "meta": json.dumps(meta),
        "tree": serialization.to_state_dict(jax.device_get(tree)),
    }
    path = Path(path)
    tmp = path.with_suffix(f".tmp{os.getpid()}")
    tmp.write_bytes(serialization.msgpack_serialize(payload))
    os.replace(tmp, path)


def read(
    path: Path, kind: str, fmt: int, like: Any, error: type[Exception], fix: str
) -> tuple[Any, dict]:
    """``(tree, meta)`` from `path`, `tree` with the structure and shapes of `like`.

    Args:
      kind: what the file must hold (``"encoder"``, ``"policy"``).
      fmt: the format version this code reads.
      error: the exception class to raise (its message names `path`).
      fix: what the user should do, appended to each message.
    """
    path = Path(path)
    try:
        payload = serialization.msgpack_restore(path.read_bytes())
        got_kind, got_fmt = payload.get("kind"), payload.get("format")
    except Exception as e:  # msgpack raises several types on a torn file
        raise error(
            f"{path} is not a readable {kind} file ({type(e).__name__}: {e}); {fix}"
        ) from None
    if got_kind != kind:
        raise error(f"{path} holds a {got_kind!r} file, not a {kind} file; {fix}")
    if got_fmt != fmt:
        raise error(f"{path} has {kind} format {got_fmt}, this code reads format {fmt}; {fix}")
    try:
        tree = serialization.from_state_dict(like, payload["tree"])
        same = jax.tree_util.tree_map(lambda a, b: np.shape(a) == np.shape(b), like, tree)
        if not all(jax.tree_util.tree_leaves(same)):
            raise ValueError("parameter shapes differ")
    except (ValueError, KeyError, TypeError) as e:
        raise error(f"{path} holds another {kind} than the config's ({e}); {fix}") from None
    return jax.tree_util.tree_map(jnp.asarray, tree), json.loads(payload["meta"])
