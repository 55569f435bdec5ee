"""Where a test run's time goes: a pytest plugin that sums JAX's tracing, lowering and XLA
compile time per test (JAX's monitoring events) and counts the persistent cache's writes and
hits, one JSON per xdist worker; run as a script, it prints the totals and the slowest tests.

    rm -rf .cache && PYTHONPATH=scripts .venv/bin/python -m pytest -p compile_profile \\
        -n 2 --dist loadgroup -q tests          # writes .cache/compile_profile/<worker>.json
    .venv/bin/python scripts/compile_profile.py [--top 30]

Subprocess tests (notebooks, the sharded sweep, kill-and-resume) show their wall time only.
"""

from __future__ import annotations

import argparse
import collections
import json
import logging
import os
import time
from pathlib import Path

import pytest

OUT = Path(__file__).resolve().parents[1] / ".cache" / "compile_profile"
TRACE = "/jax/core/compile/jaxpr_trace_duration"
LOWER = "/jax/core/compile/jaxpr_to_mlir_module_duration"
COMPILE = "/jax/core/compile/backend_compile_duration"

_current = ["<outside tests>"]
_acc: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)


class _CacheLog(logging.Handler):
    """Counts the persistent cache's writes and hits from its debug log."""

    def emit(self, record):
        msg = record.getMessage()
        if msg.startswith("Writing "):
            _acc[_current[0]]["cache_writes"] += 1
        elif "cache hit" in msg.lower():
            _acc[_current[0]]["cache_hits"] += 1


def _on_event(event: str, duration: float, **_) -> None:
    if event in (TRACE, LOWER, COMPILE):
        _acc[_current[0]][event] += duration
        _acc[_current[0]][event + "#n"] += 1


def _listen() -> None:
    """On import, as `-p` loads the plugin in each process: before any test compiles."""
    from jax import monitoring

    monitoring.register_event_duration_secs_listener(_on_event)
    for name in ("jax._src.compiler", "jax._src.compilation_cache"):
        log = logging.getLogger(name)
        log.setLevel(logging.DEBUG)
        log.addHandler(_CacheLog())


_listen()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    _current[0] = item.nodeid
    t0 = time.perf_counter()
    yield
    _acc[item.nodeid]["wall"] += time.perf_counter() - t0
    _current[0] = "<between tests>"


def pytest_unconfigure(config):
    OUT.mkdir(parents=True, exist_ok=True)
    worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
    (OUT / f"{worker}.json").write_text(json.dumps({k: dict(v) for k, v in _acc.items()}))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--top", type=int, default=30, help="slowest tests to list")
    args = parser.parse_args(argv)
    tests: dict[str, dict] = {}
    files = sorted(OUT.glob("*.json"))
    if not files:
        raise SystemExit(f"no profile in {OUT}: run pytest with -p compile_profile first")
    for f in files:
        tests.update(json.loads(f.read_text()))
    tot = collections.Counter()
    for v in tests.values():
        tot.update(v)
    print(
        f"{len(tests)} tests, {tot['wall']:.1f} s inside tests; XLA made "
        f"{int(tot[COMPILE + '#n']):,} programs (compiled or read from the persistent cache) in "
        f"{tot[COMPILE]:.1f} s, lowering "
        f"{tot[LOWER]:.1f} s, tracing {tot[TRACE]:.1f} s (a nested program in each); the "
        f"persistent cache wrote {int(tot['cache_writes']):,} and served {int(tot['cache_hits']):,}"
    )
    print(f"{'wall s':>7} {'trace':>6} {'lower':>6} {'compile':>7} {'programs':>8}  test")
    rows = sorted(tests.items(), key=lambda kv: -kv[1].get("wall", 0))[: args.top]
    for name, v in rows:
        print(
            f"{v.get('wall', 0):7.1f} {v.get(TRACE, 0):6.1f} {v.get(LOWER, 0):6.1f} "
            f"{v.get(COMPILE, 0):7.1f} {int(v.get(COMPILE + '#n', 0)):8d}  {name}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
