"""The one training driver: a run folder, a jitted chunk called in a loop, and what a run
owes its user (resume, checkpoints, metrics, progress, a clean stop).

    algo = imitation.algorithm(opts, world)       # or rl.algorithm(...), sweep.algorithm(...)
    result = loop.run(algo, opts, Paths.single(workdir), resume=prepare_workdir(...))

What differs between imitation, the actor-critic baselines and a vmapped sweep is an
`Algorithm` (docs/interfaces.md): pure functions over an explicit carry. The driver owns
everything else, in this order per chunk: call the chunk, stop on a non-finite metric (naming
the step and the term), write ``metrics.jsonl`` / ``timing.jsonl`` / TensorBoard, update the
progress bar, evaluate every ``config.eval_every`` steps, checkpoint every
``config.checkpoint_every`` steps, and on Ctrl-C save and return. A resumed run restarts from
the latest checkpoint and truncates the metric files past it, so it writes what an
uninterrupted run writes.
"""

from __future__ import annotations

import os
import shutil
import signal
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from tqdm.auto import tqdm

from neonav_jax.config import ConfigError
from neonav_jax.options import expect
from neonav_jax.train.checkpoint import Checkpointer
from neonav_jax.train.writer import (
    MetricWriter,
    NonFiniteError,
    first_non_finite,
    plot_curves,
    plot_eval_curve,
    read_jsonl,
)

__all__ = [
    "Algorithm",
    "Paths",
    "Interrupt",
    "WorkdirError",
    "NonFiniteError",
    "check_chunking",
    "prepare_workdir",
    "run",
    "write_atomic",
    "write_eval",
]


class WorkdirError(RuntimeError):
    """The workdir belongs to another config (rerun with --force to override)."""


class Algorithm(NamedTuple):
    """One kind of training, as the driver sees it (docs/interfaces.md).

    Attributes:
      name: the progress bar's label.
      carry: the initial carry, also the template a checkpoint restores into.
      chunk: ``chunk(carry, start_step int32) -> (carry, metrics)``, jitted (the carry may be
        donated): ``config.steps_per_chunk`` steps; metrics ``[steps]`` arrays, ``[R, steps]``
        with ``num_runs = R > 1``.
      to_items: carry -> checkpoint items (a dict of pytrees, e.g. learner and world).
      from_items: checkpoint items -> carry, placed on the devices (also applied to `carry`
        at a fresh start, so both paths place it alike).
      summarise: one run's chunk metrics -> ``{name: float}`` (written as ``train/<name>``).
      postfix: a summary -> the progress bar's few fields.
      frames_per_step: env frames one step consumes per run.
      evaluate: ``evaluate(carry) -> [overall table per run]`` (written as ``eval/*``), or
        None; run every ``config.eval_every`` steps before the last.
      finish: ``finish(carry, step, writers, summaries) -> result``: the final evaluation
        (after the curves are drawn), writing its metrics with `write_eval`.
      num_runs: R, the runs trained together (a sweep's vmapped axis); 1 otherwise.
      on_diverged: ``on_diverged(run, step, term)`` for R > 1 (that run is marked, the
        others go on); a single run stops with `NonFiniteError` instead.
    """

    name: str
    carry: Any
    chunk: Callable
    to_items: Callable[[Any], dict]
    from_items: Callable[[dict], Any]
    summarise: Callable[[dict], dict]
    postfix: Callable[[dict], dict]
    frames_per_step: int
    evaluate: Callable[[Any], list[dict]] | None
    finish: Callable[..., Any]
    num_runs: int = 1
    on_diverged: Callable[[int, int, str], None] | None = None


@dataclass(frozen=True)
class Paths:
    """Where a run writes: checkpoints, one metrics folder per run, timing."""

    checkpoints: Path
    runs: Sequence[Path]
    timing: Path

    @classmethod
    def single(cls, workdir: str | Path) -> Paths:
        workdir = Path(workdir)
        return cls(workdir / "checkpoints", (workdir,), workdir)


