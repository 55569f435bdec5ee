"""One table from a frozen-path sweep: each group's held-out and training-room SR / SPL over
its seeds (room-type averages, as `make train` prints them), mean ± standard deviation.

    python -m experiments.summarise_frozen runs/frozen_encoders [--out table.md]
    python -m experiments.summarise_frozen --runs runs/a_s0 runs/a_s1 runs/a_s2 [--name a]

(``--runs``: single runs of one recipe at several seeds, each with `experiments.train`'s
``eval/tables.json`` and ``eval/train/tables.json``, as one row.)
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from experiments.cli import Parser


def room_average(tables: dict, key: str) -> float:
    """The mean over room types of `key` (as the printed table's "average" column)."""
    return float(np.mean([v[key] for v in tables["by_room_type"].values()]))


def group_rows(sweep_dir: Path) -> list[dict]:
    rows = []
    for gdir in sorted(p for p in sweep_dir.iterdir() if (p / "runs.json").exists()):
        runs = sorted(p for p in gdir.iterdir() if (p / "eval" / "tables.json").exists())
        if not runs:
            continue
        t = [json.loads((r / "eval" / "tables.json").read_text()) for r in runs]
        row = {"group": gdir.name, "seeds": len(t)}
        row["sr"] = [100 * room_average(x["learner"], "sr") for x in t]
        row["spl"] = [100 * room_average(x["learner"], "spl") for x in t]
        row["rw_sr"] = [100 * room_average(x["random_walk"], "sr") for x in t]
        if all("train_rooms" in x for x in t):
            row["train_sr"] = [100 * x["train_rooms"]["sr"] for x in t]
            row["train_spl"] = [100 * x["train_rooms"]["spl"] for x in t]
        rows.append(row)
    return rows


def run_row(run_dirs: list[Path], name: str) -> dict:
    """One row from single runs' folders: held-out and training-room room-type averages."""
    missing = [
        d for d in run_dirs for f in ("eval", "eval/train") if not (d / f / "tables.json").exists()
    ]
    if missing:
        raise SystemExit(f"no eval/tables.json or eval/train/tables.json in {missing[0]}")
    held = [json.loads((d / "eval" / "tables.json").read_text()) for d in run_dirs]
    train = [json.loads((d / "eval" / "train" / "tables.json").read_text()) for d in run_dirs]
    avg = lambda ts, who, key: [100 * room_average(t[who], key) for t in ts]  # noqa: E731
    return {
        "group": name,
        "seeds": len(run_dirs),
        "sr": avg(held, "learner", "sr"),
        "spl": avg(held, "learner", "spl"),
        "rw_sr": avg(held, "random_walk", "sr"),
        "train_sr": avg(train, "learner", "sr"),
        "train_spl": avg(train, "learner", "spl"),
    }


def fmt(v) -> str:
    if v is None:
        return "-"
    return f"{np.mean(v):.1f} ± {np.std(v, ddof=1) if len(v) > 1 else 0.0:.1f}"


def markdown(rows: list[dict]) -> str:
    head = (
        "| group | seeds | held-out SR % | held-out SPL % | training-room SR % "
        "| training-room SPL % |"
    )
    lines = [head, "|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(
            f"| {r['group']} | {r['seeds']} | {fmt(r['sr'])} | {fmt(r['spl'])} | "
            f"{fmt(r.get('train_sr'))} | {fmt(r.get('train_spl'))} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = Parser(
        prog="python -m experiments.summarise_frozen", description=__doc__.splitlines()[0]
    )
    parser.add_argument("sweep_dir", type=Path, nargs="?")
    parser.add_argument("--runs", type=Path, nargs="+", help="single runs' folders: one row")
    parser.add_argument("--name", default="runs", help="the row's name with --runs")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    if (args.sweep_dir is None) == (args.runs is None):
        parser.error("give a sweep folder or --runs, not both")
    missing = [p for p in (args.runs or [args.sweep_dir]) if not p.is_dir()]
    if missing:
        print(f"error: {missing[0]} is not a folder", file=sys.stderr)
        return 2
    rows = [run_row(args.runs, args.name)] if args.runs else group_rows(args.sweep_dir)
    text = markdown(rows)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
