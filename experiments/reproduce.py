"""The paper's tables and figures from our runs, beside the paper's own numbers, and a
claim-by-claim verdict.

    python -m experiments.reproduce --results RESULTS [--out OUT] [--fig11-baseline neonav]

RESULTS is any folder holding run workdirs at any depth: single runs (`experiments.train`),
baseline runs (the same layout), sweeps (`experiments.sweep`, whose runs are single-run
workdirs under `W/<group>/<run>/`). A workdir is a folder with `config.json` and
`eval/tables.json`; its method is its `config.model.variant`, and several workdirs of one
variant (seeds) are averaged, the spread shown as ± one standard deviation (ddof 1) with the
number of runs. Extra step budgets come from `eval/test-step<N>-max<M>/tables.json`
(`experiments.evaluate --max-steps 1000` or a sweep's `extra_eval_max_steps`).

Writes OUT/reproduction.md (every table, ours beside the paper's), OUT/claims.md (held / did
not hold / not measured), OUT/results.json and OUT/fig8.png ... fig12.png. The paper's numbers
come only from `experiments.paper_numbers`; a missing input gives "not measured", never a
number.

Metric readings: "navigation accuracy" (Table 1) is our action accuracy (the share of actions
among the expert's optimal ones); AUC is the area under success rate against step budget;
"average reward" (Figure 11) is the episode return rebuilt from the episode records with the
run's reward parameters; "time" (Figure 12) is our wall time per episode of the batched
evaluation, not comparable in seconds with the paper's robot.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from experiments import paper_numbers as paper

__all__ = [
    "METHODS",
    "RunResult",
    "load_results",
    "stat",
    "build_tables",
    "claims",
    "claims_markdown",
    "draw_figures",
    "reproduce",
    "main",
]

#: Our variant names -> the paper's method names.
METHODS = {
    "random_walk": "RW",
    "td_a3c": "TD-A3C",
    "gla3c": "GLA3C",
    "neonav": "NeoNav",
    "improved": "Improved",
    "lstm_nav": "LSTM-Nav",
    "hausr": "HAUSR",
    "ablation_a": "A",
    "ablation_b": "B",
    "ablation_c": "C",
    "ablation_d": "D",
}
#: Ablation models that are the same network as a Table-1 method (docs/model.md): used when no
#: run of the ablation's own name exists.
ABLATION_ALIASES = {"B": "NeoNav", "D": "Improved"}
ROOM_COLUMNS = (*paper.ROOM_TYPES, "average")
NM = "not measured"


@dataclass
class RunResult:
    """One workdir's final evaluation (the learner's tables) and its logs."""

    path: Path
    variant: str
    config: dict
    tables: dict  # summary_tables of the main evaluation (budget config.eval.max_steps)
    max_steps: int
    budgets: dict[int, dict] = field(default_factory=dict)  # max_steps -> summary_tables
    metrics: list[dict] = field(default_factory=list)  # metrics.jsonl records
    episodes: list[dict] = field(default_factory=list)  # eval/episodes.json

    @property
    def method(self) -> str:
        return METHODS.get(self.variant, self.variant)

    def at_budget(self, max_steps: int) -> dict | None:
        if max_steps == self.max_steps:
            return self.tables
        return self.budgets.get(max_steps)


def _read_json(path: Path):
    return json.loads(path.read_text())


def load_results(root: str | Path) -> list[RunResult]:
    """Every run workdir below `root` (see the module docstring), sorted by path."""
    root = Path(root)
    out = []
    for cfg_path in sorted(root.rglob("config.json")):
        wd = cfg_path.parent
        tpath = wd / "eval" / "tables.json"
        if not tpath.exists():
            continue
        config = _read_json(cfg_path)
        variant = config.get("model", {}).get("variant")
        if variant is None:
            continue
        t = _read_json(tpath)
        res = RunResult(
            path=wd,
            variant=variant,
            config=config,
            tables=t["learner"],
            max_steps=int(t.get("meta", {}).get("max_steps", config["eval"]["max_steps"])),
        )
        for extra in sorted((wd / "eval").glob("test-step*-max*/tables.json")):
            e = _read_json(extra)
            res.budgets[int(e["meta"]["max_steps"])] = e["learner"]
        if (wd / "metrics.jsonl").exists():
            lines = (wd / "metrics.jsonl").read_text().splitlines()
            res.metrics = [json.loads(x) for x in lines if x.strip()]
        if (wd / "eval" / "episodes.json").exists():
            res.episodes = _read_json(wd / "eval" / "episodes.json")
        out.append(res)
    return out


# ----------------------------------------------------------------------------- statistics
def stat(values) -> dict | None:
    """Mean, standard deviation (ddof 1; 0 for one value) and count of the finite values;
    None when there are none."""
    v = [float(x) for x in values if x is not None and math.isfinite(float(x))]
    if not v:
        return None
    a = np.asarray(v)
    return {
        "mean": float(a.mean()),
        "std": float(a.std(ddof=1)) if len(a) > 1 else 0.0,
        "n": len(a),
    }


def _by_method(runs: list[RunResult]) -> dict[str, list[RunResult]]:
    out: dict[str, list[RunResult]] = {}
    for r in runs:
        out.setdefault(r.method, []).append(r)
    for abl, method in ABLATION_ALIASES.items():
        if abl not in out and method in out:
            out[abl] = out[method]
    return out


def _room_metric(runs, room: str, metric: str, budget: int | None = None):
    vals = []
    for r in runs:
        t = r.tables if budget is None else r.at_budget(budget)
        if t is None:
            continue
        m = t["overall"] if room == "overall" else t["by_room_type"].get(room)
        if m is not None and metric in m:
            vals.append(m[metric])
    return stat(vals)


def _target_metric(runs, target: str, metric: str, budget: int):
    vals = []
    for r in runs:
        t = r.at_budget(budget)
        if t is not None and target in t["by_target"]:
            vals.append(t["by_target"][target][metric])
    return stat(vals)


def _returns_by_room(run: RunResult) -> dict[str, float]:
    """Mean episode return per room type, rebuilt from the episode records: steps * step
    reward + collisions * collision reward + success * success reward (the env's reward)."""
    from neonav_jax.env.core import EnvParams

    d = EnvParams()
    p = run.config.get("env_params", {})
    r_step = p.get("reward_step", d.reward_step)
    r_coll = p.get("reward_collision", d.reward_collision)
    r_succ = p.get("reward_success", d.reward_success)
    per: dict[str, list[float]] = {}
    for e in run.episodes:
        ret = e["steps"] * r_step + e["collisions"] * r_coll + float(e["success"]) * r_succ
        per.setdefault(e["room_type"], []).append(ret)
    out = {k: float(np.mean(v)) for k, v in per.items()}
    if out:
        out["average"] = float(np.mean(list(out.values())))
    return out


def _reward_stat(runs, room):
    return stat([_returns_by_room(r).get(room) for r in runs if r.episodes])


def _scale(s, k=100.0):
    return None if s is None else {**s, "mean": s["mean"] * k, "std": s["std"] * k}


# ----------------------------------------------------------------------------- tables
def _fmt(s, digits=1) -> str:
    if s is None:
        return NM
    if s["n"] > 1:
        return f"{s['mean']:.{digits}f} ± {s['std']:.{digits}f} (n={s['n']})"
    return f"{s['mean']:.{digits}f} (n=1)"


def _pfmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, tuple):
        return " / ".join(_pfmt(x) for x in v)
    return f"{v:g}"


