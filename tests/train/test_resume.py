"""The main job (its frozen-feature path, tiny) with real subprocesses: kill -9, Ctrl-C and
resume, refusals.

One uninterrupted run is the reference; an interrupted-and-resumed run of the same config must
end with the same parameters and the same metrics.jsonl (which also shows that two runs of one
config and seed are identical, one in this process and one across three).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

# One worker runs this module (`make test`: --dist loadgroup), so its module fixtures are
# built once, not once per xdist worker.
pytestmark = pytest.mark.xdist_group("resume")

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "experiments" / "configs" / "tiny_frozen.py"  # make train's path, tiny
ARGS = [
    "--config.total_steps=20",
    "--config.steps_per_chunk=5",
    "--config.checkpoint_every=5",
    "--config.eval.at_end=False",
    # Expert-driven data: a learner's argmax (DAgger) can flip on reduction-order noise and send
    # an env elsewhere, which would make the data-parallel comparison below chaotic.
    "--config.dagger_prob=0.0",
]


@pytest.fixture(scope="module")
def env_vars(tmp_path_factory):
    env = dict(os.environ)
    env["JAX_PLATFORMS"] = "cpu"
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _cmd(workdir: Path, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "experiments.train",
        "--config",
        str(TINY),
        "--workdir",
        str(workdir),
        *ARGS,
        *extra,
    ]


def _run(workdir: Path, env, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        _cmd(workdir, *extra), cwd=ROOT, env=env, capture_output=True, text=True, timeout=900
    )


def _start(workdir: Path, env) -> subprocess.Popen:
    return subprocess.Popen(
        _cmd(workdir), cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def _wait_for_checkpoint(proc: subprocess.Popen, workdir: Path, step: int, timeout=600):
    done = workdir / "checkpoints" / str(step)
    t0 = time.time()
    while not done.is_dir() or not any(done.iterdir()):
        if proc.poll() is not None:
            raise AssertionError(f"run ended before checkpoint {step}: {proc.stderr.read()}")
        if time.time() - t0 > timeout:
            proc.kill()
            raise AssertionError(f"no checkpoint {step} after {timeout} s")
        time.sleep(0.05)


def _final_params(workdir: Path):
    from neonav_jax.train.checkpoint import Checkpointer

    ckpt = Checkpointer(workdir / "checkpoints")
    step = ckpt.latest_step()
    # Restore without a template: the raw saved arrays are what we compare.
    import orbax.checkpoint as ocp

    # Restore onto this process's first device, whatever devices wrote it (the data-parallel
    # run saves from 4 host devices).
    path = ckpt.directory / str(step) / "train_state"
    meta = ocp.StandardCheckpointer().metadata(path)
    meta = getattr(meta, "item_metadata", meta)
    device = jax.sharding.SingleDeviceSharding(jax.devices()[0])
    target = jax.tree_util.tree_map(
        lambda m: jax.ShapeDtypeStruct(m.shape, m.dtype, sharding=device), meta
    )
    tree = ocp.StandardCheckpointer().restore(path, target)
    return step, jax.tree_util.tree_leaves(tree["params"])


# The uninterrupted runs (the reference, the last resume) and the refusals run the command in
# this process (`experiments.train.main`, the subprocess's exit status and stderr): no
# interpreter, import and world to start again, and the subprocesses, which compile the same
# programs (tests/conftest.py), load them from the compilation cache.
def _main(workdir: Path, *extra: str) -> int:
    from experiments import train

    return train.main(_cmd(workdir, *extra)[3:])


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    workdir = tmp_path_factory.mktemp("reference")
    assert _main(workdir) == 0
    return workdir


def _wait_for_held_save(proc: subprocess.Popen, step: int, timeout=600) -> None:
    """Read the run's stderr until the test save delay holds checkpoint `step`."""
    t0 = time.time()
    want = f"test save delay: holding checkpoint {step}"
    for line in proc.stderr:
        if want in line:
            return
        if time.time() - t0 > timeout:
            break
    proc.kill()
    raise AssertionError(f"the save of checkpoint {step} was never held")


