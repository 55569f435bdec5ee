"""experiments.reproduce on synthetic results folders: the tables carry our means and spreads
beside the paper's numbers, the claims follow from our numbers, missing inputs say "not
measured"."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from experiments import paper_numbers
from experiments.reproduce import report
from experiments.reproduce.claims import VERDICTS, claims
from experiments.reproduce.runs import load_results, returns_by_room
from experiments.reproduce.tables import build_tables
from neonav_jax.env import metrics

ROOMS = ("kitchen", "living_room", "bedroom", "bathroom")


def _m(v: float, **over) -> dict:
    base = dict(
        episodes=10,
        sr=v,
        spl=v / 2,
        action_accuracy=v,
        auc=v / 3,
        collision_rate=0.5 - v / 4,
        path_length=20 - 10 * v,
        wall_time_per_episode=0.01 * (2 - v),
    )
    base.update(over)
    return base


def _tables(v: float, room_over=None) -> dict:
    by_room = {rt: _m(v, **(room_over or {}).get(rt, {})) for rt in ROOMS}
    keys = by_room[ROOMS[0]]
    by_room["average"] = {k: float(np.mean([by_room[r][k] for r in ROOMS])) for k in keys}
    return {
        "overall": _m(v),
        "by_room_type": by_room,
        "by_target": {t: _m(v) for t in ("Fridge", "Sofa", "Table", "Toaster")},
        "markdown": "",
    }


def _workdir(
    root: Path,
    name: str,
    variant: str,
    v: float,
    *,
    room_over=None,
    budgets=(),
    curve=(),
    episodes=(),
):
    wd = root / name
    (wd / "eval").mkdir(parents=True)
    cfg = {
        "model": {"variant": variant},
        "num_envs": 4,
        "eval": {"max_steps": 100},
        "env_params": {"reward_step": -0.01, "reward_collision": -0.1, "reward_success": 10.0},
    }
    (wd / "config.json").write_text(json.dumps(cfg))
    t = {"learner": _tables(v, room_over), "random_walk": _tables(0.0), "meta": {"max_steps": 100}}
    (wd / "eval" / "tables.json").write_text(json.dumps(t))
    for b in budgets:
        d = wd / "eval" / f"test-step10-max{b}"
        d.mkdir()
        d.joinpath("tables.json").write_text(
            json.dumps({"learner": _tables(v + 0.01), "meta": {"max_steps": b}})
        )
    lines = [{"step": 10 * (i + 1), "train/loss": 2.0 - v - 0.1 * i} for i in range(3)]
    lines += [{"step": s, "eval/path_length": p} for s, p in curve]
    (wd / "metrics.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
    (wd / "eval" / "episodes.json").write_text(json.dumps(list(episodes)))
    return wd


def _claim(rows, start):
    [row] = [r for r in rows if r["claim"].startswith(start)]
    return row


@pytest.fixture
def results(tmp_path):
    root = tmp_path / "results"
    _workdir(root, "sweep/neonav/seed0", "neonav", 0.2, curve=[(5, 15.0), (10, 12.0)])
    _workdir(root, "sweep/neonav/seed1", "neonav", 0.4, curve=[(5, 14.0), (10, 11.0)])
    _workdir(root, "sweep/neonav/seed2", "neonav", 0.3)
    # The improved model: better everywhere but its bedroom SPL.
    low = {"bedroom": {"spl": 0.01}}
    for seed, v in enumerate((0.5, 0.7, 0.6)):
        _workdir(root, f"sweep/improved/seed{seed}", "improved", v, room_over=low, budgets=(1000,))
    return root


def test_tables_hold_our_mean_and_spread_beside_the_paper(results):
    runs = load_results(results)
    assert sorted(r.method for r in runs) == ["Improved"] * 3 + ["NeoNav"] * 3
    tables = build_tables(runs)
    t1 = tables["table1"]["data"]
    acc = t1["Improved"]["ours"]["kitchen"]
    assert acc["mean"] == pytest.approx(60.0) and acc["n"] == 3
    assert acc["std"] == pytest.approx(np.std([50.0, 70.0, 60.0], ddof=1))
    assert t1["Improved"]["paper"]["average"] == paper_numbers.TABLE1_ACCURACY["Improved"][4]
    assert t1["RW"]["ours"]["kitchen"] is None
    md = tables["table1"]["markdown"]
    assert "60.0 ± 10.0 (n=3) \\| 92.9" in md and "not measured \\| 76.1" in md
    # Per target: Refrigerator -> Fridge; Exit has no counterpart; 1000 steps only for improved.
    t3 = tables["table3"]["data"]
    assert t3["NeoNav"]["ours"]["Refrigerator"]["sr"]["mean"] == pytest.approx(30.0)  # 20, 40, 30
    assert t3["NeoNav"]["ours"]["Exit"]["sr"] is None
    t4 = tables["table4"]["data"]
    assert t4["Improved"]["ours"]["Couch"]["sr"]["mean"] == pytest.approx(61.0)
    assert t4["NeoNav"]["ours"]["Couch"]["sr"] is None
    # Figure 10 curves in frames (step * num_envs); ablation D falls back to the improved runs.
    assert tables["fig10"]["data"]["NeoNav"]["curves"][0] == [(20, 15.0), (40, 12.0)]
    assert tables["fig8"]["data"]["ablations"]["D"]["ours"]["mean"] == pytest.approx(20.0)
    assert tables["fig8"]["data"]["ablations"]["A"]["ours"] is None


def test_claims_follow_our_numbers(results):
    """Three seeds a method: differences of 30 points with sd 10 hold (t interval over seeds
    excludes zero); the bedroom SPL's -14 [-26.4, -1.6] does not."""
    rows = claims(build_tables(load_results(results)))
    assert _claim(rows, "Table 2: the improved model's average SR")["verdict"] == "held"
    assert _claim(rows, "Table 2: the improved model's SPL")["verdict"] == "did not hold"
    assert _claim(rows, "Table 1: the improved model has the highest")["verdict"] == "not measured"
    assert _claim(rows, "Table 4: the improved model's average SR")["verdict"] == "not measured"
    assert _claim(rows, "Figure 10")["verdict"] == "held"
    assert _claim(rows, "Figure 9")["verdict"] == "held"
    assert _claim(rows, "Figure 8(b)")["verdict"] == "not measured"  # no ablation A
    sr = _claim(rows, "Table 2: the improved model's average SR")
    assert sr["difference"] == "+30.0 [+7.3, +52.7]"  # 30 ± t(0.975, 4) * sqrt(2 * 100 / 3)
    assert {r["verdict"] for r in rows} <= set(VERDICTS)


