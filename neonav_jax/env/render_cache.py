"""Rendered tables on disk: a view table or goal-view table rendered once per machine, then
loaded (a run's start, a resume, a second evaluation of the same rooms).

The renders are pure functions of the bank, the camera, the env config and the code, so a
table is stored under the SHA-256 of all of them: the bank's arrays, the camera fields of the
params, `EnvConfig`, the image size and headings, the source of `neonav_jax/env` and
`neonav_jax/scenes` (less the modules no render reads: `code_files`), the jax and jaxlib
versions, the backend and ``XLA_FLAGS`` (an XLA optimisation level changes a few pixels).
Anything else changed renders anew.

``NEONAV_JAX_VIEW_CACHE`` is the folder (default ``~/.cache/neonav_jax/views``; ``off``
disables it). Files are written atomically (a killed write leaves no entry), an unreadable one
is rendered again and replaced, and the oldest files go once the folder exceeds
`MAX_CACHE_BYTES`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path

import jax
import numpy as np

__all__ = ["MAX_CACHE_BYTES", "cache_dir", "cached_render", "render_key"]

#: The folder's size bound: the 80 training rooms' 32x32 table is 224 MiB, 64x64 is 1.2 GB.
MAX_CACHE_BYTES = 8 * 2**30
_FORMAT = 1  # bump when the file layout changes
_CODE = ("env", "scenes", "tables/views.py")  # the source a render depends on
# ... less the modules no render reads: editing them must not throw away a 224 MiB table that
# took minutes to render. The feature tables add features.py to their own key (its `extra`).
_NOT_RENDERING = ("tables/features.py", "env/gymnax_env.py", "env/metrics.py")
_WARNED: set[str] = set()


def cache_dir() -> Path | None:
    """The cache folder (created), or None when ``NEONAV_JAX_VIEW_CACHE=off``."""
    path = os.environ.get("NEONAV_JAX_VIEW_CACHE", "~/.cache/neonav_jax/views")
    if path.lower() in ("off", "0", "none", ""):
        return None
    out = Path(path).expanduser()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:  # a read-only home: render every time, say so once
        if str(out) not in _WARNED:
            _WARNED.add(str(out))
            msg = f"render cache: cannot use {out} ({e}); set NEONAV_JAX_VIEW_CACHE"
            print(msg, file=sys.stderr)
        return None
    return out


def code_files() -> list[Path]:
    """The source files a render depends on, in the order they are hashed."""
    root = Path(__file__).resolve().parents[1]
    files = []
    for part in _CODE:  # a package, or one module of another
        files += [root / part] if part.endswith(".py") else sorted((root / part).rglob("*.py"))
    return [f for f in files if f.relative_to(root).as_posix() not in _NOT_RENDERING]


def source_digest(files) -> str:
    """SHA-256 of `files`' names (relative to the package) and bytes."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for f in files:
        h.update(Path(f).resolve().relative_to(root).as_posix().encode())
        h.update(Path(f).read_bytes())
    return h.hexdigest()


def _code_digest() -> str:
    return source_digest(code_files())


def _render_flags() -> str:
    """``XLA_FLAGS`` without the host device count (it splits work, not pixels)."""
    flags = os.environ.get("XLA_FLAGS", "").split()
    return " ".join(f for f in flags if not f.startswith("--xla_force_host_platform_device_count"))


def render_key(name: str, env, params, extra: dict | None = None) -> str | None:
    """The hex digest that names `env`'s `name` table rendered with `params`' camera; None
    when the camera is traced (a table rendered inside a jit trace is not stored)."""
    import jaxlib

    try:
        camera = [float(params.camera_height), float(params.fov_deg), float(params.max_depth)]
    except jax.errors.ConcretizationTypeError:
        return None
    h = hashlib.sha256()
    meta = {
        "format": _FORMAT,
        "name": name,
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "backend": jax.default_backend(),
        "device": jax.devices()[0].device_kind,
        "xla_flags": _render_flags(),
        "config": repr(dataclasses.asdict(env.config)),
        "image_size": int(env.image_size),
        "n_headings": int(env.n_headings),
        "camera": camera,
        "code": _code_digest(),
        **(extra or {}),
    }
    h.update(json.dumps(meta, sort_keys=True, default=str).encode())
    for leaf in jax.tree_util.tree_leaves(env.bank):
        a = np.asarray(leaf)
        h.update(f"{a.dtype}{a.shape}".encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _prune(folder: Path, keep: Path) -> None:
    files = sorted(folder.glob("*.npy"), key=lambda p: p.stat().st_mtime, reverse=True)
    total = 0
    for f in files:
        total += f.stat().st_size
        if total > MAX_CACHE_BYTES and f != keep:
            f.unlink(missing_ok=True)


def cached_render(key: str | None, render: Callable[[], jax.Array], *, verbose: bool = True):
    """The table stored under `key`, else ``render()`` (then stored; key None: not stored).
    Returns a jax array."""
    folder = cache_dir()
    if folder is None or key is None:
        return render()
    path = folder / f"{key}.npy"
    if path.exists():
        try:
            out = np.load(path, allow_pickle=False)
            os.utime(path)  # recently used: pruned last
            return jax.numpy.asarray(out)
        except (OSError, ValueError, EOFError) as e:
            print(f"render cache: {path} is unreadable ({e}); rendering again", file=sys.stderr)
    out = jax.block_until_ready(render())
    tmp = path.with_suffix(f".tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            np.save(f, np.asarray(out), allow_pickle=False)
        os.replace(tmp, path)
        _prune(folder, keep=path)
    except OSError as e:  # a full or read-only disk costs a render next time, nothing else
        tmp.unlink(missing_ok=True)
        if verbose:
            print(f"render cache: could not write {path} ({e})", file=sys.stderr)
    return out