def _md(head: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _our_targets(runs, paper_target):
    name = paper.TARGET_MAP.get(paper_target)
    return name


def build_tables(runs: list[RunResult], fig11_baseline: str = "NeoNav") -> dict[str, Any]:
    """Every table's numbers (ours: stats in the paper's units; paper: as transcribed) and its
    Markdown. Percentages are in %, rates as fractions, lengths in steps."""
    by = _by_method(runs)
    out: dict[str, Any] = {}
    rooms = ROOM_COLUMNS

    # Table 1: navigation accuracy per room type.
    t1 = {}
    for m, pvals in paper.TABLE1_ACCURACY.items():
        ours = {rt: _scale(_room_metric(by.get(m, []), rt, "action_accuracy")) for rt in rooms}
        t1[m] = {"ours": ours, "paper": dict(zip(rooms, pvals, strict=True))}
    head = ["method"] + [f"{rt} ours | paper" for rt in rooms]
    rows = [
        [m] + [f"{_fmt(v['ours'][rt])} \\| {_pfmt(v['paper'][rt])}" for rt in rooms]
        for m, v in t1.items()
    ]
    out["table1"] = {"data": t1, "markdown": _md(head, rows)}

    # Table 2: SR / SPL per room type.
    t2 = {}
    for m, pvals in paper.TABLE2_SR_SPL.items():
        ours = {
            rt: {k: _scale(_room_metric(by.get(m, []), rt, k)) for k in ("sr", "spl")}
            for rt in rooms
        }
        t2[m] = {"ours": ours, "paper": dict(zip(rooms, pvals, strict=True))}
    head = ["method"] + [f"{rt} SR / SPL ours \\| paper" for rt in rooms]
    rows = [
        [m]
        + [
            f"{_fmt(v['ours'][rt]['sr'])} / {_fmt(v['ours'][rt]['spl'])} \\| "
            f"{_pfmt(v['paper'][rt])}"
            for rt in rooms
        ]
        for m, v in t2.items()
    ]
    out["table2"] = {"data": t2, "markdown": _md(head, rows)}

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
                        k: _scale(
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
                        k: _scale(_target_metric(mruns, ours_t, k, budget)) for k in ("sr", "spl")
                    }
            per_target = {
                name: {k: _scale(_target_metric(mruns, name, k, budget)) for k in ("sr", "spl")}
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
                    f"{_fmt(ours[t]['sr'])} / {_fmt(ours[t]['spl'])} \\| "
                    f"{_pfmt(data[m]['paper'][t])}"
                    for t in targets
                ]
            )
            extra_rows.append(
                [m]
                + [
                    f"{_fmt(per_target[n]['sr'])} / {_fmt(per_target[n]['spl'])}"
                    for n in ours_names
                ]
            )
        head = ["method"] + [
            f"{t} ({paper.TARGET_MAP.get(t) or ('Fridge, Table, Sofa' if t == 'Avg' else 'none')})"
            f" SR / SPL ours \\| paper"
            for t in targets
        ]
        md = _md(head, rows)
        if ours_names:
            md += "\n\nEvery target of our rooms (ours only; the paper has no such column):\n\n"
            md += _md(["method"] + [f"{n} SR / SPL" for n in ours_names], extra_rows)
        out[key] = {"data": data, "markdown": md, "max_steps": budget}

    # Figure 8: AUC of the ablation models and of the Table-1 methods.
    f8 = {
        m: {
            "ours": _scale(_room_metric(by.get(m, []), "overall", "auc")),
            "paper": paper.FIG8_AUC.get(m),
        }
        for m in ("A", "B", "C", "D")
    }
    f8a = {
        m: {
            "ours": _scale(_room_metric(by.get(m, []), "overall", "auc")),
            "paper_gain_of_improved": paper.FIG8_AUC_GAIN.get(m),
        }
        for m in ("RW", "TD-A3C", "GLA3C", "NeoNav", "Improved")
    }
    rows = [[m, _fmt(v["ours"]), _pfmt(v["paper"])] for m, v in f8.items()]
    rows += [
        [
            m,
            _fmt(v["ours"]),
            f"improved is {v['paper_gain_of_improved']:g} points higher"
            if v["paper_gain_of_improved"]
            else "-",
        ]
        for m, v in f8a.items()
    ]
    out["fig8"] = {
        "data": {"ablations": f8, "methods": f8a},
        "markdown": _md(["model", "AUC % ours", "paper"], rows),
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
            _fmt(v["max"], 3),
            _pfmt(v["paper"]["max"]),
            _fmt(v["final"], 3),
            _pfmt(v["paper"]["converged"]),
        ]
        for m, v in f9.items()
    ]
    out["fig9"] = {
        "data": f9,
        "markdown": _md(
            ["model", "max train loss ours", "paper", "final train loss ours", "paper (converged)"],
            rows,
        ),
    }

    # Figure 10: average trajectory length (evaluation during training) against frames.
    f10 = {}
    for m in ("NeoNav", "Improved"):
        curves = [_eval_curve(r) for r in by.get(m, [])]
        curves = [c for c in curves if c]
        final = stat([r.tables["overall"]["path_length"] for r in by.get(m, [])])
        f10[m] = {"curves": curves, "final": final, "paper": paper.FIG10_TRAJECTORY[m]}
    rows = [
        [
            m,
            str(len(v["curves"])),
            _fmt(v["final"], 2),
            _pfmt(v["paper"].get("converged_length")),
            f"{v['paper']['converged_frames']:,}",
        ]
        for m, v in f10.items()
    ]
    out["fig10"] = {
        "data": f10,
        "markdown": _md(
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
            "path_length": {rt: _room_metric(by.get(m, []), rt, "path_length") for rt in rooms},
            "reward": {rt: _reward_stat(by.get(m, []), rt) for rt in rooms},
        }
    rows = [
        [f"{label} ({v['method']})"]
        + [f"{_fmt(v['path_length'][rt], 2)} / {_fmt(v['reward'][rt], 2)}" for rt in rooms]
        for label, v in f11.items()
    ]
    out["fig11"] = {
        "data": f11,
        "baseline": fig11_baseline,
        "markdown": _md(["model"] + [f"{rt} length / reward" for rt in rooms], rows),
    }

    # Figure 12: collision rate and time per episode per room type.
    f12 = {}
    for m in ("HAUSR", "GLA3C", "NeoNav", "Improved"):
        f12[m] = {
            "collision_rate": {
                rt: _room_metric(by.get(m, []), rt, "collision_rate") for rt in rooms
            },
            # Batched episodes share one wall clock: only the overall time per episode exists.
            "time_s": {
                rt: _room_metric(by.get(m, []), "overall", "wall_time_per_episode")
                if rt == "average"
                else None
                for rt in rooms
            },
            "paper_collision_max": paper.FIG12["collision_max"].get(m),
        }
    rows = [
        [m]
        + [f"{_fmt(v['collision_rate'][rt], 3)} / {_fmt(v['time_s'][rt], 4)}" for rt in rooms]
        + [_pfmt(v["paper_collision_max"])]
        for m, v in f12.items()
    ]
    out["fig12"] = {
        "data": f12,
        "markdown": _md(
            ["model"]
            + [f"{rt} collision / s per episode" for rt in rooms]
            + ["paper max collision"],
            rows,
        ),
    }
    out["runs"] = {m: [str(r.path) for r in rs] for m, rs in by.items()}
    return out


def _eval_curve(run: RunResult) -> list[tuple[int, float]]:
    """(frames, eval/path_length) of the evaluations during training; frames = step * envs."""
    envs = int(run.config.get("num_envs", 1)) * int(
        run.config.get("rl", {}).get("rollout_length", 1)
    )
    return [
        (int(r["step"]) * envs, float(r["eval/path_length"]))
        for r in run.metrics
        if "eval/path_length" in r
    ]


# ----------------------------------------------------------------------------- claims
def _mean(s):
    return None if s is None else s["mean"]


def _verdict(ok: bool | None) -> str:
    return NM if ok is None else ("held" if ok else "did not hold")


def _all_greater(pairs) -> bool | None:
    """True if every (a, b) has a > b; None if any side is missing."""
    pairs = list(pairs)
    if not pairs or any(a is None or b is None for a, b in pairs):
        return None
    return all(a > b for a, b in pairs)


def claims(tables: dict) -> list[dict]:
    """The paper's claims, each checked on our means: "held", "did not hold" or "not measured"
    (an input is missing). Returns dicts with claim, paper, ours, verdict."""
    t1, t2 = tables["table1"]["data"], tables["table2"]["data"]
    t3, t4 = tables["table3"]["data"], tables["table4"]["data"]
    f8, f8a = tables["fig8"]["data"]["ablations"], tables["fig8"]["data"]["methods"]
    f9, f10 = tables["fig9"]["data"], tables["fig10"]["data"]
    f11, f12 = tables["fig11"]["data"], tables["fig12"]["data"]
    out = []

    def add(claim, paper_text, ours_text, ok):
        out.append(
            {"claim": claim, "paper": paper_text, "ours": ours_text, "verdict": _verdict(ok)}
        )

    acc = {m: _mean(v["ours"]["average"]) for m, v in t1.items()}
    others = [m for m in acc if m != "Improved"]
    add(
        "Table 1: the improved model has the highest average navigation accuracy",
        "92.3 vs 78.6-84.2",
        ", ".join(f"{m} {_fmt(t1[m]['ours']['average'])}" for m in acc),
        _all_greater((acc["Improved"], acc[m]) for m in others),
    )
    add(
        "Table 1: NeoNav's average navigation accuracy is above RW, TD-A3C and GLA3C",
        "84.2 vs 78.6, 79.0, 81.7",
        ", ".join(
            f"{m} {_fmt(t1[m]['ours']['average'])}" for m in ("NeoNav", "RW", "TD-A3C", "GLA3C")
        ),
        _all_greater((acc["NeoNav"], acc[m]) for m in ("RW", "TD-A3C", "GLA3C")),
    )
    sr = {m: _mean(v["ours"]["average"]["sr"]) for m, v in t2.items()}
    add(
        "Table 2: the improved model's average SR is above NeoNav's",
        "17.3 vs 16.7",
        f"{_fmt(t2['Improved']['ours']['average']['sr'])} vs "
        f"{_fmt(t2['NeoNav']['ours']['average']['sr'])}",
        _all_greater([(sr["Improved"], sr["NeoNav"])]),
    )
    add(
        "Table 2: the improved model's SPL is above NeoNav's in all four room types",
        "11.1/5.5/7.0/10.1 vs 10.6/5.3/5.9/9.6",
        "; ".join(
            f"{rt} {_fmt(t2['Improved']['ours'][rt]['spl'])} vs "
            f"{_fmt(t2['NeoNav']['ours'][rt]['spl'])}"
            for rt in paper.ROOM_TYPES
        ),
        _all_greater(
            (_mean(t2["Improved"]["ours"][rt]["spl"]), _mean(t2["NeoNav"]["ours"][rt]["spl"]))
            for rt in paper.ROOM_TYPES
        ),
    )
    mapped = [t for t in ("Refrigerator", "Table", "Couch")]
    add(
        "Table 3: the improved model's SR is above NeoNav's for Refrigerator, Table and Couch "
        "(100 steps; Exit has no iTHOR counterpart)",
        "36.8/14.8/12.6 vs 32.7/13.7/11.8",
        "; ".join(
            f"{t} {_fmt(t3['Improved']['ours'][t]['sr'])} vs {_fmt(t3['NeoNav']['ours'][t]['sr'])}"
            for t in mapped
        ),
        _all_greater(
            (_mean(t3["Improved"]["ours"][t]["sr"]), _mean(t3["NeoNav"]["ours"][t]["sr"]))
            for t in mapped
        ),
    )
    add(
        "Table 3: the improved model's average SR is above NeoNav's (100 steps)",
        "21.89 vs 21.13",
        f"{_fmt(t3['Improved']['ours']['Avg']['sr'])} vs {_fmt(t3['NeoNav']['ours']['Avg']['sr'])}",
        _all_greater(
            [(_mean(t3["Improved"]["ours"]["Avg"]["sr"]), _mean(t3["NeoNav"]["ours"]["Avg"]["sr"]))]
        ),
    )
    add(
        "Table 4: the improved model's average SR is above NeoNav's within 1000 steps",
        "20.72 vs 20.02",
        f"{_fmt(t4['Improved']['ours']['Avg']['sr'])} vs {_fmt(t4['NeoNav']['ours']['Avg']['sr'])}",
        _all_greater(
            [(_mean(t4["Improved"]["ours"]["Avg"]["sr"]), _mean(t4["NeoNav"]["ours"]["Avg"]["sr"]))]
        ),
    )
    add(
        "Table 4: the improved model's SPL is above NeoNav's for every target within 1000 steps "
        "(Refrigerator, Table, Couch)",
        "better on each target",
        "; ".join(
            f"{t} {_fmt(t4['Improved']['ours'][t]['spl'])} vs "
            f"{_fmt(t4['NeoNav']['ours'][t]['spl'])}"
            for t in mapped
        ),
        _all_greater(
            (_mean(t4["Improved"]["ours"][t]["spl"]), _mean(t4["NeoNav"]["ours"][t]["spl"]))
            for t in mapped
        ),
    )
    add(
        "Figure 8(b): AUC rises from A (plain) to B (NeoNav) to D (the full model)",
        "64.8 < 78.3 < 92.1",
        " < ".join(f"{m} {_fmt(f8[m]['ours'])}" for m in ("A", "B", "D")),
        _all_greater(
            [
                (_mean(f8["B"]["ours"]), _mean(f8["A"]["ours"])),
                (_mean(f8["D"]["ours"]), _mean(f8["B"]["ours"])),
            ]
        ),
    )
    add(
        "Figure 8(a): the improved model's AUC is above RW, TD-A3C, GLA3C and NeoNav",
        "+27.3, +13.9, +10.4, +9.5 points",
        ", ".join(f"{m} {_fmt(v['ours'])}" for m, v in f8a.items()),
        _all_greater(
            (_mean(f8a["Improved"]["ours"]), _mean(f8a[m]["ours"]))
            for m in ("RW", "TD-A3C", "GLA3C", "NeoNav")
        ),
    )
    add(
        "Figure 9: the improved model's training loss ends lower than NeoNav's (the objectives "
        "differ: Sinkhorn vs KL term)",
        "0.1 vs 0.3",
        f"{_fmt(f9['Improved']['final'], 3)} vs {_fmt(f9['NeoNav']['final'], 3)}",
        _all_greater([(_mean(f9["NeoNav"]["final"]), _mean(f9["Improved"]["final"]))]),
    )
    add(
        "Figure 10: the improved model's average trajectory length ends shorter than NeoNav's",
        "about 10 steps, about 50% shorter",
        f"{_fmt(f10['Improved']['final'], 2)} vs {_fmt(f10['NeoNav']['final'], 2)}",
        _all_greater([(_mean(f10["NeoNav"]["final"]), _mean(f10["Improved"]["final"]))]),
    )
    for label in ("Baseline", "LSTM-Nav", "HAUSR"):
        a = f11["Improved"]["path_length"]["average"]
        b = f11[label]["path_length"]["average"]
        add(
            f"Figure 11(a): the improved model's average trajectory length is shorter than "
            f"{label}'s ({f11[label]['method']})",
            f"{100 * paper.FIG11['length_gain'][label]:g}% better",
            f"{_fmt(a, 2)} vs {_fmt(b, 2)}",
            _all_greater([(_mean(b), _mean(a))]),
        )
        ra, rb = f11["Improved"]["reward"]["average"], f11[label]["reward"]["average"]
        add(
            f"Figure 11(b): the improved model's average reward is above {label}'s",
            "leads all three",
            f"{_fmt(ra, 2)} vs {_fmt(rb, 2)}",
            _all_greater([(_mean(ra), _mean(rb))]),
        )
    rooms = paper.ROOM_TYPES
    add(
        "Figure 12: the improved model has the lowest collision rate of HAUSR, GLA3C, NeoNav and "
        "improved in every room type",
        "max 0.16 vs 0.20-0.33",
        "; ".join(
            f"{rt}: " + ", ".join(f"{m} {_fmt(f12[m]['collision_rate'][rt], 3)}" for m in f12)
            for rt in rooms
        ),
        _all_greater(
            (_mean(f12[m]["collision_rate"][rt]), _mean(f12["Improved"]["collision_rate"][rt]))
            for rt in rooms
            for m in ("HAUSR", "GLA3C", "NeoNav")
        ),
    )
    worst = [_mean(f12["Improved"]["collision_rate"][rt]) for rt in rooms]
    add(
        "Figure 12: the improved model's collision rate is at most 0.16 in every room type",
        "0.01-0.16",
        ", ".join(f"{rt} {_fmt(f12['Improved']['collision_rate'][rt], 3)}" for rt in rooms),
        None if any(w is None for w in worst) else max(worst) <= 0.16,
    )
    add(
        "Figure 12: the improved model takes the least time per episode of the four",
        "8-17 s, below the others",
        ", ".join(f"{m} {_fmt(f12[m]['time_s']['average'], 4)}" for m in f12),
        _all_greater(
            (_mean(f12[m]["time_s"]["average"]), _mean(f12["Improved"]["time_s"]["average"]))
            for m in ("HAUSR", "GLA3C", "NeoNav")
        ),
    )
    return out


def claims_markdown(rows: list[dict]) -> str:
    counts = {v: sum(r["verdict"] == v for r in rows) for v in ("held", "did not hold", NM)}
    md = _md(
        ["claim", "paper", "ours (mean ± sd over runs)", "verdict"],
        [[r["claim"], r["paper"], r["ours"], f"**{r['verdict']}**"] for r in rows],
    )
    return md + "\n\n" + ", ".join(f"{n} {v}" for v, n in counts.items()) + "."


# ----------------------------------------------------------------------------- figures
def draw_figures(tables: dict, out: str | Path) -> dict[str, Path]:
    """fig8.png ... fig12.png: ours (mean, error bar ± sd) beside the paper's values."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}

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
    fig.tight_layout()
    paths["fig8"] = out / "fig8.png"
    fig.savefig(paths["fig8"], dpi=100)
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2), sharey=True)
    for ax, m in zip(axes, ("NeoNav", "Improved"), strict=True):
        drawn = False
        for path in tables["runs"].get(m, []):
            recs = (
                [
                    json.loads(x)
                    for x in (Path(path) / "metrics.jsonl").read_text().splitlines()
                    if x.strip()
                ]
                if (Path(path) / "metrics.jsonl").exists()
                else []
            )
            pts = [(r["step"], r["train/loss"]) for r in recs if "train/loss" in r]
            if pts:
                ax.plot(*zip(*pts, strict=True), lw=1, alpha=0.8)
                drawn = True
        conv = paper.FIG9_LOSS[m]["converged"]
        ax.axhline(conv, ls="--", color="gray", label=f"paper converged {conv}")
        ax.set_title(f"Fig. 9 {m}: train loss" + ("" if drawn else " (not measured)"), fontsize=9)
        ax.set_xlabel("step", fontsize=8)
        ax.legend(fontsize=7)
    fig.tight_layout()
    paths["fig9"] = out / "fig9.png"
    fig.savefig(paths["fig9"], dpi=100)
    plt.close(fig)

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
    fig.tight_layout()
    paths["fig10"] = out / "fig10.png"
    fig.savefig(paths["fig10"], dpi=100)
    plt.close(fig)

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
        fig.tight_layout()
        paths[key] = out / f"{key}.png"
        fig.savefig(paths[key], dpi=100)
        plt.close(fig)
    return paths


# ----------------------------------------------------------------------------- main
def reproduce(
    results: str | Path, out: str | Path, fig11_baseline: str = "NeoNav", figures: bool = True
) -> dict:
    """Load `results`, build every table and the claims, write them under `out`."""
    runs = load_results(results)
    tables = build_tables(runs, fig11_baseline=fig11_baseline)
    rows = claims(tables)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sections = [
        "# The paper's tables on our world",
        f"Runs read from `{results}`: "
        + (", ".join(f"{m} ({len(p)})" for m, p in tables["runs"].items()) or "none")
        + ". Ours: mean ± sd over runs (n); paper: as printed (experiments/paper_numbers.py).",
    ]
    titles = {
        "table1": "Table 1: navigation accuracy % (ours: action accuracy)",
        "table2": "Table 2: SR % / SPL % per room type",
        "table3": "Table 3: SR % / SPL % per target, 100 steps",
        "table4": "Table 4: SR % / SPL % per target, 1000 steps",
        "fig8": "Figure 8: AUC %",
        "fig9": "Figure 9: training loss",
        "fig10": "Figure 10: average trajectory length against training frames",
        "fig11": f"Figure 11: trajectory length / average reward (Baseline = {fig11_baseline})",
        "fig12": "Figure 12: collision rate / wall seconds per episode",
    }
    for k, title in titles.items():
        sections += [f"## {title}", tables[k]["markdown"]]
    (out / "reproduction.md").write_text("\n\n".join(sections) + "\n")
    (out / "claims.md").write_text("# Claim by claim\n\n" + claims_markdown(rows) + "\n")
    data = {k: v.get("data") for k, v in tables.items() if isinstance(v, dict) and "data" in v}
    (out / "results.json").write_text(
        json.dumps({"tables": data, "claims": rows, "runs": tables["runs"]}, indent=1, default=str)
    )
    if figures:
        draw_figures(tables, out)
    return {"tables": tables, "claims": rows}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m experiments.reproduce",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--results", required=True, help="folder holding run workdirs")
    p.add_argument("--out", default=None, help="default: RESULTS/reproduction")
    p.add_argument(
        "--fig11-baseline",
        default="NeoNav",
        help="which method the paper's 'Baseline' of Figure 11 is (default NeoNav)",
    )
    p.add_argument("--no-figures", action="store_true")
    a = p.parse_args(argv)
    if not Path(a.results).is_dir():
        print(f"error: --results {a.results} is not a folder", file=sys.stderr)
        return 2
    out = Path(a.out) if a.out else Path(a.results) / "reproduction"
    res = reproduce(a.results, out, a.fig11_baseline, figures=not a.no_figures)
    print(claims_markdown(res["claims"]))
    print(
        f"\nwrote {out}/reproduction.md, claims.md, results.json"
        + ("" if a.no_figures else ", fig8-fig12.png")
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
