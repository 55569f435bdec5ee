"""The run workdirs that `experiments.reproduce` reads, and the statistics over runs of one
method that its tables are made of.

A workdir is a folder with `config.json` and `eval/tables.json` (the docstring of `report`
says more); several workdirs of one variant (seeds) are one method's runs, summarised by `stat`
as mean, standard deviation (ddof 1) and count.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = [
    "METHODS",
    "ABLATION_ALIASES",
    "RunResult",
    "read_metrics",
    "load_results",
    "stat",
    "by_method",
    "room_metric",
    "target_metric",
    "returns_by_room",
    "reward_stat",
    "scale",
    "eval_curve",
    "train_curve",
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
    # the same policy in the training rooms: eval/train/tables.json, or a sweep run's
    # tables.json "train_rooms" (as {"overall": ...})
    train_tables: dict | None = None

    @property
    def method(self) -> str:
        return METHODS.get(self.variant, self.variant)

    def at_budget(self, max_steps: int) -> dict | None:
        if max_steps == self.max_steps:
            return self.tables
        return self.budgets.get(max_steps)


def _read_json(path: Path):
    return json.loads(path.read_text())


def read_metrics(workdir: str | Path) -> list[dict]:
    """The records of ``workdir/metrics.jsonl``; none when the file is missing."""
    path = Path(workdir) / "metrics.jsonl"
    if not path.exists():
        return []
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()]


def load_results(root: str | Path) -> list[RunResult]:
    """Every run workdir below `root` (`report`'s docstring says which),
    sorted by path."""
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
        if (wd / "eval" / "train" / "tables.json").exists():
            res.train_tables = _read_json(wd / "eval" / "train" / "tables.json")["learner"]
        elif "train_rooms" in t:  # a sweep run's training-room episodes (overall numbers only)
            res.train_tables = {"overall": t["train_rooms"]}
        res.metrics = read_metrics(wd)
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


def by_method(runs: list[RunResult]) -> dict[str, list[RunResult]]:
    """Runs by the paper's method name; an ablation without runs of its own borrows those of
    the method that is the same network (`ABLATION_ALIASES`)."""
    out: dict[str, list[RunResult]] = {}
    for r in runs:
        out.setdefault(r.method, []).append(r)
    for abl, method in ABLATION_ALIASES.items():
        if abl not in out and method in out:
            out[abl] = out[method]
    return out


def room_metric(runs, room: str, metric: str, budget: int | None = None):
    """`stat` of one metric of one room type (or "overall") over runs, at the main budget or
    at ``budget`` steps."""
    vals = []
    for r in runs:
        t = r.tables if budget is None else r.at_budget(budget)
        if t is None:
            continue
        m = t["overall"] if room == "overall" else t["by_room_type"].get(room)
        if m is not None and metric in m:
            vals.append(m[metric])
    return stat(vals)


def target_metric(runs, target: str, metric: str, budget: int):
    """`stat` of one metric of one target object over runs, at ``budget`` steps."""
    vals = []
    for r in runs:
        t = r.at_budget(budget)
        if t is not None and target in t["by_target"]:
            vals.append(t["by_target"][target][metric])
    return stat(vals)


def returns_by_room(run: RunResult) -> dict[str, float]:
    """Mean episode return per room type with the run's reward parameters (the env's reward:
    steps * step reward + collisions * collision reward + success * success reward), from the
    episode records, or else from the tables' per-room means of the three (``path_length``,
    ``collisions``, ``sr``; the reward is linear in them, so both give the same mean); empty
    when the run has neither (tables written before ``collisions`` was kept)."""
    from neonav_jax.env.core import EnvParams

    d = EnvParams()
    p = run.config.get("env_params", {})
    r_step = p.get("reward_step", d.reward_step)
    r_coll = p.get("reward_collision", d.reward_collision)
    r_succ = p.get("reward_success", d.reward_success)
    out: dict[str, float] = {}
    if run.episodes:
        per: dict[str, list[float]] = {}
        for e in run.episodes:
            ret = e["steps"] * r_step + e["collisions"] * r_coll + float(e["success"]) * r_succ
            per.setdefault(e["room_type"], []).append(ret)
        out = {k: float(np.mean(v)) for k, v in per.items()}
    else:
        for room, m in run.tables.get("by_room_type", {}).items():
            if room != "average" and {"path_length", "collisions", "sr"} <= set(m):
                out[room] = m["path_length"] * r_step + m["collisions"] * r_coll + m["sr"] * r_succ
    if out:
        out["average"] = float(np.mean(list(out.values())))
    return out


def reward_stat(runs, room):
    """`stat` of the rebuilt mean return of one room type over the runs that have one."""
    return stat([returns_by_room(r).get(room) for r in runs])


def scale(s, k=100.0):
    """A `stat` with its mean and sd multiplied by k (fractions to %)."""
    return None if s is None else {**s, "mean": s["mean"] * k, "std": s["std"] * k}


def eval_curve(run: RunResult) -> list[tuple[int, float]]:
    """(frames, eval/path_length) of the evaluations during training; frames = step * envs."""
    envs = int(run.config.get("num_envs", 1)) * int(
        run.config.get("rl", {}).get("rollout_length", 1)
    )
    return [
        (int(r["step"]) * envs, float(r["eval/path_length"]))
        for r in run.metrics
        if "eval/path_length" in r
    ]


def train_curve(run: RunResult) -> list[tuple[int, float, float]]:
    """(frames, train/sr, train/episode_length) of an actor-critic run's logged updates, the
    episodes that ended during each logging window; frames = step * envs * rollout length."""
    envs = int(run.config.get("num_envs", 1)) * int(
        run.config.get("rl", {}).get("rollout_length", 1)
    )
    return [
        (int(r["step"]) * envs, float(r["train/sr"]), float(r["train/episode_length"]))
        for r in run.metrics
        if "train/sr" in r and "train/episode_length" in r and math.isfinite(float(r["train/sr"]))
    ]