# ----------------------------------------------------------------------------- workdir
def check_chunking(opts) -> None:
    """total_steps, checkpoint_every (and eval_every) must be whole chunks."""
    n = opts.steps_per_chunk
    for key in ("total_steps", "checkpoint_every", "eval_every"):
        if getattr(opts, key) % n:
            raise ConfigError(
                f"config.{key}={getattr(opts, key)} must be a multiple of "
                f"config.steps_per_chunk={n}"
            )


def prepare_workdir(source: str, workdir: Path, force: bool) -> bool:
    """Write or check `config.json` (`source`: the run's config as JSON, `Options.source`);
    returns whether earlier checkpoints may be resumed."""
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    path = workdir / "config.json"
    text = source
    if path.exists() and path.read_text() != text:
        if not force:
            raise WorkdirError(
                f"{workdir} was made by another config (see {path}); use a new --workdir, or "
                "--force to start over there with this config"
            )
        for name in ("metrics.jsonl", "timing.jsonl"):
            (workdir / name).unlink(missing_ok=True)
        write_atomic(path, text)
        return False
    if not path.exists():
        write_atomic(path, text)
    return True


def write_atomic(path: Path, text: str) -> None:
    """`text` into `path` through a rename: processes sharing a workdir (a sweep's groups on
    one GPU) never read a half-written file."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


class Interrupt:
    """SIGINT sets a flag; the loop saves at the next chunk boundary and exits cleanly."""

    def __init__(self):
        self.hit = False

    def __enter__(self):
        self._old = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, *_):
        if self.hit:  # a second Ctrl-C: give up at once
            raise KeyboardInterrupt
        self.hit = True

    def __exit__(self, *exc):
        signal.signal(signal.SIGINT, self._old)


def write_eval(writer: MetricWriter, step: int, overall: dict, prefix: str = "eval") -> None:
    """An evaluation's overall metrics to metrics.jsonl, its wall-clock ones to timing.jsonl
    (so that runs of one config and seed write identical metrics files)."""
    timing = {k: v for k, v in overall.items() if "wall_time" in k}
    writer.write(step, {f"{prefix}/{k}": v for k, v in overall.items() if k not in timing})
    writer.write(step, {f"{prefix}/{k}": v for k, v in timing.items()}, name="timing.jsonl")


def _restore_or_wipe(ckpt: Checkpointer, algo: Algorithm, resume: bool, keep: int, say):
    """``(checkpointer, start step, carry)``: the latest checkpoint when resuming, else a
    fresh carry and no checkpoints left from an earlier config."""
    for tmp in ckpt.incomplete():
        say(f"ignoring incomplete checkpoint {tmp} (a save that never finished); removed")
        shutil.rmtree(tmp, ignore_errors=True)
    if resume and ckpt.latest_step() is not None:
        start, items = ckpt.restore(algo.to_items(algo.carry))
        say(f"resumed from {ckpt.directory / str(start)}")
        return ckpt, start, algo.from_items(items)
    if ckpt.all_steps():
        for s in ckpt.all_steps():
            shutil.rmtree(ckpt.directory / str(s), ignore_errors=True)
        ckpt = Checkpointer(ckpt.directory, keep=keep)
    return ckpt, 0, algo.from_items(algo.to_items(algo.carry))


# ----------------------------------------------------------------------------- the loop
def run(algo: Algorithm, opts, paths: Paths, resume: bool, verbose: bool = True) -> Any:
    """Train `algo` to ``config.total_steps`` (resuming if `resume` and a checkpoint exists),
    then `algo.finish`. Returns its result, or ``{"interrupted_at": step}`` after Ctrl-C
    (in training: saved at the chunk's end; in the final evaluation: the last checkpoint is
    the final step's, so a rerun only evaluates).

    Raises `NonFiniteError` (a single run) when a metric stops being finite; the last good
    checkpoint is kept."""
    opts = expect(opts, "run")
    say = print if verbose else (lambda *a, **k: None)
    check_chunking(opts)
    keep = opts.keep_checkpoints
    ckpt, start, carry = _restore_or_wipe(
        Checkpointer(paths.checkpoints, keep=keep), algo, resume, keep, say
    )
    writers = [MetricWriter(d, tensorboard=opts.tensorboard) for d in paths.runs]
    timing = writers[0] if Path(paths.timing) == Path(paths.runs[0]) else None
    timing = timing or MetricWriter(paths.timing, tensorboard=False)
    final = start >= opts.total_steps  # only the final evaluation is left to run
    for w in {id(w): w for w in (*writers, timing)}.values():
        w.truncate_after(start, final=final)
        w.truncate_after(start, "timing.jsonl", final=final)

    def close():
        for w in {id(w): w for w in (*writers, timing)}.values():
            w.close()
        ckpt.close()

    n_chunk, total = opts.steps_per_chunk, opts.total_steps
    bar = tqdm(
        total=total, initial=start, unit="step", dynamic_ncols=True, desc=algo.name,
        disable=not verbose,
    )  # fmt: skip
    step, summaries = start, []
    with Interrupt() as interrupt:
        while step < total:
            t0 = time.perf_counter()
            new_carry, metrics = algo.chunk(carry, jnp.asarray(step, jnp.int32))
            metrics = jax.device_get(metrics)
            dt = time.perf_counter() - t0
            per_run = [metrics] if algo.num_runs == 1 else _split_runs(metrics, algo.num_runs)
            for i, m in enumerate(per_run):
                bad = first_non_finite(m)
                if bad is None:
                    continue
                at, term = step + bad[0] + 1, bad[1]
                if algo.on_diverged is None:
                    bar.close()
                    close()
                    raise NonFiniteError(
                        f"step {at}: loss term {term!r} is not finite; stopped, the last good "
                        f"checkpoint ({ckpt.latest_step()}) is kept. Lower the learning rate "
                        "or check the data."
                    )
                algo.on_diverged(i, at, term)
            carry = new_carry
            step += n_chunk
            summaries = [algo.summarise(m) for m in per_run]
            for w, s in zip(writers, summaries, strict=True):
                w.write(step, {f"train/{k}": v for k, v in s.items()})
            fps = algo.num_runs * algo.frames_per_step * n_chunk / dt
            rec = {"frames_per_s": fps, "chunk_s": dt}
            if algo.num_runs > 1:
                rec["runs"] = algo.num_runs
            timing.write(step, rec, name="timing.jsonl")
            bar.update(n_chunk)
            bar.set_postfix(**algo.postfix(summaries[0]), fps=f"{fps:,.0f}")
            due = opts.eval_every and step % opts.eval_every == 0 and step < total
            if algo.evaluate is not None and due:
                for w, overall in zip(writers, algo.evaluate(carry), strict=True):
                    write_eval(w, step, overall)
            if step % opts.checkpoint_every == 0 or step == total:
                ckpt.save(step, algo.to_items(carry))
            if interrupt.hit:
                if ckpt.latest_step() != step:
                    ckpt.save(step, algo.to_items(carry))
                bar.close()
                say(
                    f"interrupted at step {step}: saved {paths.checkpoints / str(step)}; "
                    "rerun the same command to resume"
                )
                close()
                return {"interrupted_at": step}
    bar.close()
    ckpt.close()
    for d in paths.runs:
        records = read_jsonl(Path(d) / "metrics.jsonl")
        keys = [k for k in records[-1] if k.startswith("train/")] if records else None
        plot_curves(records, Path(d) / "learning_curves.png", keys=keys)
    try:
        result = algo.finish(carry, step, writers, summaries)
    except KeyboardInterrupt:  # Ctrl-C lands between the evaluation's compiled calls
        say(
            f"\ninterrupted during the final evaluation at step {step}: the checkpoint "
            f"{paths.checkpoints / str(step)} is saved; rerun the same command to evaluate it"
        )
        return {"interrupted_at": step}
    finally:
        for w in {id(w): w for w in (*writers, timing)}.values():
            w.close()
    for d in paths.runs:  # after finish, so the final evaluation is on the curve
        plot_eval_curve(
            read_jsonl(Path(d) / "metrics.jsonl"), Path(d) / "eval_curve.png", algo.frames_per_step
        )
    return result


def _split_runs(metrics: dict, n: int) -> list[dict]:
    """``{k: [R, steps]}`` -> R dicts of ``[steps]``."""
    return [{k: v[i] for k, v in metrics.items()} for i in range(n)]
