"""A sweep's summary table: one row per setting, mean and spread over seeds, written as
``summary.{md,json,csv}`` (`sweep.run_sweep` calls it after the last group)."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np

__all__ = ["SUMMARY_METRICS", "fmt_value", "summarise_sweep", "write_summary"]

#: Columns of the summary table: (source, key). "eval" = final evaluation, overall;
#: "train" = the last logged chunk of training.
SUMMARY_METRICS: tuple[tuple[str, str], ...] = (
    ("eval", "sr"),
    ("eval", "spl"),
    ("eval", "action_accuracy"),
    ("eval", "auc"),
    ("eval", "collision_rate"),
    ("eval", "path_length"),
    ("train", "loss"),
    ("train", "accuracy"),
)


def fmt_value(v) -> str:
    """An axis value as run names and table cells spell it (``1e-3`` -> ``0.001``)."""
    return f"{v:g}" if isinstance(v, float) else str(v)


def summarise_sweep(records: list[dict], seed_axis: str = "seed") -> dict:
    """One row per setting (group and every axis value but the seed): for each metric of
    `SUMMARY_METRICS` the mean, the standard deviation (ddof 1; 0 with one seed) and min/max
    over the seeds. Diverged runs are left out of the statistics and counted in `diverged`."""
    rows: dict[tuple, dict] = {}
    for r in records:
        setting = {k: v for k, v in r["values"].items() if k != seed_axis}
        key = (r["group"], tuple(sorted(setting.items())))
        row = rows.setdefault(
            key,
            {
                "group": r["group"],
                "variant": r["variant"],
                "setting": setting,
                "seeds": [],
                "diverged": 0,
                "_vals": {},
            },
        )
        if r.get("diverged_at") is not None:
            row["diverged"] += 1
            continue
        row["seeds"].append(r["values"].get(seed_axis))
        for src, m in SUMMARY_METRICS:
            v = r.get(src, {}).get(m)
            if v is not None and math.isfinite(float(v)):
                row["_vals"].setdefault(f"{src}/{m}", []).append(float(v))
    out_rows = []
    for row in rows.values():
        stats = {}
        for name, vals in row.pop("_vals").items():
            a = np.asarray(vals, np.float64)
            stats[name] = {
                "mean": float(a.mean()),
                "std": float(a.std(ddof=1)) if len(a) > 1 else 0.0,
                "min": float(a.min()),
                "max": float(a.max()),
                "n": len(a),
            }
        out_rows.append({**row, "metrics": stats})
    return {"rows": out_rows, "markdown": _summary_markdown(out_rows)}


def _cell(stats: dict | None, pct: bool) -> str:
    if not stats:
        return "-"
    s = 100.0 if pct else 1.0
    return f"{s * stats['mean']:.{1 if pct else 3}f} ± {s * stats['std']:.{1 if pct else 3}f}"


def _setting_str(setting: dict) -> str:
    return ", ".join(f"{k}={fmt_value(v)}" for k, v in setting.items()) or "-"


def _summary_markdown(rows: list[dict]) -> str:
    cols = [f"{s}/{m}" for s, m in SUMMARY_METRICS]
    pct = {c: c.startswith("eval/") and not c.endswith("path_length") for c in cols}
    pct["train/accuracy"] = True
    head = "| group | variant | setting | seeds | " + " | ".join(
        f"{c}{' %' if pct[c] else ''}" for c in cols
    )
    lines = [head + " |", "|---|---|---|---:|" + "---:|" * len(cols)]
    for r in rows:
        n = f"{len(r['seeds'])}" + (f" (+{r['diverged']} diverged)" if r["diverged"] else "")
        cells = [_cell(r["metrics"].get(c), pct[c]) for c in cols]
        lines.append(
            f"| {r['group']} | {r['variant']} | {_setting_str(r['setting'])} | {n} | "
            + " | ".join(cells)
            + " |"
        )
    return "\n".join(lines) + "\n\nCells: mean ± standard deviation over seeds (ddof 1)."


def write_summary(table: dict, workdir: Path) -> None:
    """`summary.md`, `summary.json` and `summary.csv` (one line per setting and metric)."""
    (workdir / "summary.md").write_text(table["markdown"] + "\n")
    (workdir / "summary.json").write_text(json.dumps(table["rows"], indent=2, default=float))
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(
        [
            "group",
            "variant",
            "setting",
            "seeds",
            "diverged",
            "metric",
            "mean",
            "std",
            "min",
            "max",
            "n",
        ]
    )
    for r in table["rows"]:
        for name, s in r["metrics"].items():
            w.writerow(
                [
                    r["group"],
                    r["variant"],
                    _setting_str(r["setting"]),
                    len(r["seeds"]),
                    r["diverged"],
                    name,
                    s["mean"],
                    s["std"],
                    s["min"],
                    s["max"],
                    s["n"],
                ]
            )
    (workdir / "summary.csv").write_text(buf.getvalue())
