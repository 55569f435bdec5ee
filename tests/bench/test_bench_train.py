"""The training-speed suite (experiments/bench/train.py) on the CPU at --quick sizes, its max-batch
search on a synthetic memory model, and the PyTorch peer (a real model: same parameter count
as the Flax NeoNav, and its loss falls when trained on a fixed batch)."""

from __future__ import annotations

import importlib.util
import json
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments import benchmark
from experiments.bench.train_parts.ceilings import SLAB_OPS
from experiments.bench.train_parts.common import (
    BACKBONE_VARIANT,
    QUICK_BACKBONE,
    QUICK_MODEL,
    random_batch,
)
from experiments.bench.train_parts.memory import search_max_batch

HAVE_TORCH = all(importlib.util.find_spec(m) for m in ("torch", "timm"))


def test_quick_run_writes_figures(tmp_path):
    argv = ["train", "--quick", "--out", str(tmp_path), "--parts", "step,e2e"]
    argv += ["--backbones", "resnet50", "--dtypes", "float32", "--e2e-configs", "neonav"]
    argv += ["--budget-s", "1000", "--repeats", "2"]
    assert benchmark.main(argv) == 0
    data = json.loads((tmp_path / "train-cpu.json").read_text())
    env, res = data["environment"], data["result"]
    assert data["suite"] == "train"
    assert env["device"] and env["platform"] == "cpu" and env["versions"]["jax"] == jax.__version__
    assert re.fullmatch(r"[0-9a-f]{40}", env["commit"])
    assert res["device"] == env["device"]

    ops = res["render_ops"]
    assert ops["ops_per_pair"] == sum(SLAB_OPS.values())
    s, k = ops["image_size"], ops["num_boxes"]
    assert ops["ops_per_image"] == s * s * k * ops["ops_per_pair"] + s * s * 9 + k * 12

    (row,) = res["step"]["rows"]
    j = row["jax"]
    assert j["samples_per_s"] > 0 and j["loss_finite"] and j["flops_per_sample"] > 0
    # the achieved rate counts the lowered program's FLOPs (a GPU's cuDNN calls are not in the
    # compiled program's count)
    assert j["flops_per_sample_lowered"] > 0
    assert j["achieved_flops_per_s"] == pytest.approx(
        j["flops_per_sample_lowered"] * j["samples_per_s"]
    )
    assert j["step_min_s"] <= j["step_median_s"]
    assert j["memory_analysis"]["total"] > 0
    if HAVE_TORCH:
        t = row["torch"]
        assert t["samples_per_s"] > 0 and t["loss_finite"]
        assert t["params"] == j["params"]  # the same model on both sides
        assert row["ratio_jax_over_torch"] > 0
        assert row["ratio_jax_over_torch"] == pytest.approx(j["samples_per_s"] / t["samples_per_s"])
    else:
        assert res["step"]["torch_skipped"] and row["ratio_jax_over_torch"] is None

    (e2e,) = res["e2e"]["rows"]
    assert e2e["config"] == "neonav" and e2e["num_envs"] == 4
    assert e2e["frames_per_s"] > 0 and e2e["env_only_frames_per_s"] > 0
    assert e2e["model_only_samples_per_s"] > 0
    assert 0 < e2e["env_fraction"] < 1
    assert e2e["env_fraction"] + e2e["model_fraction"] == pytest.approx(1.0)
    assert e2e["frames_per_s"] == pytest.approx(
        e2e["num_envs"] * e2e["steps_per_call"] / e2e["e2e"]["median_s"]
    )
    assert "| resnet50 | float32 |" in res["table"]


def _fake_device(threshold: int, fixed: float = 1e9, per: float = 1e6):
    calls = []

    def try_fn(b):
        calls.append(b)
        if b > threshold:
            return {"ok": False, "batch": b}
        return {"ok": True, "batch": b, "memory_analysis": {"total": fixed + per * b}}

    return try_fn, calls, fixed, per


