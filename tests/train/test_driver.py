"""The one driver (`neonav_jax.train.loop`): the imitation run and a baseline each write the
metrics of tests/data/golden (its README says which code wrote them; `python
tests/train/test_driver.py` rewrites them), and each resumes bit-exactly from a checkpoint
through the same loop. (The sweep: its runs equal the
imitation runs trained one by one, and it resumes bit-exactly: tests/train/test_sweep.py.)"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import jax
import numpy as np
import orbax.checkpoint as ocp
import pytest

from neonav_jax.config import apply_overrides, load_config, validate
from neonav_jax.options import decode
from neonav_jax.train.actor_critic import baselines, rl
from neonav_jax.train.imitation import trainer
from neonav_jax.train.loop import WorkdirError

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = ROOT / "tests" / "data" / "golden"
CONFIGS = ROOT / "experiments" / "configs"


def _records(path: Path) -> list[dict]:
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()]


def _close(a, b, rtol: float) -> bool:
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return math.isclose(a, b, rel_tol=rtol, abs_tol=1e-6)


# The gradient's norm amplifies another CPU's reduction order more than any other metric: on an
# AVX-512 host the imitation run's step-10 grad_norm was 1.6e-3 off the golden while its loss
# agreed to 1e-6 and its KL to 7e-5 (make test at 47a02bf, 2026-12-18). A behaviour change
# moves the loss too.
RTOL_OF = {"train/grad_norm": 1e-2}


def assert_matches_golden(path: Path, golden: Path, rtol: float = 1e-3) -> None:
    """Same records, same steps, same keys; values equal up to `rtol` (another CPU may round
    reductions differently; `RTOL_OF` names the metrics that get more)."""
    got, want = _records(path), _records(golden)
    assert [sorted(r) for r in got] == [sorted(r) for r in want]
    assert [r["step"] for r in got] == [r["step"] for r in want]
    for g, w in zip(got, want, strict=True):
        bad = {k: (g[k], w[k]) for k in w if not _close(g[k], w[k], RTOL_OF.get(k, rtol))}
        assert not bad, f"step {w['step']}: {bad}"


def _drop_last_checkpoint(src: Path, dst: Path, ckpt_dirs=("checkpoints",)) -> None:
    """A copy of a finished workdir as a run killed after its second-to-last checkpoint."""
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("eval", "*.png", "records.json"))
    for d in ckpt_dirs:
        steps = sorted(int(p.name) for p in (dst / d).iterdir() if p.name.isdigit())
        shutil.rmtree(dst / d / str(steps[-1]))


def _same_tree(a, b) -> bool:
    return all(jax.tree_util.tree_leaves(jax.tree_util.tree_map(np.array_equal, a, b)))


def _train_state(ckpt_dir: Path):
    """The latest checkpoint's ``train_state`` item as saved (no template)."""
    step = max(int(p.name) for p in ckpt_dir.iterdir() if p.name.isdigit())
    return ocp.StandardCheckpointer().restore(ckpt_dir / str(step) / "train_state")


def imitation_config():
    """The golden imitation run: tiny.py, 10 steps in chunks of 5, an evaluation at step 5,
    expert-driven data."""
    overrides = [
        "total_steps=10",
        "steps_per_chunk=5",
        "checkpoint_every=5",
        "eval_every=5",
        "dagger_prob=0.0",
        "eval.at_end=False",
    ]
    return validate(apply_overrides(load_config(CONFIGS / "tiny.py"), overrides))


def baseline_config():
    """The golden baseline run: LSTM-Nav on frozen features (`baselines/frozen_lstm_nav.py`,
    the CPU reproduction's path) at `baselines.common.TINY`, a random encoder. (On pixels, the
    same network is held to this one by tests/train/test_frozen_baselines.py, and our trainer
    learns over pixels in tests/test_gymnax_ppo.py.)"""
    from experiments.configs.baselines import common

    c = load_config(CONFIGS / "baselines" / "frozen_lstm_nav.py")
    return validate(apply_overrides(c, [*common.tiny(c), "features.encoder=random"]))


def test_imitation_matches_golden_and_resumes_exactly(tmp_path):
    c = imitation_config()
    a, b = tmp_path / "a", tmp_path / "b"
    trainer.train_and_evaluate(c, a)
    assert_matches_golden(a / "metrics.jsonl", GOLDEN / "imitation.metrics.jsonl")
    assert (a / "eval_curve.png").stat().st_size > 0  # held-out SR against frames
    _drop_last_checkpoint(a, b)
    trainer.train_and_evaluate(c, b)
    assert (a / "metrics.jsonl").read_text() == (b / "metrics.jsonl").read_text()
    assert _same_tree(_train_state(a / "checkpoints"), _train_state(b / "checkpoints"))


def test_baseline_matches_golden_and_resumes_exactly(tmp_path):
    c = baseline_config()
    a, b = tmp_path / "a", tmp_path / "b"
    result = baselines.train_and_evaluate_rl(c, a)
    assert result["frames"] == c.total_steps * c.num_envs * c.rl.rollout_length
    assert set(result["train"]) >= {"learner", "random_walk"}
    for f in (
        "learning_curves.png",
        "eval/tables.json",
        "eval/tables.md",
        "eval/train/tables.json",
    ):
        assert (a / f).exists(), f
    assert_matches_golden(a / "metrics.jsonl", GOLDEN / "lstm_nav.metrics.jsonl")
    _drop_last_checkpoint(a, b)
    baselines.train_and_evaluate_rl(c, b)
    assert (a / "metrics.jsonl").read_text() == (b / "metrics.jsonl").read_text()
    assert _same_tree(_train_state(a / "checkpoints"), _train_state(b / "checkpoints"))
    pa, _ = rl.restore_policy(decode(c), a)
    pb, step = rl.restore_policy(decode(c), b)
    assert step == c.total_steps and _same_tree(pa.variables, pb.variables)
    with pytest.raises(WorkdirError):  # another config in the same workdir is refused
        baselines.train_and_evaluate_rl(apply_overrides(c, ["seed=1"]), b)


if __name__ == "__main__":  # rewrite the golden files from this code (say why in its README)
    import os
    import sys
    import tempfile

    sys.path.insert(0, str(ROOT / "tests"))
    import conftest  # noqa: F401  (the tests' XLA flags and precision, before any compile)

    os.chdir(ROOT)
    with tempfile.TemporaryDirectory() as tmp:
        trainer.train_and_evaluate(imitation_config(), Path(tmp) / "imitation")
        baselines.train_and_evaluate_rl(baseline_config(), Path(tmp) / "lstm_nav")
        for name in ("imitation", "lstm_nav"):
            shutil.copy(Path(tmp) / name / "metrics.jsonl", GOLDEN / f"{name}.metrics.jsonl")
    print(f"wrote {GOLDEN}/{{imitation,lstm_nav}}.metrics.jsonl")