def test_kill_and_interrupt_then_resume_matches_uninterrupted(reference, tmp_path, env_vars):
    from neonav_jax.train.checkpoint import TEST_SAVE_DELAY

    workdir = tmp_path / "run"
    ckpts = workdir / "checkpoints"
    # 1) SIGKILL while checkpoint 10 is being written: its data are on disk in orbax's
    # temporary folder, held there (test hook) before the rename that commits it.
    proc = _start(workdir, dict(env_vars, **{TEST_SAVE_DELAY: "10:300"}))
    _wait_for_held_save(proc, 10)
    tmp = [p for p in ckpts.iterdir() if p.name.startswith("10.orbax-checkpoint-tmp")]
    assert len(tmp) == 1 and any(tmp[0].rglob("*")) and not (ckpts / "10").exists()
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    # 2) Resume: the incomplete checkpoint is named and ignored, the last complete one (5)
    # restored; then Ctrl-C: saves and exits cleanly.
    proc = _start(workdir, env_vars)
    _wait_for_checkpoint(proc, workdir, 15)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err[-3000:]
    assert f"ignoring incomplete checkpoint {tmp[0]}" in out, out[-2000:]
    assert f"resumed from {ckpts / '5'}" in out, out[-2000:]
    # 3) Resume to the end, in this process: the killed and interrupted runs' checkpoints are
    # all it reads.
    assert _main(workdir) == 0
    step_a, params_a = _final_params(reference)
    step_b, params_b = _final_params(workdir)
    assert step_a == step_b == 20
    assert len(params_a) == len(params_b) > 0
    for a, b in zip(params_a, params_b, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert (workdir / "metrics.jsonl").read_text() == (reference / "metrics.jsonl").read_text()
    assert (workdir / "learning_curves.png").stat().st_size > 0


def test_other_config_is_refused_unless_forced(reference, capsys):
    assert _main(reference, "--config.seed=1") == 2
    err = capsys.readouterr().err
    assert "another config" in err and "--force" in err


def test_corrupt_checkpoint_names_the_folder(reference, tmp_path, capsys):
    import shutil

    workdir = tmp_path / "copy"
    shutil.copytree(reference, workdir)
    latest = workdir / "checkpoints" / "20" / "train_state"
    for f in latest.rglob("*"):
        if f.is_file() and f.stat().st_size > 0:
            f.write_bytes(b"corrupt")
    assert _main(workdir) == 2
    err = capsys.readouterr().err
    assert "checkpoints/20" in err and "unreadable" in err, err[-2000:]


def test_non_finite_loss_stops_with_step_and_term(tmp_path, capsys):
    # Only the learning rate differs from the reference run (a hyperparameter held in the
    # optimizer state): the same compiled program. Adam moves every weight by ~1e30 at once.
    assert _main(tmp_path / "nan", "--config.optimizer.learning_rate=1e30") == 3
    err = capsys.readouterr().err
    assert "not finite" in err and "step" in err and "loss" in err, err[-2000:]


def test_data_parallel_on_four_host_devices_matches_one_device(reference, tmp_path, env_vars):
    """The same run with the envs split over 4 CPU devices (jax.sharding) ends where the
    one-device run ends, up to the order of floating-point reductions."""
    env = dict(
        env_vars,
        XLA_FLAGS=os.environ["XLA_FLAGS"] + " " + "--xla_force_host_platform_device_count=4",
    )
    workdir = tmp_path / "dp"
    proc = _run(workdir, env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    _, params_1 = _final_params(reference)
    _, params_4 = _final_params(workdir)
    # Adam moves a parameter by at most about lr per step, so reduction-order noise is bounded
    # by a fraction of steps * lr, while a wrong split of the data moves whole steps. Adam
    # also divides a near-zero gradient by its own noise, so a few weights of ~180k drift by
    # up to ~0.3 of the budget (seen: 20 above 0.2); the bulk is the test: 99.9 % of the
    # weights within 0.2 of the budget (seen: 0.13), none beyond half of it.
    from neonav_jax.config import apply_overrides, load_config

    cfg = apply_overrides(load_config(TINY), [a[len("--config.") :] for a in ARGS])
    budget = cfg.total_steps * cfg.optimizer.learning_rate
    diff = np.concatenate(
        [
            np.abs(np.asarray(a) - np.asarray(b)).ravel()
            for a, b in zip(params_1, params_4, strict=True)
        ]
    )
    assert np.quantile(diff, 0.999) < 0.2 * budget, (np.quantile(diff, 0.999), budget)
    assert diff.max() < 0.5 * budget, (diff.max(), budget)
    # Same episodes and labels: the per-chunk action accuracy agrees closely too.
    ref = [json.loads(x) for x in (reference / "metrics.jsonl").read_text().splitlines()]
    dp = [json.loads(x) for x in (workdir / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in ref] == [r["step"] for r in dp]
    for a, b in zip(ref, dp, strict=True):
        assert abs(a["train/loss"] - b["train/loss"]) < 1e-2 * max(1.0, abs(a["train/loss"]))
