"""The paper's tables and figures as numbers and Markdown: ours (mean ± sd over runs, in the
paper's units) beside the paper's own (`experiments.paper_numbers`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from experiments import paper_numbers as paper
from experiments.reproduce.runs import (
    RunResult,
    by_method,
    eval_curve,
    reward_stat,
    room_metric,
    scale,
    stat,
    target_metric,
    train_curve,
)

__all__ = [
    "ROOM_COLUMNS",
    "NM",
    "fmt_stat",
    "fmt_seconds",
    "fmt_paper",
    "markdown_table",
    "build_tables",
]

ROOM_COLUMNS = (*paper.ROOM_TYPES, "average")
NM = "not measured"


def fmt_stat(s, digits=1) -> str:
    """A `stat` as "mean ± sd (n=N)" or "mean (n=1)"; "not measured" for None."""
    if s is None:
        return NM
    if s["n"] > 1:
        return f"{s['mean']:.{digits}f} ± {s['std']:.{digits}f} (n={s['n']})"
    return f"{s['mean']:.{digits}f} (n=1)"


def fmt_seconds(s) -> str:
    """A time `stat` in seconds at a precision that shows it (a batched evaluation's episode
    takes about 1e-4 s of its wall clock): "1.02e-04 ± 3.1e-06 s (n=3)"."""
    if s is None:
        return NM
    spread = f" ± {s['std']:.1e}" if s["n"] > 1 else ""
    return f"{s['mean']:.2e}{spread} s (n={s['n']})"


def fmt_paper(v) -> str:
    """A paper number as printed ("-" when the paper has none; a pair as "a / b")."""
    if v is None:
        return "-"
    if isinstance(v, tuple):
        return " / ".join(fmt_paper(x) for x in v)
    return f"{v:g}"


def markdown_table(head: list[str], rows: list[list[str]]) -> str:
    """A Markdown table of a header and rows of cells."""
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def build_tables(runs: list[RunResult], fig11_baseline: str = "NeoNav") -> dict[str, Any]:
    """Every table's numbers (ours: stats in the paper's units; paper: as transcribed) and its
    Markdown. Percentages are in %, rates as fractions, lengths in steps."""
    by = by_method(runs)
    out: dict[str, Any] = {}
    rooms = ROOM_COLUMNS

    # Table 1: navigation accuracy per room type.
    t1 = {}
    for m, pvals in paper.TABLE1_ACCURACY.items():
        ours = {rt: scale(room_metric(by.get(m, []), rt, "action_accuracy")) for rt in rooms}
        t1[m] = {"ours": ours, "paper": dict(zip(rooms, pvals, strict=True))}
    head = ["method"] + [f"{rt} ours | paper" for rt in rooms]
    rows = [
        [m] + [f"{fmt_stat(v['ours'][rt])} \\| {fmt_paper(v['paper'][rt])}" for rt in rooms]
        for m, v in t1.items()
    ]
    out["table1"] = {"data": t1, "markdown": markdown_table(head, rows)}

    # Table 2: SR / SPL per room type.
    t2 = {}
    for m, pvals in paper.TABLE2_SR_SPL.items():
        ours = {
            rt: {k: scale(room_metric(by.get(m, []), rt, k)) for k in ("sr", "spl")} for rt in rooms
        }
        t2[m] = {"ours": ours, "paper": dict(zip(rooms, pvals, strict=True))}
    head = ["method"] + [f"{rt} SR / SPL ours \\| paper" for rt in rooms]
    rows = [
        [m]
        + [
            f"{fmt_stat(v['ours'][rt]['sr'])} / {fmt_stat(v['ours'][rt]['spl'])} \\| "
            f"{fmt_paper(v['paper'][rt])}"
            for rt in rooms
        ]
        for m, v in t2.items()
    ]
    out["table2"] = {"data": t2, "markdown": markdown_table(head, rows)}

    # Tables 3 and 4: SR / SPL per target at 100 and 1000 steps.
    for key, budget, targets, pdata in (
        ("table3", 100, paper.TABLE3_TARGETS, paper.TABLE3_SR_SPL),
        ("table4", 1000, paper.TABLE4_TARGETS, paper.TABLE4_SR_SPL),
    ):
        data, rows, extra_rows = {}, [], []
        ours_names = sorted(
            {t for r in runs for b in [r.at_budget(budget)] if b for t in b["by_target"]}
        )
        for m, pvals in pdata.items():
            mruns = by.get(m, [])
            ours = {}
            for t in targets:
                ours_t = paper.TARGET_MAP.get(t)
                if t == "Avg":
                    mapped = [paper.TARGET_MAP[x] for x in paper.TARGET_MAP if paper.TARGET_MAP[x]]
                    ours[t] = {
                        k: scale(
                            stat(
                                [
                                    np.mean(
                                        [
                                            r.at_budget(budget)["by_target"][x][k]
                                            for x in mapped
                                            if x in r.at_budget(budget)["by_target"]
                                        ]
                                    )
                                    for r in mruns
                                    if r.at_budget(budget)
                                    and any(x in r.at_budget(budget)["by_target"] for x in mapped)
                                ]
                            )
                        )
                        for k in ("sr", "spl")
                    }
                elif ours_t is None:
                    ours[t] = {"sr": None, "spl": None}
                else:
                    ours[t] = {
                        k: scale(target_metric(mruns, ours_t, k, budget)) for k in ("sr", "spl")
                    }
            per_target = {
                name: {k: scale(target_metric(mruns, name, k, budget)) for k in ("sr", "spl")}
                for name in ours_names
            }
            data[m] = {
                "ours": ours,
                "paper": dict(zip(targets, pvals, strict=True)),
                "ours_all_targets": per_target,
            }
            rows.append(
                [m]
                + [
                    f"{fmt_stat(ours[t]['sr'])} / {fmt_stat(ours[t]['spl'])} \\| "
                    f"{fmt_paper(data[m]['paper'][t])}"
                    for t in targets
                ]
            )
            extra_rows.append(
                [m]
                + [
                    f"{fmt_stat(per_target[n]['sr'])} / {fmt_stat(per_target[n]['spl'])}"
                    for n in ours_names
                ]
            )
        head = ["method"] + [
            f"{t} ({paper.TARGET_MAP.get(t) or ('Fridge, Table, Sofa' if t == 'Avg' else 'none')})"
            f" SR / SPL ours \\| paper"
            for t in targets
        ]
        md = markdown_table(head, rows)
        if ours_names:
            md += "\n\nEvery target of our rooms (ours only; the paper has no such column):\n\n"
            md += markdown_table(["method"] + [f"{n} SR / SPL" for n in ours_names], extra_rows)
        out[key] = {"data": data, "markdown": md, "max_steps": budget}

    # Figure 8: AUC of the ablation models and of the Table-1 methods.
    f8 = {
        m: {
            "ours": scale(room_metric(by.get(m, []), "overall", "auc")),
            "paper": paper.FIG8_AUC.get(m),
        }
        for m in ("A", "B", "C", "D")
    }
    f8a = {
        m: {
            "ours": scale(room_metric(by.get(m, []), "overall", "auc")),
            "paper_gain_of_improved": paper.FIG8_AUC_GAIN.get(m),
        }
        for m in ("RW", "TD-A3C", "GLA3C", "NeoNav", "Improved")
    }
    rows = [[m, fmt_stat(v["ours"]), fmt_paper(v["paper"])] for m, v in f8.items()]
    rows += [
        [
            m,
            fmt_stat(v["ours"]),
            f"improved is {v['paper_gain_of_improved']:g} points higher"
            if v["paper_gain_of_improved"]
            else "-",
        ]
        for m, v in f8a.items()
    ]
    out["fig8"] = {
        "data": {"ablations": f8, "methods": f8a},
        "markdown": markdown_table(["model", "AUC % ours", "paper"], rows),
    }

    # Figure 9: training loss before / after the improvement.
    f9 = {}
    for m in ("NeoNav", "Improved"):
        finals = [
            r.metrics[
                -1 - next(i for i, rec in enumerate(reversed(r.metrics)) if "train/loss" in rec)
            ]["train/loss"]
            for r in by.get(m, [])
            if any("train/loss" in rec for rec in r.metrics)
        ]
        maxes = [
            max(rec["train/loss"] for rec in r.metrics if "train/loss" in rec)
            for r in by.get(m, [])
            if any("train/loss" in rec for rec in r.metrics)
        ]
        f9[m] = {"final": stat(finals), "max": stat(maxes), "paper": paper.FIG9_LOSS[m]}
    rows = [
        [
            m,
            fmt_stat(v["max"], 3),
            fmt_paper(v["paper"]["max"]),
            fmt_stat(v["final"], 3),
            fmt_paper(v["paper"]["converged"]),
        ]
        for m, v in f9.items()
    ]
    out["fig9"] = {
        "data": f9,
        "markdown": markdown_table(
            ["model", "max train loss ours", "paper", "final train loss ours", "paper (converged)"],
            rows,
        ),
    }

    # Figure 10: average trajectory length (evaluation during training) against frames.
    f10 = {}
    for m in ("NeoNav", "Improved"):
        curves = [eval_curve(r) for r in by.get(m, [])]
        curves = [c for c in curves if c]
        final = stat([r.tables["overall"]["path_length"] for r in by.get(m, [])])
        f10[m] = {"curves": curves, "final": final, "paper": paper.FIG10_TRAJECTORY[m]}
    rows = [
        [
            m,
            str(len(v["curves"])),
            fmt_stat(v["final"], 2),
            fmt_paper(v["paper"].get("converged_length")),
            f"{v['paper']['converged_frames']:,}",
        ]
        for m, v in f10.items()
    ]
    out["fig10"] = {
        "data": f10,
        "markdown": markdown_table(
            [
                "model",
                "runs with curves",
                "final path length ours",
                "paper converged length",
                "paper converged frames",
            ],
            rows,
        ),
    }

    # The learned baselines' training curves: did they learn, and where did they stop?
    rw = stat([r.tables["overall"]["sr"] for r in by.get("RW", [])])
    train_sr = lambda rs: stat([r.train_tables["overall"]["sr"] for r in rs if r.train_tables])
    rw_train = train_sr(by.get("RW", []))
    curves = {}
    for m in ("TD-A3C", "GLA3C", "LSTM-Nav", "HAUSR"):
        rs = [r for r in by.get(m, []) if train_curve(r)]
        if not rs:
            continue
        cfg = rs[0].config
        per = int(cfg.get("num_envs", 1)) * int(cfg.get("rl", {}).get("rollout_length", 1))
        cur = cfg.get("curriculum", {})
        curves[m] = {
            "curves": [train_curve(r) for r in rs],
            "heldout_sr": stat([r.tables["overall"]["sr"] for r in rs]),
            "train_rooms_sr": train_sr(rs),
            "curriculum": {
                "start": cur.get("start"),
                "final": cur.get("final"),
                "end_frames": int(cur.get("steps", 0)) * per,
            },
        }
    crow = []
    for m, v in curves.items():
        first = stat([c[0][1] for c in v["curves"]])
        last = stat([c[-1][1] for c in v["curves"]])
        len0 = stat([c[0][2] for c in v["curves"]])
        len1 = stat([c[-1][2] for c in v["curves"]])
        crow.append(
            [
                m,
                str(len(v["curves"])),
                f"{fmt_stat(scale(first), 1)} -> {fmt_stat(scale(last), 1)}",
                f"{fmt_stat(len0, 1)} -> {fmt_stat(len1, 1)}",
                fmt_stat(scale(v["heldout_sr"]), 1),
                fmt_stat(scale(rw), 1),
                fmt_stat(scale(v["train_rooms_sr"]), 1),
                fmt_stat(scale(rw_train), 1),
            ]
        )
    out["baseline_curves"] = {
        "data": {"methods": curves, "random_walk_sr": rw, "random_walk_train_sr": rw_train},
        "markdown": markdown_table(
            [
                "model",
                "runs",
                "train SR % first -> last log",
                "train episode length first -> last",
                "held-out SR %",
                "random walk held-out SR %",
                "training-room SR %",
                "random walk training-room SR %",
            ],
            crow,
        )
        if crow
        else "No actor-critic run with training logs.",
    }

    # Figure 11: trajectory length and reward per room type against Baseline, LSTM-Nav, HAUSR.
    f11_models = {
        "Improved": "Improved",
        "Baseline": fig11_baseline,
        "LSTM-Nav": "LSTM-Nav",
        "HAUSR": "HAUSR",
    }
    f11 = {}
    for label, m in f11_models.items():
        f11[label] = {
            "method": m,
            "path_length": {rt: room_metric(by.get(m, []), rt, "path_length") for rt in rooms},
            "reward": {rt: reward_stat(by.get(m, []), rt) for rt in rooms},
        }
    rows = [
        [f"{label} ({v['method']})"]
        + [f"{fmt_stat(v['path_length'][rt], 2)} / {fmt_stat(v['reward'][rt], 2)}" for rt in rooms]
        for label, v in f11.items()
    ]
    out["fig11"] = {
        "data": f11,
        "baseline": fig11_baseline,
        "markdown": markdown_table(["model"] + [f"{rt} length / reward" for rt in rooms], rows),
    }

    # Figure 12: collision rate and time per episode per room type.
    f12 = {}
    for m in ("HAUSR", "GLA3C", "NeoNav", "Improved"):
        f12[m] = {
            "collision_rate": {
                rt: room_metric(by.get(m, []), rt, "collision_rate") for rt in rooms
            },
            # Batched episodes share one wall clock: only the overall time per episode exists.
            "time_s": {
                rt: room_metric(by.get(m, []), "overall", "wall_time_per_episode")
                if rt == "average"
                else None
                for rt in rooms
            },
            "paper_collision_max": paper.FIG12["collision_max"].get(m),
        }
    rows = [
        [m]
        + [
            f"{fmt_stat(v['collision_rate'][rt], 3)} / {fmt_seconds(v['time_s'][rt])}"
            for rt in rooms
        ]
        + [fmt_paper(v["paper_collision_max"])]
        for m, v in f12.items()
    ]
    out["fig12"] = {
        "data": f12,
        "markdown": markdown_table(
            ["model"]
            + [f"{rt} collision / s per episode" for rt in rooms]
            + ["paper max collision"],
            rows,
        ),
    }
    # Held-out rooms against training rooms, every method: the paper's theme, generalisation.
    gen = {
        m: {
            "heldout_sr": stat([r.tables["overall"]["sr"] for r in rs]),
            "train_rooms_sr": train_sr(rs),
        }
        for m, rs in by.items()
    }
    out["generalisation"] = {
        "data": gen,
        "markdown": markdown_table(
            ["method", "held-out SR %", "training-room SR %", "gap (points)"],
            [
                [
                    m,
                    fmt_stat(scale(v["heldout_sr"]), 1),
                    fmt_stat(scale(v["train_rooms_sr"]), 1),
                    "-"
                    if not (v["heldout_sr"] and v["train_rooms_sr"])
                    else f"{100 * (v['train_rooms_sr']['mean'] - v['heldout_sr']['mean']):.1f}",
                ]
                for m, v in gen.items()
            ],
        ),
    }
    out["runs"] = {m: [str(r.path) for r in rs] for m, rs in by.items()}
    return out
