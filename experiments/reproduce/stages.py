"""The whole reproduction as one resumable command: the imitation sweep (ablation A, NeoNav,
the improved model; three seeds each, one after another), the four learned baselines, the
random walk, then every table, the claims and the figures (`report.reproduce`).

    python -m experiments.reproduce run --cpu --workdir runs/claims [--stages ...] [--jobs N]

Stages run one after another (``--jobs N``: N at a time, each its own process, for a GPU
that fits several), each in its own folder under the workdir (``sweep/``, one stage
``sweep:<group>`` per group of the sweep; ``baselines/<name>/seed_<k>/``: every baseline,
the random walk too, with the seeds of
`SEEDS`, one stage ``<name>:<k>`` each, seed by seed; Table 4's baselines, `TABLE4`, are also
evaluated within 1000 steps); a stage whose evaluation is written is skipped, and one cut
short resumes from its checkpoints (the drivers' own resume), so rerunning the command after
an interruption finishes the job. ``stages.json`` records each stage's wall time and device;
``reproduction/`` gets the tables (``claims.md``, ``reproduction.md``, ``results.json``,
``fig8.png`` .. ``fig12.png``).

--cpu: the CPU recipe, on the frozen-feature path: the imitation models of
experiments/configs/sweeps/frozen_claims.py (`default.py` for each variant, make train's
budget) and the baselines of ``baselines/frozen_<name>.py`` (`common.frozen`: the same
encoder's features, 2,048,000 frames; the random walk on the same world), every held-out
evaluation over `EVAL_EPISODES` episodes; without it the paper's sizes (sweeps/reproduce.py and
the baseline configs as they are), for a GPU.

--shaped (with --cpu): the learned baselines on `common.shaped`'s recipe instead, the geodesic
progress shaping (`rl.progress_reward` = `common.SHAPING`) and the imitation learners' frames
(`common.MATCHED_FRAMES`, 5,120,000); the env's reward and every evaluation stay the paper's.
At 2,048,000 frames on the paper's reward TD-A3C and HAUSR stay under 20 % SR in the training
rooms (docs/baselines.md); the shaped recipe is about 2.5x their frames, a GPU's job.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax

from experiments.configs.baselines import common
from experiments.reproduce.report import reproduce
from neonav_jax import trainers
from neonav_jax.config import apply_overrides, load_config
from neonav_jax.train.actor_critic import baselines
from neonav_jax.train.sweeps.config import expand_runs, group_names
from neonav_jax.train.sweeps.sweep import run_sweep

__all__ = [
    "BASELINES",
    "EVAL_EPISODES",
    "SEEDS",
    "TABLE4",
    "TABLE4_STEPS",
    "Stage",
    "baseline_config",
    "plan",
    "run",
    "main",
]

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "experiments" / "configs"
#: The learned baselines, then the random walk (one evaluation, no training).
BASELINES = ("td_a3c", "gla3c", "lstm_nav", "hausr", "random_walk")
#: The seeds of each baseline, as the sweep's (`config.seed`: the initialisation and the
#: training draws; for the random walk, its actions on the same episodes).
SEEDS = (0, 1, 2)
#: Table 4's baselines (the paper's rows beside NeoNav and ours): their stages also evaluate
#: the same test episodes within `TABLE4_STEPS` actions, as the sweep does
#: (``extra_eval_max_steps``), into ``eval/test-step<N>-max1000/``.
TABLE4 = ("gla3c", "hausr")
TABLE4_STEPS = 1000
#: Held-out episodes of every evaluation in the CPU reproduction: the same ones for each
#: method (the sweep's config sets the same number).
EVAL_EPISODES = 1000


@dataclass(frozen=True)
class Stage:
    """One unit of the reproduction: `start()` trains and evaluates into `workdir` (resuming
    what is there); `finished` is the file that says it is done."""

    name: str
    workdir: Path
    finished: Path
    start: Callable[[], Any]


def _sweep_stages(workdir: Path, cpu: bool) -> list[Stage]:
    """One stage per group of the sweep (``sweep:<group>``), all in one sweep workdir: a
    group is done when its ``records.json`` is written (the sweep's own marker), and the
    last group to finish writes the sweep's summary."""
    cfg = load_config(CONFIGS / "sweeps" / ("frozen_claims.py" if cpu else "reproduce.py"))
    names = group_names(cfg)
    for g in names:
        expand_runs(cfg, g)  # validates every run's config
    out = workdir / "sweep"

    def stage(g: str) -> Stage:
        return Stage(
            f"sweep:{g}", out, out / g / "records.json", lambda: run_sweep(cfg, out, only=[g])
        )

    return [stage(g) for g in names]


def baseline_config(name: str, seed: int, cpu: bool, shaped: bool = False):
    """Baseline `name`'s config in the reproduction, with `seed`: the GPU config as it is, or
    (`cpu`) its frozen-feature recipe (the random walk on that world; `shaped`: the shaped
    recipe, `common.shaped`), every held-out evaluation over `EVAL_EPISODES` episodes."""
    if shaped and not cpu:
        raise ValueError("the shaped baselines are a recipe of the frozen-feature path: add --cpu")
    if not cpu:
        cfg = load_config(CONFIGS / "baselines" / f"{name}.py")
    elif name == "random_walk":
        cfg = common.frozen_world(load_config(CONFIGS / "baselines" / f"{name}.py"))
    elif shaped:
        cfg = common.shaped(load_config(CONFIGS / "baselines" / f"{name}.py"))
    else:
        cfg = load_config(CONFIGS / "baselines" / f"frozen_{name}.py")
    over = [f"seed={seed}"] + ([f"eval.episodes={EVAL_EPISODES}"] if cpu else [])
    return apply_overrides(cfg, over)


def _baseline_stage(workdir: Path, name: str, seed: int, cpu: bool, shaped: bool) -> Stage:
    cfg = baseline_config(name, seed, cpu, shaped)
    baselines.check(cfg)
    out = workdir / "baselines" / name / f"seed_{seed}"
    tables = out / "eval" / "tables.json"
    if name not in TABLE4:
        return Stage(
            f"{name}:{seed}", out, tables, lambda: baselines.train_and_evaluate_rl(cfg, out)
        )
    step = 0 if cfg.trainer == "none" else int(cfg.total_steps)  # the final checkpoint's
    extra = out / "eval" / f"test-step{step}-max{TABLE4_STEPS}" / "tables.json"

    def start():
        if not tables.exists():  # trained and evaluated in an earlier call: only Table 4's
            res = baselines.train_and_evaluate_rl(cfg, out)
            if isinstance(res, dict) and "interrupted_at" in res:
                return res
        trainers.evaluate_run(cfg, out, max_steps=TABLE4_STEPS)
        return {}

    return Stage(f"{name}:{seed}", out, extra, start)


def plan(workdir: str | Path, cpu: bool = True, shaped: bool = False) -> list[Stage]:
    """Every stage of the reproduction, in order: the sweep, then the baselines seed by seed
    (every baseline's first seed, then every second one: a cut run has them all at n=1 first;
    configs loaded and checked here, so a bad one fails before any training)."""
    workdir = Path(workdir)
    rest = [_baseline_stage(workdir, b, k, cpu, shaped) for k in SEEDS for b in BASELINES]
    return [*_sweep_stages(workdir, cpu), *rest]


def _run_parallel(stages: list[Stage], jobs: int, command, logs: Path, poll_s: float) -> list[str]:
    """Each stage's `command(stage)` as its own process, `jobs` at a time, its output in
    ``logs/<stage>.log``; the names of the stages whose process failed. Ctrl-C (or SIGTERM)
    sends one SIGINT to each running process (each saves its checkpoints), waits for them,
    and re-raises. The processes start detached from the terminal (their own process group),
    so its Ctrl-C reaches them only through this one: a second SIGINT would make a trainer
    quit without saving."""
    logs.mkdir(parents=True, exist_ok=True)
    # Several processes on one accelerator: each takes the memory it needs, not 75 % of it.
    env = dict(os.environ, XLA_PYTHON_CLIENT_PREALLOCATE="false")
    queue, running, failed = list(stages), {}, []

    def on_term(*_):
        raise KeyboardInterrupt

    old_term = signal.signal(signal.SIGTERM, on_term)
    try:
        while queue or running:
            while queue and len(running) < jobs:
                s = queue.pop(0)
                log = open(logs / f"{s.name.replace(':', '_')}.log", "w")  # noqa: SIM115
                out = dict(stdout=log, stderr=subprocess.STDOUT)
                proc = subprocess.Popen(command(s), **out, env=env, start_new_session=True)
                running[s.name] = (proc, log, time.perf_counter())
                print(f"{s.name}: started ({log.name})", flush=True)
            time.sleep(poll_s)
            for name, (proc, log, t) in list(running.items()):
                if proc.poll() is None:
                    continue
                log.close()
                del running[name]
                minutes = (time.perf_counter() - t) / 60
                print(f"{name}: exit status {proc.returncode} after {minutes:.1f} min", flush=True)
                if proc.returncode != 0:
                    failed.append(name)
    except KeyboardInterrupt:
        for proc, _, _ in running.values():
            proc.send_signal(signal.SIGINT)
        for proc, log, _ in running.values():
            proc.wait()
            log.close()
        raise
    finally:
        signal.signal(signal.SIGTERM, old_term)
    return failed


def run(
    workdir: str | Path,
    cpu: bool = True,
    only: tuple[str, ...] | None = None,
    stages: list[Stage] | None = None,
    shaped: bool = False,
    jobs: int = 1,
    report: bool = True,
    command=None,
    poll_s: float = 2.0,
) -> dict:
    """Run the stages not yet finished (those in `only`, if given), then the tables.

    Returns ``{"stages": {name: {"seconds", "skipped"}}, "wall_s", "claims"}``; writes
    ``stages.json`` and ``reproduction/``. An interrupted stage (Ctrl-C) stops the command
    with its progress saved; the next run resumes it. ``jobs > 1`` runs the stages as that
    many processes at once (each this command with ``--stages <stage> --no-report``, or
    `command(stage)`; logs in ``logs/``), for one GPU that fits several: a failed or cut
    process leaves its stage to the next call (``"failed"`` names them), and the tables
    wait for every stage."""
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    stages = stages if stages is not None else plan(workdir, cpu, shaped)
    if only:  # a name picks that stage; "td_a3c" picks every "td_a3c:<seed>"
        picked = lambda s: s.name in only or s.name.split(":")[0] in only
        unknown = set(only) - {n for s in stages for n in (s.name, s.name.split(":")[0])}
        if unknown:
            names = ", ".join(dict.fromkeys(s.name.split(":")[0] for s in stages))
            raise ValueError(
                f"unknown stage(s) {sorted(unknown)}: the stages are {names} "
                "(a baseline's seeds: <name>:<seed>)"
            )
        stages = [s for s in stages if picked(s)]
    log_path = workdir / "stages.json"
    read_log = lambda: json.loads(log_path.read_text()) if log_path.exists() else {}
    log = read_log()
    t0 = time.perf_counter()
    device = jax.devices()[0].device_kind
    if jobs > 1:
        todo = [s for s in stages if not s.finished.exists()]
        flags = (["--cpu"] if cpu else []) + (["--shaped"] if shaped else [])
        me = [sys.executable, "-m", "experiments.reproduce", "run", "--workdir", str(workdir)]
        command = command or (lambda s: [*me, "--stages", s.name, "--no-report", *flags])
        done = len(stages) - len(todo)
        print(f"{done} of {len(stages)} stages done before; {jobs} at a time", flush=True)
        try:
            failed = _run_parallel(todo, jobs, command, workdir / "logs", poll_s)
        except KeyboardInterrupt:
            print("\ninterrupted; rerun the same command to resume the cut stages")
            return {"stages": read_log(), "wall_s": time.perf_counter() - t0, "interrupted": "jobs"}
        log = read_log()
        if failed:
            names = ", ".join(failed)
            print(f"{names}: did not finish (logs: {workdir / 'logs'}); rerun to resume")
            return {"stages": log, "wall_s": time.perf_counter() - t0, "failed": failed}
    n_stages = len(stages)
    for i, s in enumerate(stages if jobs == 1 else [], 1):  # jobs > 1: each ran in a process
        if s.finished.exists():
            print(f"[{i}/{len(stages)}] {s.name}: done before ({s.finished}), skipped")
            continue
        print(f"[{i}/{len(stages)}] {s.name} -> {s.workdir}", flush=True)
        t = time.perf_counter()
        try:
            out = s.start()
        except KeyboardInterrupt:  # Ctrl-C before the driver's own handler (world, tables)
            print(f"\n{s.name}: interrupted while starting; nothing of it was lost")
            out = {"interrupted_at": None}
        seconds = time.perf_counter() - t
        # Read again: another call with other --stages may share the workdir (and its log).
        log = read_log()
        prev = log.get(s.name, {}).get("seconds", 0.0)  # a resumed stage adds its time
        log[s.name] = {"seconds": prev + seconds, "device": device}
        log_path.write_text(json.dumps(log, indent=1))
        if isinstance(out, dict) and "interrupted_at" in out:
            print(f"{s.name} interrupted; rerun the same command to resume it")
            return {"stages": log, "wall_s": time.perf_counter() - t0, "interrupted": s.name}
    if not report:
        return {"stages": log, "wall_s": time.perf_counter() - t0}
    res = reproduce(workdir, workdir / "reproduction")
    wall = time.perf_counter() - t0
    total = sum(v["seconds"] for v in log.values())
    print(
        f"\nreproduction: {n_stages} stages; this command {wall / 60:.1f} min, all stages "
        f"{total / 60:.1f} min ({device}); tables in {workdir / 'reproduction'}"
    )
    return {"stages": log, "wall_s": wall, "claims": res["claims"]}


def main(argv: list[str] | None = None) -> int:

    from experiments.cli import Parser

    p = Parser(prog="python -m experiments.reproduce run", description=__doc__)
    p.add_argument("--workdir", required=True, help="where the runs and the tables go")
    p.add_argument("--cpu", action="store_true", help="the CPU sizes (see above)")
    p.add_argument(
        "--shaped",
        action="store_true",
        help="with --cpu: the learned baselines on the shaped recipe (see above)",
    )
    p.add_argument(
        "--stages",
        default="",
        help="comma-separated subset of: sweep,"
        + ",".join(BASELINES)
        + " (a baseline's seeds: <name>:<seed>; default: all)",
    )
    p.add_argument(
        "--jobs",
        type=int,
        default=1,
        help="stages run at once, each its own process (a GPU that fits several; default 1)",
    )
    p.add_argument("--no-report", action="store_true", help="train only; no tables at the end")
    a = p.parse_args(argv)
    if a.jobs < 1:
        p.error(f"--jobs must be at least 1, got {a.jobs}")
    only = tuple(x for x in a.stages.split(",") if x) or None
    from neonav_jax.train.cache import enable_compilation_cache, hoist_large_constants

    hoist_large_constants()
    # Every run of a model compiles the same programs: later runs (and a resumed call) load
    # them from the persistent cache instead of compiling again.
    enable_compilation_cache()
    try:
        out = run(
            a.workdir, cpu=a.cpu, only=only, shaped=a.shaped, jobs=a.jobs, report=not a.no_report
        )
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 130 if "interrupted" in out else 1 if "failed" in out else 0
