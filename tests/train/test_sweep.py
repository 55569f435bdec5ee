"""Sweeps: vmapped runs equal the same runs made one by one (trainer.train_and_evaluate), a
sweep resumes exactly from a checkpoint, and the summary table's statistics."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import jax
import ml_collections
import numpy as np
import orbax.checkpoint as ocp
import pytest

from neonav_jax.config import ConfigError, apply_overrides, load_config
from neonav_jax.train import parallel
from neonav_jax.train.imitation import trainer
from neonav_jax.train.sweeps import summary as sweep_summary
from neonav_jax.train.sweeps import sweep
from neonav_jax.train.sweeps.config import expand_runs

# One worker runs this module (`make test`: --dist loadgroup), so its module fixtures are
# built once, not once per xdist worker.
pytestmark = pytest.mark.xdist_group("sweep")

ROOT = Path(__file__).resolve().parents[2]
TINY_SWEEP = ROOT / "experiments" / "configs" / "sweeps" / "tiny.py"


@pytest.fixture(scope="module")
def sweep_cfg():
    return load_config(TINY_SWEEP)


@pytest.fixture(scope="module")
def swept(tmp_path_factory, sweep_cfg):
    workdir = tmp_path_factory.mktemp("sweep")
    result = sweep.run_sweep(sweep_cfg, workdir, verbose=False)
    return workdir, result


def _params(ckpt_dir: Path):
    steps = sorted(int(p.name) for p in ckpt_dir.iterdir() if p.name.isdigit())
    path = ckpt_dir / str(steps[-1]) / "train_state"
    # Onto this process's first device, whatever devices wrote it (the sharded sweep saves
    # from 2 host devices).
    meta = ocp.StandardCheckpointer().metadata(path)
    meta = getattr(meta, "item_metadata", meta)
    device = jax.sharding.SingleDeviceSharding(jax.devices()[0])
    target = jax.tree_util.tree_map(
        lambda m: jax.ShapeDtypeStruct(m.shape, m.dtype, sharding=device), meta
    )
    return steps[-1], ocp.StandardCheckpointer().restore(path, target)


def _assert_same_training(a: dict, b: dict, budget: float) -> None:
    """Two train states' weights end where the same training ends, up to float noise.

    Adam moves each weight by about lr per step, so `budget` = steps * lr bounds how far a
    weight can go. Vmapped, sharded or one-by-one programs reduce in other orders, and Adam
    divides a near-zero gradient by its own noise, so a few weights drift by a sizeable part
    of the budget (seen on an AMD EPYC host: 12 of 182,018 above 0.2, the largest 0.37); the
    bulk is the test (seen: median 0.002, 99.9 % within 0.05 of the budget). A wrong seed,
    weight or learning rate moves most weights by a large part of the budget (seen: median 7
    budgets for another run's seed)."""
    la, lb = jax.tree_util.tree_leaves(a["params"]), jax.tree_util.tree_leaves(b["params"])
    assert len(la) == len(lb) > 0
    diff = np.concatenate(
        [np.abs(np.asarray(x) - np.asarray(y)).ravel() for x, y in zip(la, lb, strict=True)]
    )
    assert np.median(diff) < 0.01 * budget, (np.median(diff), budget)
    assert np.quantile(diff, 0.999) < 0.2 * budget, (np.quantile(diff, 0.999), budget)
    assert diff.max() < budget, (diff.max(), budget)


def _losses(workdir: Path) -> list[float]:
    lines = (workdir / "metrics.jsonl").read_text().splitlines()
    return [json.loads(x)["train/loss"] for x in lines if "train/loss" in x]


def _same_run(out: Path, workdir: Path, run, total_steps: int) -> tuple[dict, dict]:
    """Run `run` of group "neonav" trained in `out` as in `workdir`: the same weights (as in the
    data-parallel test, reduction-order noise stays a fraction of steps * lr; a run trained on
    another run's seed, weights or learning rate moves whole steps) and losses. Returns the two
    final evaluations' tables, `out`'s first."""
    _, a = _params(workdir / "neonav" / run.name / "checkpoints")
    _, b = _params(out / "neonav" / run.name / "checkpoints")
    _assert_same_training(a, b, total_steps * run.options.optimizer.learning_rate)
    np.testing.assert_allclose(
        _losses(out / "neonav" / run.name), _losses(workdir / "neonav" / run.name), rtol=1e-3
    )
    ours, theirs = (
        json.loads((w / "neonav" / run.name / "eval" / "tables.json").read_text())
        for w in (out, workdir)
    )
    return ours, theirs


def test_runs_differ_in_seed_weights_and_learning_rate(sweep_cfg):
    runs = expand_runs(sweep_cfg, "neonav")
    assert [r.options.seed for r in runs] == [0, 1]
    assert [r.options.loss.weights["alpha"] for r in runs] == [0.01, 0.1]
    assert [r.options.optimizer.learning_rate for r in runs] == [3e-4, 1e-3]


@pytest.mark.slow
def test_vmapped_runs_equal_runs_one_by_one(swept, sweep_cfg, tmp_path):
    workdir, result = swept
    runs = expand_runs(sweep_cfg, "neonav")
    # Every run's injected learning rate first. Then the trainer runs the last run only: its
    # seed, weight and learning rate all differ from the first run's and the vmapped program
    # holds it in the second slot, so a mixed-up slot or a setting lost on the way fails here;
    # test_run_by_run_sweep_equals_the_vmapped_one holds each run to its one-run program.
    for run in runs:
        swept_dir = workdir / "neonav" / run.name
        lr = ocp.StandardCheckpointer().restore(
            swept_dir / "checkpoints" / str(sweep_cfg.base.total_steps) / "train_state"
        )["opt_state"]
        flat = jax.tree_util.tree_leaves_with_path(lr)
        lrs = [float(v) for p, v in flat if "learning_rate" in jax.tree_util.keystr(p)]
        assert lrs and all(np.isclose(v, run.options.optimizer.learning_rate) for v in lrs)
    for run in runs[-1:]:
        single = tmp_path / run.name
        trainer.train_and_evaluate(run.options, single)  # with its evaluation, compared below
        swept_dir = workdir / "neonav" / run.name
        step_a, a = _params(swept_dir / "checkpoints")
        step_b, b = _params(single / "checkpoints")
        assert step_a == step_b == sweep_cfg.base.total_steps
        lr = run.options.optimizer.learning_rate
        _assert_same_training(a, b, sweep_cfg.base.total_steps * lr)
        np.testing.assert_allclose(_losses(swept_dir), _losses(single), rtol=1e-3)
    # Evaluation of the last run: same episodes, same numbers as the trainer's own evaluation.
    ours = json.loads((workdir / "neonav" / runs[-1].name / "eval" / "tables.json").read_text())
    theirs = json.loads((tmp_path / runs[-1].name / "eval" / "tables.json").read_text())
    for k in ("sr", "spl", "action_accuracy", "path_length", "collision_rate", "episodes"):
        assert ours["learner"]["overall"][k] == pytest.approx(theirs["learner"]["overall"][k])
    for k in ("sr", "spl", "path_length"):
        assert ours["random_walk"]["overall"][k] == theirs["random_walk"]["overall"][k]


@pytest.mark.slow
def test_summary_files_match_the_runs(swept):
    workdir, result = swept
    rows = json.loads((workdir / "summary.json").read_text())
    assert len(rows) == 2  # two settings (alpha, lr), one seed each
    for row in rows:
        [rec] = [
            r
            for r in result["runs"]
            if {k: v for k, v in r["values"].items() if k != "seed"} == row["setting"]
        ]
        tables = json.loads((workdir / "neonav" / rec["run"] / "eval" / "tables.json").read_text())
        assert row["metrics"]["eval/sr"]["mean"] == tables["learner"]["overall"]["sr"]
        assert row["metrics"]["eval/sr"]["std"] == 0.0
    md = (workdir / "summary.md").read_text()
    assert "alpha=0.1" in md and "mean ± standard deviation" in md
    lines = list(csv.DictReader((workdir / "summary.csv").open()))
    assert {ln["metric"] for ln in lines} >= {"eval/sr", "train/loss"}


def _record(group, seed, alpha, sr, diverged=None):
    return {
        "group": group,
        "run": f"s{seed}a{alpha}",
        "variant": "neonav",
        "values": {"seed": seed, "alpha": alpha},
        "diverged_at": diverged,
        "train": {"loss": 1.0 + seed},
        "eval": {"sr": sr},
    }


def test_a_frozen_sweep_run_folder_evaluates_alone(swept, tmp_path):
    """Each run folder holds its group's encoder, so `experiments.evaluate --workdir` reads it
    as a single run's: its learner on the held-out rooms' features."""
    from neonav_jax import trainers
    from neonav_jax.tables import encoder

    workdir, result = swept
    run = workdir / "neonav" / result["runs"][-1]["run"]
    (enc_dir,) = (workdir / "encoders").iterdir()
    enc = (enc_dir / encoder.ENCODER_FILE).read_bytes()
    assert (run / encoder.ENCODER_FILE).read_bytes() == enc
    out = trainers.evaluate_workdir(run, episodes=4, max_steps=10, strip=0)
    tables = json.loads((out / "tables.json").read_text())
    assert tables["learner"]["overall"]["episodes"] == 4


def test_summary_statistics_over_seeds(tmp_path):
    recs = [
        _record("g", 0, 0.1, 0.2),
        _record("g", 1, 0.1, 0.4),
        _record("g", 2, 0.1, 0.9),
        _record("g", 0, 0.5, 0.5),
        _record("g", 1, 0.5, float("nan"), diverged=3),
    ]
    table = sweep_summary.summarise_sweep(recs)
    by = {r["setting"]["alpha"]: r for r in table["rows"]}
    sr = by[0.1]["metrics"]["eval/sr"]
    assert sr["mean"] == pytest.approx(0.5)
    assert sr["std"] == pytest.approx(np.std([0.2, 0.4, 0.9], ddof=1))
    assert (sr["min"], sr["max"], sr["n"]) == (0.2, 0.9, 3)
    assert by[0.5]["diverged"] == 1 and by[0.5]["metrics"]["eval/sr"]["n"] == 1
    assert "50.0 ± 36.1" in table["markdown"] and "(+1 diverged)" in table["markdown"]
    sweep_summary.write_summary(table, tmp_path)
    rows = list(csv.DictReader((tmp_path / "summary.csv").open()))
    assert any(r["metric"] == "eval/sr" and float(r["mean"]) == pytest.approx(0.5) for r in rows)


def test_non_numeric_axis_is_refused(sweep_cfg):
    bad = apply_overrides(sweep_cfg, [])
    bad.axes.num_envs = [8, 16]
    with pytest.raises(ConfigError, match="num_envs"):
        expand_runs(bad, "neonav")


def test_set_learning_rate_reaches_the_injected_state(sweep_cfg):
    from neonav_jax.train.state import make_optimizer

    cfg = apply_overrides(sweep_cfg.base, ["optimizer.warmup_steps=3"])
    tx = make_optimizer(cfg.optimizer)
    state = tx.init({"w": np.zeros(2, np.float32)})
    new = sweep.set_learning_rate(state, 0.5)
    flat = jax.tree_util.tree_leaves_with_path(new)
    lrs = [float(v) for p, v in flat if "learning_rate" in jax.tree_util.keystr(p)]
    assert lrs == [0.5]


@pytest.mark.slow
def test_run_axis_sharded_over_two_host_devices_matches_one_device(swept, sweep_cfg, tmp_path):
    """The same sweep with its runs split over 2 CPU devices ends where the one-device sweep
    ends, up to the order of floating-point reductions: each device trains whole runs."""
    import os
    import subprocess
    import sys

    workdir, _ = swept
    env = dict(
        os.environ,
        JAX_PLATFORMS="cpu",
        XLA_FLAGS=os.environ["XLA_FLAGS"] + " " + "--xla_force_host_platform_device_count=2",
    )
    out = tmp_path / "sharded"
    cmd = [sys.executable, "-m", "experiments.sweep", "--config", str(TINY_SWEEP)]
    cmd += ["--workdir", str(out)]
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "2 runs over 2 devices" in proc.stdout
    for run in expand_runs(sweep_cfg, "neonav"):
        ours, theirs = _same_run(out, workdir, run, sweep_cfg.base.total_steps)
        # The final evaluation ran sharded too: same episodes, same random walk.
        assert ours["learner"]["overall"]["episodes"] == theirs["learner"]["overall"]["episodes"]
        for k in ("sr", "spl", "path_length", "collision_rate"):
            assert ours["random_walk"]["overall"][k] == theirs["random_walk"]["overall"][k], k


def test_groups_run_by_separate_calls_share_a_workdir_and_the_last_one_writes_the_summary(
    swept, sweep_cfg, tmp_path
):
    """`run_sweep(only=...)`, as the reproduction's parallel stages call it: a call trains
    only its groups, returns the others as pending without a summary, and the call that finds
    every group's records writes the summary over all of them. (The records are copied from
    the finished sweep, so nothing trains here.)"""
    import shutil

    from neonav_jax.config import ConfigError

    workdir, result = swept
    two = ml_collections.ConfigDict(sweep_cfg.to_dict())
    two.groups = ml_collections.ConfigDict(
        {"neonav": sweep_cfg.groups.neonav, "copy": sweep_cfg.groups.neonav}
    )
    shared = tmp_path / "shared"
    shared.mkdir()
    shutil.copytree(workdir / "neonav", shared / "neonav")  # its group trained and evaluated
    first = sweep.run_sweep(two, shared, verbose=False, only=["neonav"])
    assert first["pending"] == ["copy"] and not (shared / "summary.json").exists()
    (shared / "copy").mkdir()
    records = json.loads((shared / "neonav" / "records.json").read_text())
    copied = [dict(r, group="copy") for r in records]
    (shared / "copy" / "records.json").write_text(json.dumps(copied))
    last = sweep.run_sweep(two, shared, verbose=False, only=["copy"])
    rows = json.loads((shared / "summary.json").read_text())
    assert {r["group"] for r in rows} == {"neonav", "copy"} and "pending" not in last
    assert len(last["runs"]) == 2 * len(result["runs"])
    with pytest.raises(ConfigError, match="the sweep's groups are"):
        sweep.run_sweep(two, shared, verbose=False, only=["nope"])


def test_a_rerun_skips_finished_groups_and_finishes_a_cut_evaluation(swept, sweep_cfg, tmp_path):
    """A finished sweep rerun loads each group's records (nothing trained or evaluated); a
    group whose final evaluation was cut (its records file missing, the per-run checkpoints
    already written) is evaluated again from its last checkpoint, to the same tables."""
    import shutil

    workdir, result = swept
    again = sweep.run_sweep(sweep_cfg, workdir, verbose=False)
    assert again["summary"]["rows"] == result["summary"]["rows"]
    cut = tmp_path / "cut"
    shutil.copytree(workdir, cut)
    (cut / "neonav" / "records.json").unlink()
    run = again["runs"][0]["run"]
    shutil.rmtree(cut / "neonav" / run / "eval")
    redone = sweep.run_sweep(sweep_cfg, cut, verbose=False)
    assert redone["summary"]["rows"] == result["summary"]["rows"]
    want = json.loads((workdir / "neonav" / run / "eval" / "tables.json").read_text())
    got = json.loads((cut / "neonav" / run / "eval" / "tables.json").read_text())
    for k in ("sr", "spl", "action_accuracy", "collision_rate", "episodes"):
        assert got["learner"]["overall"][k] == want["learner"]["overall"][k], k
    # the final evaluation's records once, not once per call
    for d in (cut / "neonav" / run, cut / "neonav"):
        f = "metrics.jsonl" if d.name == run else "timing.jsonl"
        ref = (workdir / d.relative_to(cut) / f).read_text()
        assert (d / f).read_text().count('"step": 10') == ref.count('"step": 10'), d / f


@pytest.mark.slow
def test_run_by_run_sweep_equals_the_vmapped_one(swept, sweep_cfg, tmp_path, monkeypatch):
    """``run_by_run``: the group's runs one after another (each its own checkpoints) end
    where the vmapped runs end and evaluate to the same tables; a rerun skips the runs whose
    record is written."""
    workdir, result = swept
    cfg = apply_overrides(sweep_cfg, ["run_by_run=True"])
    out = tmp_path / "by_run"
    made = []
    real = sweep.make_group_chunk
    monkeypatch.setattr(
        sweep, "make_group_chunk", lambda *a, **k: made.append(real(*a, **k)) or made[-1]
    )
    res = sweep.run_sweep(cfg, out, verbose=False)
    # The runs differ only in data (seed, weights, learning rate): one chunk for the group,
    # traced once, so the second run traced and compiled nothing of its training again.
    assert len(made) == 1
    assert getattr(made[0], "step_fn", made[0])._cache_size() == 1
    runs = expand_runs(sweep_cfg, "neonav")
    for run in runs:
        assert (out / "neonav" / "checkpoints" / run.name).is_dir()
        ours, theirs = _same_run(out, workdir, run, sweep_cfg.base.total_steps)
        for k in ("sr", "spl", "path_length", "collision_rate", "episodes"):
            assert ours["learner"]["overall"][k] == pytest.approx(theirs["learner"]["overall"][k])
    assert [r["run"] for r in res["runs"]] == [r["run"] for r in result["runs"]]
    # The group's records gone, each run's record.json left: nothing is trained again.
    (out / "neonav" / "records.json").unlink()
    monkeypatch.setattr(sweep.loop, "run", lambda *a, **k: pytest.fail("trained again"))
    again = sweep.run_sweep(cfg, out, verbose=False)
    assert again["summary"]["rows"] == res["summary"]["rows"]


def test_a_sweep_cut_mid_training_resumes_to_the_same_runs(swept, sweep_cfg, tmp_path):
    """A copy of the sweep as if killed after its step-5 checkpoint (the group's step-10
    checkpoint, the runs' final exports, records and evaluations gone) resumes to the same
    metrics.jsonl, bit for bit, and the same final parameters."""
    import shutil

    workdir, result = swept
    cut = tmp_path / "cut"
    shutil.copytree(workdir, cut, ignore=shutil.ignore_patterns("eval", "*.png", "records.json"))
    shutil.rmtree(cut / "neonav" / "checkpoints" / str(sweep_cfg.base.total_steps))
    runs = expand_runs(sweep_cfg, "neonav")
    for run in runs:
        shutil.rmtree(cut / "neonav" / run.name / "checkpoints")
    again = sweep.run_sweep(sweep_cfg, cut, verbose=False)
    assert again["summary"]["rows"] == result["summary"]["rows"]
    for run in runs:
        rel = Path("neonav") / run.name
        assert (cut / rel / "metrics.jsonl").read_text() == (
            workdir / rel / "metrics.jsonl"
        ).read_text()
        (_, a), (_, b) = _params(workdir / rel / "checkpoints"), _params(cut / rel / "checkpoints")
        for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_stack_and_unstack_round_trip_on_the_host_without_compiling():
    """Runs stacked and taken apart again, every dtype kept; no XLA program compiled for it
    (a `jnp.stack` or `x[i]` per leaf compiled one per leaf shape)."""
    import jax.numpy as jnp
    from jax import monitoring

    trees = [
        {
            "w": jnp.full((3, 2), i, jnp.float32),
            "h": jnp.full((2,), i, jnp.bfloat16),
            "n": jnp.asarray(i, jnp.int32),
            "k": jax.random.PRNGKey(i),
        }
        for i in range(3)
    ]
    compiles = []

    def listen(event, duration, **kw):
        if event == "/jax/core/compile/backend_compile_duration":
            compiles.append(duration)

    monitoring.register_event_duration_secs_listener(listen)
    try:
        stacked = parallel.stack(trees)
        back = [parallel.unstack(stacked, i) for i in range(3)]
    finally:
        monitoring.unregister_event_duration_listener(listen)
    assert compiles == []  # checked: jnp.stack in `stack` fails here
    assert stacked["w"].shape == (3, 3, 2) and stacked["h"].dtype == jnp.bfloat16
    for a, b in zip(trees, back, strict=True):
        for k in a:
            assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape, k
            np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]))
