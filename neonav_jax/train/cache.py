"""How the commands compile: large closed-over arrays passed as arguments, and XLA's
persistent compilation cache, so a rerun (a resume, an evaluation) skips compiling."""

from __future__ import annotations

import os
from pathlib import Path

import jax

__all__ = ["enable_compilation_cache", "hoist_large_constants"]


def enable_compilation_cache(path: str | os.PathLike | None = None) -> Path | None:
    """Cache compiled programs under `path` (default `$NEONAV_JAX_CACHE` or
    `~/.cache/neonav_jax/xla`); `NEONAV_JAX_CACHE=off` disables it.

    Programs that compiled in under `$NEONAV_JAX_CACHE_MIN_S` seconds (default 1) are not
    written: a run recompiles them faster than it would fill the disk with them. The tests set
    0, since their processes rebuild the same small programs hundreds of times."""
    path = path or os.environ.get("NEONAV_JAX_CACHE", "~/.cache/neonav_jax/xla")
    if str(path).lower() in ("off", "0", "none", ""):
        return None
    path = Path(path).expanduser()
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    text = os.environ.get("NEONAV_JAX_CACHE_MIN_S", "1.0")
    try:
        min_s = float(text)
    except ValueError:
        raise ValueError(f"NEONAV_JAX_CACHE_MIN_S={text!r}: give seconds, e.g. 1 or 0") from None
    jax.config.update("jax_persistent_cache_min_compile_time_secs", min_s)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


def hoist_large_constants() -> bool:
    """Pass the arrays a jitted function closes over (an env's scene bank, distance fields,
    view and feature tables) to the compiled program as arguments instead of embedding them in
    its HLO (`jax_use_simplified_jaxpr_constants`; docs.jax.dev "internals/constants").
    Embedded, they are printed into the lowered module, hashed for the cache key and stored
    in every cache entry, and a program is compiled anew for every world of the same shapes;
    the results are the same bit for bit (docs/performance.md, row 27). Returns False on a
    JAX without the option (where hoisting is the only behaviour)."""
    try:
        jax.config.update("jax_use_simplified_jaxpr_constants", True)
    except AttributeError:
        return False
    return True
