"""``python -m experiments.reproduce``: the report of a results folder (`report.main`), or with
``run`` first the whole reproduction, every run trained before the report (`stages.main`)."""

from __future__ import annotations

import sys

from experiments.reproduce import report

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["run"]:  # only this command trains: jax is imported for it alone
        from experiments.reproduce import stages

        return stages.main(argv[1:])
    return report.main(argv)


if __name__ == "__main__":
    sys.exit(main())
