"""Figures 8 to 12 from the tables of `build_tables`: ours (mean, error bar ± sd) beside the
paper's values, one PNG each."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from experiments import paper_numbers as paper
from experiments.reproduce.runs import read_metrics
from experiments.reproduce.tables import ROOM_COLUMNS

__all__ = ["draw_figures"]


def draw_figures(tables: dict, out: str | Path) -> dict[str, Path]:
    """fig8.png ... fig12.png: ours (mean, error bar ± sd) beside the paper's values; and
    baselines.png, the actor-critic baselines' training curves, when there are any."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}

    def save(fig, key):
        fig.tight_layout()
        paths[key] = out / f"{key}.png"
        fig.savefig(paths[key], dpi=100)
        plt.close(fig)

    def bars(ax, labels, ours, paper_vals, title, ylabel):
        x = np.arange(len(labels))
        m = [np.nan if s is None else s["mean"] for s in ours]
        e = [0 if s is None else s["std"] for s in ours]
        ax.bar(x - 0.2, m, 0.4, yerr=e, label="ours", color="tab:blue", capsize=3)
        pv = [np.nan if v is None else v for v in paper_vals]
        ax.bar(x + 0.2, pv, 0.4, label="paper", color="tab:gray")
        for i, s in enumerate(ours):
            if s is None:
                ax.text(x[i] - 0.2, 0, "n/m", ha="center", va="bottom", fontsize=7)
        ax.set_xticks(x)
        ax.set_xticklabels(labels, fontsize=8)
        ax.set_title(title, fontsize=9)
        ax.set_ylabel(ylabel, fontsize=8)
        ax.legend(fontsize=7)

    f8 = tables["fig8"]["data"]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    methods = list(f8["methods"])
    bars(
        axes[0],
        methods,
        [f8["methods"][m]["ours"] for m in methods],
        [None] * len(methods),
        "Fig. 8(a) AUC (paper: gains only)",
        "AUC %",
    )
    abl = list(f8["ablations"])
    bars(
        axes[1],
        abl,
        [f8["ablations"][m]["ours"] for m in abl],
        [f8["ablations"][m]["paper"] for m in abl],
        "Fig. 8(b) ablations A-D",
        "AUC %",
    )
    save(fig, "fig8")

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2), sharey=True)
    for ax, m in zip(axes, ("NeoNav", "Improved"), strict=True):
        drawn = False
        for path in tables["runs"].get(m, []):
            recs = read_metrics(path)
            pts = [(r["step"], r["train/loss"]) for r in recs if "train/loss" in r]
            if pts:
                ax.plot(*zip(*pts, strict=True), lw=1, alpha=0.8)
                drawn = True
        conv = paper.FIG9_LOSS[m]["converged"]
        ax.axhline(conv, ls="--", color="gray", label=f"paper converged {conv}")
        ax.set_title(f"Fig. 9 {m}: train loss" + ("" if drawn else " (not measured)"), fontsize=9)
        ax.set_xlabel("step", fontsize=8)
        ax.legend(fontsize=7)
    save(fig, "fig9")

    fig, ax = plt.subplots(figsize=(5, 3.2))
    for m, v in tables["fig10"]["data"].items():
        for i, c in enumerate(v["curves"]):
            ax.plot(
                *zip(*c, strict=True),
                marker=".",
                lw=1,
                color="tab:blue" if m == "Improved" else "tab:orange",
                label=m if i == 0 else None,
            )
        ax.axvline(
            v["paper"]["converged_frames"],
            ls=":",
            lw=0.8,
            color="tab:blue" if m == "Improved" else "tab:orange",
        )
    ax.axhline(
        paper.FIG10_TRAJECTORY["Improved"]["converged_length"],
        ls="--",
        color="gray",
        label="paper: improved ~10 steps",
    )
    ax.set_xlabel("training frames", fontsize=8)
    ax.set_ylabel("average trajectory length", fontsize=8)
    ax.set_title("Fig. 10 (dotted: paper's convergence frames)", fontsize=9)
    ax.legend(fontsize=7)
    save(fig, "fig10")

    bc = tables.get("baseline_curves", {}).get("data", {})
    if bc.get("methods"):
        fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
        palette = ("tab:blue", "tab:orange", "tab:green", "tab:red")
        colors = dict(zip(bc["methods"], palette, strict=False))
        for m, v in bc["methods"].items():
            for i, c in enumerate(v["curves"]):
                frames, sr, length = zip(*c, strict=True)
                label = m if i == 0 else None
                axes[0].plot(frames, 100 * np.asarray(sr), lw=1, color=colors[m], label=label)
                axes[1].plot(frames, length, lw=1, color=colors[m], label=label)
            end = v["curriculum"]["end_frames"]
            for ax in axes if end else ():
                ax.axvline(end, ls=":", lw=0.8, color=colors[m])
        if bc.get("random_walk_sr"):
            rw = 100 * bc["random_walk_sr"]["mean"]
            axes[0].axhline(rw, ls="--", color="gray", label="random walk, held-out")
            axes[0].axhline(4 * rw, ls="-.", color="gray", lw=0.8, label="4x random walk")
        axes[0].set_ylabel("train SR % (episodes ended per log)", fontsize=8)
        axes[1].set_ylabel("train episode length (actions)", fontsize=8)
        for ax in axes:
            ax.set_xlabel("training frames (dotted: curriculum reaches the full task)", fontsize=8)
            ax.legend(fontsize=7)
        axes[0].set_title("Baselines: success while training", fontsize=9)
        axes[1].set_title("Baselines: episode length while training", fontsize=9)
        save(fig, "baselines")

    rooms = list(ROOM_COLUMNS)
    for key, panels in (
        ("fig11", (("path_length", "trajectory length"), ("reward", "average reward"))),
        ("fig12", (("collision_rate", "collision rate"), ("time_s", "s per episode"))),
    ):
        data = tables[key]["data"]
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.2))
        for ax, (metric, label) in zip(axes, panels, strict=True):
            x = np.arange(len(rooms))
            w = 0.8 / max(len(data), 1)
            for j, (m, v) in enumerate(data.items()):
                vals = [v[metric][rt] for rt in rooms]
                ax.bar(
                    x + j * w - 0.4 + w / 2,
                    [np.nan if s is None else s["mean"] for s in vals],
                    w,
                    yerr=[0 if s is None else s["std"] for s in vals],
                    label=m,
                    capsize=2,
                )
            ax.set_xticks(x)
            ax.set_xticklabels(rooms, fontsize=7)
            ax.set_title(
                f"{'Fig. 11' if key == 'fig11' else 'Fig. 12'}: {label} (ours)", fontsize=9
            )
            ax.legend(fontsize=6)
        if key == "fig12":
            for c in paper.FIG12["collision_max"].values():
                axes[0].axhline(c, ls=":", lw=0.7, color="gray")
            axes[0].text(
                0, paper.FIG12["collision_max"]["HAUSR"], "paper maxima (dotted)", fontsize=6
            )
        save(fig, key)
    return paths
