"""Speed and memory measurements, written as JSON with device, versions and commit.

    python -m experiments.benchmark env [--out experiments/results/bench]
    python -m experiments.benchmark loss
    python -m experiments.benchmark all

Each suite lives in `experiments/bench/<name>.py` and exposes
`add_args(parser)` (optional) and `run(args) -> dict`. Figures are compared inside one run
(ratios against a peer timed on the same device), never across runs.
"""

from __future__ import annotations

import functools
import importlib
import pkgutil
import sys
from pathlib import Path

from experiments.bench import common
from experiments.cli import Parser


def _suites() -> list[str]:
    import experiments.bench as pkg

    # Suites are the modules that define run(); helpers (common, roofline, torch_neonav) are
    # skipped by name and a suite's parts live in a subpackage (train_parts), so that listing
    # suites imports neither torch nor anything heavy.
    helpers = ("common", "roofline", "torch_neonav")
    mods = pkgutil.iter_modules(pkg.__path__)
    return sorted(m.name for m in mods if not m.ispkg and m.name not in helpers)


def _save_partial(out: Path, name: str, result: dict) -> None:
    common.write_result(out, name, {**result, "partial": True})


def main(argv: list[str] | None = None) -> int:
    suites = _suites()
    parser = Parser(prog="python -m experiments.benchmark", description=__doc__)
    parser.add_argument("suite", choices=[*suites, "all"], help="which measurement to run")
    parser.add_argument("--out", default="experiments/results/bench", help="folder for JSON")
    parser.add_argument("--quick", action="store_true", help="small sizes (CPU smoke runs)")
    known, rest = parser.parse_known_args(argv)
    common.git_state()  # the tree as the run starts, before any result file is written
    names = suites if known.suite == "all" else [known.suite]
    for name in names:
        mod = importlib.import_module(f"experiments.bench.{name}")
        sub = Parser(prog=f"benchmark {name}")
        if hasattr(mod, "add_args"):
            mod.add_args(sub)
        args, _ = sub.parse_known_args(rest)
        args.quick = known.quick
        # A suite may save what it has measured so far (marked ``"partial": true``), so that a
        # run cut off by a time limit still leaves its finished rows on disk.
        args.save_partial = functools.partial(_save_partial, Path(known.out), name)
        result = mod.run(args)
        path = common.write_result(Path(known.out), name, result)
        print(f"[benchmark {name}] wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