def _seeds(root: Path, method: str, values) -> None:
    for i, v in enumerate(values):
        _workdir(root, f"{method}{i}", method, v)


def test_a_worse_improved_model_does_not_hold(tmp_path):
    root = tmp_path / "r"
    _seeds(root, "neonav", (0.6, 0.65, 0.7))
    _seeds(root, "improved", (0.3, 0.35, 0.4))
    rows = claims(build_tables(load_results(root)))
    assert _claim(rows, "Table 2: the improved model's average SR")["verdict"] == "did not hold"
    assert _claim(rows, "Figure 10")["verdict"] == "did not hold"


def test_overlapping_seeds_or_one_seed_are_inconclusive(tmp_path):
    """A mean difference that the seed spread covers is neither held nor refuted, and one run
    a side has no interval at all."""
    root = tmp_path / "r"
    _seeds(root, "neonav", (0.3, 0.5, 0.7))
    _seeds(root, "improved", (0.35, 0.55, 0.75))
    rows = claims(build_tables(load_results(root)))
    assert _claim(rows, "Table 2: the improved model's average SR")["verdict"] == "inconclusive"
    one = tmp_path / "one"
    _seeds(one, "neonav", (0.3,))
    _seeds(one, "improved", (0.9,))
    row = _claim(
        claims(build_tables(load_results(one))),
        "Table 2: the improved model's average SR",
    )
    assert row["verdict"] == "inconclusive" and "no interval" in row["difference"]


def test_welch_interval_equals_scipy():
    """`difference` is Welch's t interval: the same bounds as scipy's two-sample test."""
    from scipy import stats as st

    from experiments.reproduce.intervals import difference

    a, b = np.array([3.1, 4.0, 5.2, 4.4]), np.array([2.0, 2.9, 2.2])
    s = lambda x: {"mean": x.mean(), "std": x.std(ddof=1), "n": len(x)}  # noqa: E731
    got = difference(s(a), s(b))
    want = st.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
    assert got["diff"] == pytest.approx(a.mean() - b.mean())
    assert (got["low"], got["high"]) == pytest.approx((want.low, want.high), rel=1e-9)
    # a fixed number (a threshold) adds no variance: the one-sample interval
    fixed = difference(s(a), {"mean": 1.0, "std": 0.0, "n": 1, "fixed": True})
    one = st.ttest_1samp(a, 1.0).confidence_interval(0.95)
    assert (fixed["low"], fixed["high"]) == pytest.approx((one.low - 1.0, one.high - 1.0))
    assert not fixed["borrowed"]


