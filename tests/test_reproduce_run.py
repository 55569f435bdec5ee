"""The one-command reproduction's orchestration: every stage's config loads and validates, the
stages run in order, a finished stage is skipped on a rerun, an interrupted one stops the
command and is resumed by the next, and the tables are written at the end. (What each stage
runs, the sweep and the baseline drivers, is tested in tests/train.)"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import pytest

from experiments.reproduce import stages as reproduce_stages
from experiments.reproduce.__main__ import main as reproduce_main
from experiments.reproduce.stages import Stage
from neonav_jax.config import load_config
from neonav_jax.options import decode
from neonav_jax.tables import encoder
from neonav_jax.train import build


def test_plan_loads_every_stage_at_cpu_size(tmp_path):
    stages = reproduce_stages.plan(tmp_path, cpu=True)
    seeds = reproduce_stages.SEEDS
    groups = ["ablation_a", "ablation_c", "improved", "neonav"]  # one stage per sweep group
    want = [f"{b}:{k}" for k in seeds for b in reproduce_stages.BASELINES]  # seed by seed
    assert [s.name for s in stages] == [*(f"sweep:{g}" for g in groups), *want]
    assert len(seeds) >= 3
    # A group is done where the sweep itself marks it (so older workdirs resume as they are).
    assert stages[0].finished == tmp_path / "sweep" / "ablation_a" / "records.json"
    assert {s.workdir for s in stages[:4]} == {tmp_path / "sweep"}
    second = len(groups) + len(reproduce_stages.BASELINES)  # td_a3c's second seed
    assert stages[second].workdir == tmp_path / "baselines" / "td_a3c" / f"seed_{seeds[1]}"


def test_the_cpu_plan_is_the_frozen_recipe_with_one_set_of_episodes(tmp_path):
    """Every CPU baseline reads the imitation learners' features (one encoder recipe) and
    every method, the random walk and the sweep included, is judged on the same episodes."""
    sweep = load_config(reproduce_stages.CONFIGS / "sweeps" / "frozen_claims.py")
    n = reproduce_stages.EVAL_EPISODES
    assert sweep.base.eval.episodes == n and sweep.base.features.frozen
    for name in reproduce_stages.BASELINES:
        cfg = reproduce_stages.baseline_config(name, 2, cpu=True)
        assert cfg.seed == 2 and cfg.eval.episodes == n
        assert (cfg.eval.seed, cfg.eval.max_steps) == (
            sweep.base.eval.seed,
            sweep.base.eval.max_steps,
        )
        assert cfg.data.to_dict() == sweep.base.data.to_dict()
        assert cfg.env.to_dict() == sweep.base.env.to_dict()
        if name != "random_walk":
            assert build.frozen_features(decode(cfg))
            assert cfg.features.pretrain_steps == sweep.base.features.pretrain_steps
            assert encoder.encoder_seed(decode(cfg)) == sweep.base.seed  # one table for every seed
    gpu = reproduce_stages.baseline_config("td_a3c", 0, cpu=False)
    assert not build.frozen_features(decode(gpu)) and gpu.eval.episodes == 1000


def test_the_shaped_plan_changes_the_learners_reward_and_frames_only(tmp_path):
    """--shaped: each learned baseline is its paper recipe with the geodesic shaping and the
    imitation learners' frames (and the schedules derived from the frames); the random walk,
    the world, the features and the episodes stay the same; without --cpu it is refused."""
    from experiments.configs.baselines import common

    derived = {"total_steps", "eval_every", "checkpoint_every", "log_every", "steps_per_chunk"}
    derived |= {"curriculum", "rl"}
    for name in reproduce_stages.BASELINES:
        paper = reproduce_stages.baseline_config(name, 1, cpu=True).to_dict()
        shaped = reproduce_stages.baseline_config(name, 1, cpu=True, shaped=True).to_dict()
        if name == "random_walk":
            assert shaped == paper
            continue
        assert {k for k in shaped if shaped[k] != paper[k]} <= derived, name
        assert {k for k, v in shaped["rl"].items() if v != paper["rl"][k]} == {"progress_reward"}
        assert shaped["rl"]["progress_reward"] == common.SHAPING > 0
        assert paper["rl"]["progress_reward"] == 0
        frames = lambda c: c["total_steps"] * c["num_envs"] * c["rl"]["rollout_length"]
        assert frames(shaped) == common.MATCHED_FRAMES > frames(paper)
        assert shaped["curriculum"]["steps"] == shaped["total_steps"] // 2
        assert shaped["total_steps"] % shaped["steps_per_chunk"] == 0
    stages = reproduce_stages.plan(tmp_path, cpu=True, shaped=True)
    hausr = next(s for s in stages if s.name == "hausr:0")
    steps = common.MATCHED_FRAMES // (256 * 20)  # its final checkpoint's Table 4 folder
    assert hausr.finished.parent.name == f"test-step{steps}-max1000"
    with pytest.raises(ValueError, match="--cpu"):
        reproduce_stages.baseline_config("td_a3c", 0, cpu=False, shaped=True)


def test_table4_baselines_are_also_evaluated_within_1000_steps(tmp_path, monkeypatch):
    """GLA3C's and HAUSR's stages end with the 1000-step evaluation (Table 4), and a rerun
    after training finished runs only that evaluation; other baselines end at their tables."""
    calls = []

    def train(cfg, out):
        calls.append(("train", cfg.model.variant))
        (out / "eval").mkdir(parents=True, exist_ok=True)
        (out / "eval" / "tables.json").write_text("{}")
        return {}

    def evaluate(cfg, out, max_steps):
        calls.append(("evaluate", max_steps))

    monkeypatch.setattr(reproduce_stages.baselines, "train_and_evaluate_rl", train)
    monkeypatch.setattr(reproduce_stages.trainers, "evaluate_run", evaluate)
    stages = {s.name: s for s in reproduce_stages.plan(tmp_path, cpu=True)}
    assert set(reproduce_stages.TABLE4) == {"gla3c", "hausr"}
    td, gla = stages["td_a3c:0"], stages["gla3c:1"]
    assert td.finished == td.workdir / "eval" / "tables.json"
    # The folder `experiments.evaluate --max-steps 1000` writes after the final update.
    final = load_config(reproduce_stages.CONFIGS / "baselines" / "frozen_gla3c.py").total_steps
    assert gla.finished == gla.workdir / "eval" / f"test-step{final}-max1000" / "tables.json"
    gla.start()
    assert calls == [("train", "gla3c"), ("evaluate", 1000)]
    gla.start()  # trained and evaluated before: Table 4's evaluation only
    assert calls[2:] == [("evaluate", 1000)]
    td.start()
    assert calls[3:] == [("train", "td_a3c")]


def _fake_stage(
    root: Path, name: str, calls: list, interrupt_once: set, naps: dict | None = None
) -> Stage:
    """A stage that notes its start in `calls`, is cut once if in `interrupt_once`, and
    sleeps the next of ``naps[name]`` seconds in each start (none if not given)."""
    wd = root / name

    def start():
        calls.append(name)
        if naps and naps.get(name):
            time.sleep(naps[name].pop(0))
        if name in interrupt_once:
            interrupt_once.discard(name)
            return {"interrupted_at": 3}
        (wd / "eval").mkdir(parents=True, exist_ok=True)
        (wd / "eval" / "tables.json").write_text("{}")
        return {}

    return Stage(name, wd, wd / "eval" / "tables.json", start)


def test_stages_run_in_order_skip_when_done_and_resume(tmp_path, monkeypatch):
    calls, interrupt = [], {"b"}
    written = []
    monkeypatch.setattr(
        reproduce_stages, "reproduce", lambda w, out: written.append(out) or {"claims": []}
    )
    # Each start sleeps: b 0.15 s until cut, then 0.05 s when resumed.
    naps = {"a": [0.05], "b": [0.15, 0.05], "c": [0.05]}

    def stages():
        return [_fake_stage(tmp_path, n, calls, interrupt, naps) for n in ("a", "b", "c")]

    def timed_run():
        t = time.perf_counter()
        out = reproduce_stages.run(tmp_path, stages=stages())
        return out, time.perf_counter() - t

    read_log = lambda: json.loads((tmp_path / "stages.json").read_text())
    out, wall_1 = timed_run()
    assert calls == ["a", "b"] and out["interrupted"] == "b" and not written
    cut = read_log()  # the cut stage's time is kept, for its resume to add to
    assert set(cut) == {"a", "b"}
    assert cut["a"]["seconds"] >= 0.05 and cut["b"]["seconds"] >= 0.15, cut
    assert cut["a"]["seconds"] + cut["b"]["seconds"] <= wall_1
    out, wall_2 = timed_run()  # the rerun: a skipped, b resumed
    assert calls == ["a", "b", "b", "c"] and "interrupted" not in out
    assert written == [tmp_path / "reproduction"]
    log = read_log()
    assert set(log) == {"a", "b", "c"} and out["stages"] == log
    # Each stage's time is its starts' (b: both), within the commands' own wall time.
    assert log["a"] == cut["a"]  # skipped: no time added
    assert log["b"]["seconds"] >= cut["b"]["seconds"] + 0.05, (cut, log)
    assert log["c"]["seconds"] >= 0.05, log
    assert log["b"]["seconds"] - cut["b"]["seconds"] + log["c"]["seconds"] <= wall_2
    reproduce_stages.run(tmp_path, stages=stages())  # all done: only the tables again
    assert calls == ["a", "b", "b", "c"] and len(written) == 2
    assert read_log() == log
    with pytest.raises(ValueError, match="unknown stage"):
        reproduce_stages.run(tmp_path, only=("nope",), stages=stages())


def test_two_calls_sharing_a_workdir_keep_each_others_stage_times(tmp_path, monkeypatch):
    """Two calls with different --stages on one workdir (one per GPU process): a stage's
    time is written into the log as it is on disk then, not as it was when the call began."""
    monkeypatch.setattr(reproduce_stages, "reproduce", lambda w, out: {"claims": []})
    other = {"x:1": {"seconds": 5.0, "device": "cpu"}}

    def start():  # the other call finishes x:1 while this one trains x:0
        (tmp_path / "stages.json").write_text(json.dumps(other))
        (tmp_path / "x0").mkdir()
        (tmp_path / "x0" / "done").write_text("")
        return {}

    stage = Stage("x:0", tmp_path / "x0", tmp_path / "x0" / "done", start)
    reproduce_stages.run(tmp_path, stages=[stage])
    assert set(json.loads((tmp_path / "stages.json").read_text())) == {"x:0", "x:1"}


def test_jobs_run_stages_as_concurrent_processes_and_wait_for_all_before_the_tables(
    tmp_path, monkeypatch
):
    """--jobs 2: each unfinished stage is its own process, two at a time (their run times
    overlap), with its output in logs/; the tables come once all are done. A failed process
    leaves no tables and is named; the rerun runs only what is still unfinished."""
    import sys

    written = []
    monkeypatch.setattr(
        reproduce_stages, "reproduce", lambda w, out: written.append(out) or {"claims": []}
    )
    stages = [_fake_stage(tmp_path, n, [], set()) for n in ("a", "b", "c")]
    (tmp_path / "c" / "eval").mkdir(parents=True)
    (tmp_path / "c" / "eval" / "tables.json").write_text("{}")  # done before: not started
    script = (
        "import json, pathlib, sys, time; t = time.time(); time.sleep(1.0); wd = pathlib.Path("
        "sys.argv[1]); fail = sys.argv[2] == 'fail'; print('stage', wd.name); "
        "wd.mkdir(parents=True, exist_ok=True); "
        "(wd / 'span.json').write_text(json.dumps([t, time.time()])); "
        "(wd / 'eval').mkdir(parents=True, exist_ok=True); "
        "fail or (wd / 'eval' / 'tables.json').write_text('{}'); sys.exit(3 if fail else 0)"
    )
    fails = {"b"}
    command = lambda s: [
        sys.executable,
        "-c",
        script,
        str(s.workdir),
        "fail" if s.name in fails else "ok",
    ]
    out = reproduce_stages.run(tmp_path, stages=stages, jobs=2, command=command, poll_s=0.05)
    assert out["failed"] == ["b"] and not written
    assert "stage b" in (tmp_path / "logs" / "b.log").read_text()
    assert not (tmp_path / "c" / "span.json").exists()
    (a0, a1), (b0, b1) = (json.loads((tmp_path / n / "span.json").read_text()) for n in "ab")
    assert a0 < b1 and b0 < a1  # both ran at once
    fails.clear()
    (tmp_path / "a" / "span.json").unlink()
    out = reproduce_stages.run(tmp_path, stages=stages, jobs=2, command=command, poll_s=0.05)
    assert "failed" not in out and written == [tmp_path / "reproduction"]
    assert not (tmp_path / "a" / "span.json").exists()  # finished before: not run again
    assert (tmp_path / "b" / "eval" / "tables.json").exists()


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_ctrl_c_under_jobs_reaches_each_running_stage_once(tmp_path, monkeypatch, signame):
    """Ctrl-C (or SIGTERM) during --jobs: each running process, in a process group of its own
    (a terminal's Ctrl-C does not reach it directly), gets exactly one SIGINT from the
    command, which waits for it and stops as interrupted, without tables."""
    import os
    import signal
    import sys
    import threading

    # Python's own Ctrl-C handling, which an xdist worker turns off for its process.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)

    monkeypatch.setattr(reproduce_stages, "reproduce", lambda w, out: pytest.fail("no tables"))
    stages = [_fake_stage(tmp_path, n, [], set()) for n in ("a", "b")]
    script = "\n".join(
        [
            "import os, pathlib, signal, sys, time",
            "wd = pathlib.Path(sys.argv[1])",
            "wd.mkdir(parents=True, exist_ok=True)",
            "hits = []",
            "signal.signal(signal.SIGINT, lambda *_: hits.append(1))",
            "(wd / 'pgid').write_text(str(os.getpgid(0)))",
            "t = time.time()",
            "while not hits and time.time() - t < 20:",
            "    time.sleep(0.02)",
            "time.sleep(0.3)  # a second SIGINT would land here",
            "(wd / 'sigints').write_text(str(len(hits)))",
        ]
    )
    command = lambda s: [sys.executable, "-c", script, str(s.workdir)]

    def ctrl_c():  # once both processes are up
        while not all((tmp_path / n / "pgid").exists() for n in "ab"):
            threading.Event().wait(0.02)
        os.kill(os.getpid(), getattr(signal, signame))

    threading.Thread(target=ctrl_c, daemon=True).start()
    try:
        out = reproduce_stages.run(tmp_path, stages=stages, jobs=2, command=command, poll_s=0.05)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert out["interrupted"] == "jobs"
    for n in "ab":
        assert (tmp_path / n / "sigints").read_text() == "1"
        assert int((tmp_path / n / "pgid").read_text()) != os.getpgid(0)


def test_ctrl_c_while_a_stage_starts_stops_the_command_cleanly(tmp_path, monkeypatch):
    monkeypatch.setattr(reproduce_stages, "reproduce", lambda w, out: pytest.fail("no tables"))

    def start():
        raise KeyboardInterrupt  # as Ctrl-C lands while a world or view table is built

    out = reproduce_stages.run(tmp_path, stages=[Stage("a", tmp_path / "a", tmp_path / "x", start)])
    assert out["interrupted"] == "a"
    assert "a" in json.loads((tmp_path / "stages.json").read_text())


def test_a_baseline_name_picks_its_seeds(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(reproduce_stages, "reproduce", lambda w, out: {"claims": []})
    names = ("sweep", "x:0", "x:1", "y:0")
    stages = [_fake_stage(tmp_path, n, calls, set()) for n in names]
    reproduce_stages.run(tmp_path, only=("x", "y:0"), stages=stages)
    assert calls == ["x:0", "x:1", "y:0"]


def test_cli_dispatches_run_and_refuses_unknown_stages(tmp_path, capsys):
    code = reproduce_main(["run", "--cpu", "--workdir", str(tmp_path), "--stages", "nope"])
    assert code == 2 and "unknown stage" in capsys.readouterr().err
    shutil.rmtree(tmp_path)
