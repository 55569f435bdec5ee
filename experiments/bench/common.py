"""What every benchmark JSON carries: device, library versions, commit, and a timer."""

from __future__ import annotations

import functools
import json
import platform
import subprocess
import time
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any

import jax

PACKAGES = ("jax", "jaxlib", "flax", "optax", "ott-jax", "mujoco", "mujoco-mjx", "numpy", "torch")


@functools.cache
def git_state() -> tuple[str | None, bool | None]:
    """``(commit, dirty)`` of the working tree when first called in this process (None, None
    outside git). Taken once: a suite's partial saves rewrite a tracked result file, which
    would make every later write of the same run report its own output as a local change."""
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = bool(
            subprocess.run(
                ["git", "status", "--porcelain", "--untracked-files=no"],
                capture_output=True,
                text=True,
            ).stdout.strip()
        )
    except (OSError, subprocess.CalledProcessError):
        commit, dirty = None, None
    return commit, dirty


def environment() -> dict[str, Any]:
    """Device kind, versions and commit, so a figure can always be traced to what made it."""
    versions = {}
    for p in PACKAGES:
        try:
            versions[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            versions[p] = None
    commit, dirty = git_state()
    devices = jax.devices()
    return {
        "device": devices[0].device_kind,
        "platform": devices[0].platform,
        "num_devices": len(devices),
        "host": platform.node(),
        "cpu_count": __import__("os").cpu_count(),
        "python": platform.python_version(),
        "versions": versions,
        "commit": commit,
        "dirty": dirty,
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def time_fn(fn: Callable[[], Any], *, warmup: int = 1, repeats: int = 5) -> dict[str, float]:
    """Wall seconds per call of `fn` (which must block, e.g. via `jax.block_until_ready`)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    times.sort()
    return {"median_s": times[len(times) // 2], "min_s": times[0], "repeats": repeats}


def write_result(out_dir: Path, name: str, result: dict[str, Any]) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    env = environment()
    tag = env["platform"]
    path = out_dir / f"{name}-{tag}.json"
    path.write_text(json.dumps({"suite": name, "environment": env, "result": result}, indent=2))
    return path