def test_one_seed_borrows_the_other_sides_spread():
    """A method with one run is not an exact number: it takes the other side's seed variance,
    which is scipy's pooled (equal-variance) two-sample interval, so a single seed cannot make
    a claim "held" that the same spread on both sides would not."""
    from scipy import stats as st

    from experiments.reproduce.intervals import (
        HELD,
        INCONCLUSIVE,
        difference,
        fmt_difference,
        verdict,
    )

    a = np.array([3.1, 4.0, 5.2, 4.4])
    s = lambda x: {"mean": x.mean(), "std": x.std(ddof=1), "n": len(x)}  # noqa: E731
    got = difference(s(a), {"mean": 1.0, "std": 0.0, "n": 1})
    want = st.ttest_ind(a, [1.0], equal_var=True).confidence_interval(0.95)
    assert got["borrowed"] and "one seed" in fmt_difference(got)
    assert (got["low"], got["high"]) == pytest.approx((want.low, want.high), rel=1e-9)
    flipped = difference({"mean": 1.0, "std": 0.0, "n": 1}, s(a))
    assert (flipped["low"], flipped["high"]) == pytest.approx((-want.high, -want.low), rel=1e-9)
    # the same difference read as exact would be "held"; with the borrowed spread it is not
    near = {"mean": a.mean() - 1.5, "std": 0.0, "n": 1}
    assert verdict([difference(s(a), {**near, "fixed": True})]) == HELD
    assert verdict([difference(s(a), near)]) == INCONCLUSIVE


def test_empty_results_are_not_measured_and_files_are_written(tmp_path):
    (tmp_path / "empty").mkdir()
    res = report.reproduce(tmp_path / "empty", tmp_path / "out")
    verdicts = [r["verdict"] for r in res["claims"]]
    assert set(verdicts) == {"not measured", "no counterpart here"}  # Exit: AVD only
    assert verdicts.count("no counterpart here") == 1
    md = (tmp_path / "out" / "reproduction.md").read_text()
    assert "(n=" not in md  # no number of ours anywhere
    assert "92.3" in md  # the paper's, in its column
    for f in ("claims.md", "results.json", "fig8.png", "fig12.png"):
        assert (tmp_path / "out" / f).stat().st_size > 0


def test_reward_is_rebuilt_from_the_episodes(tmp_path):
    eps = [
        {"room_type": "kitchen", "steps": 10, "collisions": 2, "success": True},
        {"room_type": "kitchen", "steps": 20, "collisions": 0, "success": False},
    ]
    wd = _workdir(tmp_path, "w", "neonav", 0.3, episodes=eps)
    [run] = load_results(wd.parent)
    got = returns_by_room(run)
    want = np.mean([10 * -0.01 + 2 * -0.1 + 10.0, 20 * -0.01])
    assert got["kitchen"] == pytest.approx(want)
    # Without the records, from the tables' means of the same episodes: the same return.
    rec = {k: np.array([e[k] for e in eps]) for k in ("steps", "collisions", "success")}
    rec["shortest"] = np.array([5, 5])
    run.tables["by_room_type"] = {"kitchen": metrics.summarize(rec)}
    run.episodes = []
    assert returns_by_room(run)["kitchen"] == pytest.approx(want)
    del run.tables["by_room_type"]["kitchen"]["collisions"]  # tables from before the key
    assert returns_by_room(run) == {}


def test_cli_refuses_a_missing_folder(tmp_path, capsys):
    assert report.main(["--results", str(tmp_path / "nope")]) == 2
    assert "not a folder" in capsys.readouterr().err


def test_baseline_curves_come_from_the_training_logs(tmp_path):
    """The baselines' curves: frames = step x envs x rollout length, train SR and episode
    length as logged (a non-finite final record dropped), the held-out SR beside the random
    walk's, and the figure drawn."""
    root = tmp_path / "results"
    for seed, v in enumerate((0.01, 0.02, 0.03)):
        wd = _workdir(root, f"baselines/td_a3c/seed_{seed}", "td_a3c", v)
        cfg = json.loads((wd / "config.json").read_text())
        cfg["rl"] = {"rollout_length": 5}
        cfg["curriculum"] = {"start": 3, "final": 30, "steps": 20}
        (wd / "config.json").write_text(json.dumps(cfg))
        logs = [
            {"step": 10, "train/sr": 0.05 + v, "train/episode_length": 6.0},
            {"step": 40, "train/sr": v, "train/episode_length": 2.0},
            {"step": 40, "train/sr": float("nan"), "train/episode_length": float("nan")},
        ]
        (wd / "metrics.jsonl").write_text("".join(json.dumps(x) + "\n" for x in logs))
        (wd / "eval" / "train").mkdir()
        train = {"learner": _tables(10 * v), "meta": {"max_steps": 100}}
        (wd / "eval" / "train" / "tables.json").write_text(json.dumps(train))
        _workdir(root, f"baselines/random_walk/seed_{seed}", "random_walk", 0.01)
    out = report.reproduce(root, tmp_path / "out")
    data = out["tables"]["baseline_curves"]["data"]
    td = data["methods"]["TD-A3C"]
    assert td["curves"][1] == [(10 * 20, 0.07, 6.0), (40 * 20, 0.02, 2.0)]
    assert td["curriculum"] == {"start": 3, "final": 30, "end_frames": 20 * 20}
    assert td["heldout_sr"]["mean"] == pytest.approx(0.02) and td["heldout_sr"]["n"] == 3
    assert data["random_walk_sr"]["mean"] == pytest.approx(0.01)
    md = out["tables"]["baseline_curves"]["markdown"]
    assert "| TD-A3C | 3 | 7.0 ± 1.0 (n=3) -> 2.0 ± 1.0 (n=3) |" in md
    # The same policies in the training rooms (eval/train/); the random walk has none here.
    assert td["train_rooms_sr"]["mean"] == pytest.approx(0.2) and td["train_rooms_sr"]["n"] == 3
    assert md.splitlines()[2].endswith("| 20.0 ± 10.0 (n=3) | not measured |")
    assert (tmp_path / "out" / "baselines.png").stat().st_size > 0