@pytest.mark.parametrize("threshold", [300, 1024, 5000, 70000])
def test_max_batch_search_brackets_the_limit(threshold):
    try_fn, calls, fixed, per = _fake_device(threshold)
    start, limit = 256, 1 << 20
    largest = start * 2 ** int(np.floor(np.log2(threshold / start)))
    bytes_limit = fixed + per * threshold  # the prediction is exact for this memory model
    res = search_max_batch(
        try_fn,
        start,
        limit,
        lambda: False,
        bytes_limit=bytes_limit,
        start_total=fixed + per * start,
    )
    assert res["largest_ok"] == largest and res["smallest_failed"] == 2 * largest
    assert res["bracketed"] and res["stopped_by"] is None
    if threshold >= 2 * start:  # the first probe fits: the fit predicts from it
        assert res["predicted_from_memory_analysis"] == pytest.approx(threshold, rel=1e-6)
    else:
        assert res["predicted_from_memory_analysis"] is None
    assert len(calls) <= 3  # the prediction saves the doublings in between
    # Without a device limit: plain doubling, same answer.
    try_fn, calls, *_ = _fake_device(threshold)
    res2 = search_max_batch(try_fn, start, limit, lambda: False)
    assert (res2["largest_ok"], res2["smallest_failed"]) == (largest, 2 * largest)
    assert calls == [start * 2**i for i in range(1, len(calls) + 1)]


def test_max_batch_search_stops_at_limit_and_budget():
    try_fn, calls, *_ = _fake_device(10**9)
    res = search_max_batch(try_fn, 4, 16, lambda: False)
    assert res == {**res, "largest_ok": 16, "smallest_failed": None, "stopped_by": "limit"}
    res = search_max_batch(try_fn, 4, 1 << 20, lambda: True)
    assert res["largest_ok"] == 4 and res["tries"] == [] and res["stopped_by"] == "time budget"


@pytest.mark.skipif(not HAVE_TORCH, reason="torch / timm not installed")
@pytest.mark.parametrize("backbone", ["resnet50", "resnest50", "csp_resnest50"])
def test_torch_peer_has_the_flax_parameter_count(backbone):
    from experiments.bench import torch_neonav as tn
    from neonav_jax.models import build_variant, dummy_batch

    kw = QUICK_BACKBONE[backbone]
    model, _ = build_variant(BACKBONE_VARIANT[backbone], backbone_kwargs=kw, **QUICK_MODEL)
    b = dummy_batch(2, 32)
    shapes = jax.eval_shape(
        lambda k: model.init(
            {"params": k, "latent": k},
            b["obs"],
            b["goal"],
            b["prev_action"],
            b["action"],
            b["next_obs"],
        ),
        jax.random.key(0),
    )
    n_flax = sum(int(np.prod(x.shape)) for x in jax.tree.leaves(shapes["params"]))
    peer = tn.TorchNeoNav(tn.make_backbone(backbone, **kw), image_size=32, **QUICK_MODEL)
    assert tn.num_params(peer) == n_flax


@pytest.mark.skipif(not HAVE_TORCH, reason="torch / timm not installed")
@pytest.mark.parametrize("bf16", [False, True])
def test_torch_peer_loss_falls_on_a_fixed_batch(bf16):
    import torch

    from experiments.bench import torch_neonav as tn

    torch.manual_seed(0)
    kw = QUICK_BACKBONE["csp_resnest50"]
    model = tn.TorchNeoNav(tn.make_backbone("csp_resnest50", **kw), image_size=32, **QUICK_MODEL)
    model = model.to(memory_format=torch.channels_last).train()
    np_batch = random_batch(np.random.default_rng(0), 8, 32)
    batch = {k: torch.from_numpy(v) for k, v in np_batch.items()}

    def loss_now():
        torch.manual_seed(1)  # the same latent draw each time
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            total, terms = model(batch)
        return float(total), {k: float(v) for k, v in terms.items()}

    before, terms = loss_now()
    assert np.isfinite(before) and all(np.isfinite(v) for v in terms.values())
    step = tn.make_train_step(model, lr=1e-3, grad_clip=1.0, bf16=bf16)
    for _ in range(5):
        step(batch)
    after, _ = loss_now()
    assert after < before - 0.05, (before, after)


def test_random_batch_has_an_optimal_action_per_row():
    b = random_batch(np.random.default_rng(0), 16, 32)
    assert b["obs"].dtype == np.uint8 and b["obs"].shape == (16, 32, 32, 3)
    assert b["labels"].any(-1).all() and (b["prev_action"] >= -1).all()
    assert jnp.asarray(b["action"]).dtype == jnp.int32
