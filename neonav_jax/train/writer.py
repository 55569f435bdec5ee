"""Metrics on the host: JSONL (one record per log step) and TensorBoard events, plus plots.

Metrics are computed inside jitted code and returned; this module only writes them. Records in
`metrics.jsonl` hold no wall-clock values, so two runs with the same config and seed write
identical files; timings go to `timing.jsonl`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "MetricWriter",
    "NonFiniteError",
    "first_non_finite",
    "plot_curves",
    "plot_eval_curve",
    "read_jsonl",
]


class NonFiniteError(FloatingPointError):
    """A loss term became NaN or inf; the message names the step and the term."""


def first_non_finite(metrics: dict[str, Any]) -> tuple[int, str] | None:
    """Earliest scan index at which a metric is NaN/inf, and the term that went first.

    `metrics` holds ``[T]`` arrays from one jitted chunk. Among terms that fail at the same
    index the individual terms (recon, kl, sinkhorn, ce, ...) are named before their sum.
    """
    first = None
    for name, value in metrics.items():
        v = np.asarray(value, dtype=np.float64).reshape(len(np.atleast_1d(value)), -1)
        bad = ~np.isfinite(v).all(-1)
        if bad.any():
            idx = int(np.argmax(bad))
            rank = (idx, name in ("loss", "grad_norm"), name)
            if first is None or rank < first:
                first = rank
    return None if first is None else (first[0], first[2])


def _py(v: Any) -> Any:
    v = np.asarray(v)
    return v.item() if v.ndim == 0 else v.tolist()


class MetricWriter:
    """Appends `{"step": s, **metrics}` to `workdir/metrics.jsonl` and to TensorBoard."""

    def __init__(self, workdir: str | Path, tensorboard: bool = True):
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self._tb = None
        if tensorboard:
            from tensorboardX import SummaryWriter

            self._tb = SummaryWriter(str(self.workdir / "tensorboard"))

    def truncate_after(self, step: int, name: str = "metrics.jsonl", final: bool = False) -> None:
        """Drop records past `step` (written after the checkpoint a resumed run restarts from);
        with `final` (the run restarts at its last step, only to evaluate) also the evaluation
        records of `step` (``eval*`` keys only), which the evaluation writes again."""

        def stale(r):
            evals = [k for k in r if k != "step"]
            return r["step"] > step or (
                final and r["step"] == step and all(k.startswith("eval") for k in evals)
            )

        path = self.workdir / name
        if not path.exists():
            return
        keep = [r for r in read_jsonl(path) if not stale(r)]
        path.write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in keep))

    def write(self, step: int, metrics: dict[str, Any], name: str = "metrics.jsonl") -> None:
        record = {"step": int(step), **{k: _py(v) for k, v in metrics.items()}}
        with open(self.workdir / name, "a") as f:
            f.write(json.dumps(record, sort_keys=True) + "\n")
        if self._tb is not None and name == "metrics.jsonl":
            for k, v in record.items():
                if k != "step" and isinstance(v, int | float) and math.isfinite(v):
                    self._tb.add_scalar(k, v, step)

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()


def read_jsonl(path: str | Path) -> list[dict[str, Any]]:
    lines = Path(path).read_text().splitlines()
    return [json.loads(line) for line in lines if line.strip()]


def plot_curves(records: list[dict[str, Any]], out: str | Path, keys=None) -> Path | None:
    """Learning curves (one panel per metric) against step, saved as PNG."""
    if not records:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = keys or sorted(
        {k for r in records for k, v in r.items() if k != "step" and isinstance(v, int | float)}
    )
    if not keys:
        return None
    cols = min(4, len(keys))
    rows = math.ceil(len(keys) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.4 * rows), squeeze=False)
    for ax, k in zip(axes.ravel(), keys, strict=False):
        pts = [(r["step"], r[k]) for r in records if isinstance(r.get(k), int | float)]
        if pts:
            xs, ys = zip(*pts, strict=True)
            ax.plot(xs, ys, lw=1.2)
        ax.set_title(k, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_xlabel("step", fontsize=7)
    for ax in axes.ravel()[len(keys) :]:
        ax.axis("off")
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_eval_curve(
    records: list[dict[str, Any]], out: str | Path, frames_per_step: int
) -> Path | None:
    """Held-out SR, SPL and SoftSPL (%) and the distance to goal at the episodes' end (actions,
    right axis) of the evaluations in `records` against training frames (``step *
    frames_per_step``), saved as PNG; None when no record holds ``eval/sr``. A curve is drawn
    when every evaluation holds its metric (runs logged before SoftSPL have SR and SPL)."""
    evals = [r for r in records if isinstance(r.get("eval/sr"), int | float)]
    if not evals:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frames = [r["step"] * frames_per_step for r in evals]

    def series(key):
        vals = [r.get(key) for r in evals]
        return vals if all(isinstance(v, int | float) for v in vals) else None

    fig, ax = plt.subplots(figsize=(4.8, 3.2))
    for key, style, lw, label in (
        ("eval/sr", "o-", 1.4, "SR"),
        ("eval/spl", "s--", 1.2, "SPL"),
        ("eval/soft_spl", "^:", 1.2, "SoftSPL"),
    ):
        vals = series(key)
        if vals is not None:
            ax.plot(frames, [100 * v for v in vals], style, lw=lw, label=label)
    handles, labels = ax.get_legend_handles_labels()
    dist = series("eval/dist_to_goal")
    if dist is not None:
        right = ax.twinx()
        (line,) = right.plot(frames, dist, "d-.", lw=1.0, color="0.4", label="to goal")
        right.set_ylabel("distance to goal at the end (actions)", fontsize=8)
        right.set_ylim(bottom=0)
        right.tick_params(labelsize=7)
        handles, labels = [*handles, line], [*labels, "to goal (actions)"]
    ax.xaxis.set_major_formatter(plt.FuncFormatter(lambda v, _: f"{v / 1e3:,.0f}k"))
    ax.set_xlabel("training frames")
    ax.set_ylabel("% of held-out episodes")
    ax.set_title("held-out rooms during training (means over episodes)", fontsize=9)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(handles, labels, fontsize=8)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