def test_held_out_against_training_rooms_for_every_method(tmp_path):
    """The generalisation table: each method's held-out SR beside its training-room SR, read
    from a trainer's eval/train/ or a sweep run's ``train_rooms`` entry, and their gap."""
    root = tmp_path / "results"
    for seed, (held, train) in enumerate(((0.2, 0.6), (0.3, 0.8))):
        wd = _workdir(root, f"sweep/improved/seed{seed}", "improved", held)
        t = json.loads((wd / "eval" / "tables.json").read_text())
        t["train_rooms"] = {"sr": train, "spl": train / 2, "episodes": 200}
        (wd / "eval" / "tables.json").write_text(json.dumps(t))
    wd = _workdir(root, "baselines/gla3c/seed_0", "gla3c", 0.1)
    (wd / "eval" / "train").mkdir()
    train = {"learner": _tables(0.25), "meta": {"max_steps": 100}}
    (wd / "eval" / "train" / "tables.json").write_text(json.dumps(train))
    _workdir(root, "baselines/random_walk/seed_0", "random_walk", 0.01)
    out = report.reproduce(root, tmp_path / "out", figures=False)
    gen = out["tables"]["generalisation"]
    imp, gla = gen["data"]["Improved"], gen["data"]["GLA3C"]
    assert imp["heldout_sr"]["mean"] == pytest.approx(0.25)
    assert imp["train_rooms_sr"]["mean"] == pytest.approx(0.7) and imp["train_rooms_sr"]["n"] == 2
    assert gla["train_rooms_sr"]["mean"] == pytest.approx(0.25)
    assert gen["data"]["RW"]["train_rooms_sr"] is None
    md = gen["markdown"]
    assert "| Improved | 25.0 ± 7.1 (n=2) | 70.0 ± 14.1 (n=2) | 45.0 |" in md
    assert "| RW | 1.0 (n=1) | not measured | - |" in md
    assert (
        "Held-out rooms against training rooms"
        in (tmp_path / "out" / "reproduction.md").read_text()
    )


def test_figure_12_time_is_not_comparable_however_far_apart(tmp_path):
    """Batched evaluations' seconds per episode decide nothing: even with the improved model
    ten times faster than the other three (every interval on the paper's side), the claim
    reads "not comparable" with its reason, never "held" or "did not hold"; with a method
    missing it is "not measured"."""
    root = tmp_path / "r"
    for name, t in (("hausr", 1.0), ("gla3c", 1.0), ("neonav", 1.0), ("improved", 0.1)):
        for i, jitter in enumerate((0.0, 0.01, 0.02)):
            wd = _workdir(root, f"{name}{i}", name, 0.5)
            tables = json.loads((wd / "eval" / "tables.json").read_text())
            tables["learner"]["overall"]["wall_time_per_episode"] = t + jitter
            (wd / "eval" / "tables.json").write_text(json.dumps(tables))
    rows = claims(build_tables(load_results(root)))
    row = _claim(rows, "Figure 12: the improved model takes the least time")
    assert row["verdict"] == "not comparable"
    assert "batched evaluation" in row["difference"]
    assert "Improved 1.10e-01 ± 1.0e-02 s (n=3)" in row["ours"]
    (root / "hausr0").rename(tmp_path / "gone0")
    for i in (1, 2):
        (root / f"hausr{i}").rename(tmp_path / f"gone{i}")
    rows = claims(build_tables(load_results(root)))
    assert _claim(rows, "Figure 12: the improved model takes the least time")["verdict"] == (
        "not measured"
    )
