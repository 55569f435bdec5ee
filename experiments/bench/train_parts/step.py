"""The `train` suite's ``step`` and ``flops`` parts: one jitted NeoNav training step against
the same model in PyTorch (`torch_neonav`), timed in the same process, and XLA's FLOPs per
sample of that step.

A helper of `experiments/bench/train.py`, not a suite.
"""

from __future__ import annotations

import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from experiments.bench import common
from experiments.bench.train_parts import common as tc

__all__ = ["jax_step", "flops_part", "torch_step", "step_part"]


def _rates(timing: dict, batch: int, iters: int) -> dict[str, float]:
    """Samples/s and seconds per step of a timing of ``iters`` steps per call."""
    return {
        "samples_per_s": batch * iters / timing["median_s"],
        "step_median_s": timing["median_s"] / iters,
        "step_min_s": timing["min_s"] / iters,
    }


def _losses(losses: list[float]) -> dict[str, Any]:
    return {
        "loss_first": losses[0],
        "loss_last": losses[-1],
        "loss_finite": bool(np.all(np.isfinite(losses))),
    }


# ----------------------------------------------------------------------------- JAX
def jax_step(backbone: str, dtype: str, args, batch_np, iters: int, repeats: int) -> dict:
    """Samples/s of the compiled, donating train step of one backbone x dtype on ``batch_np``,
    ``iters`` steps per timed call; with FLOPs, memory analysis and the losses seen."""
    learner = tc.backbone_learner(backbone, dtype, args)
    weights = learner[4]
    key = jax.random.key(args.seed)
    state = tc.init_state(learner, args)
    batch = jax.tree.map(jnp.asarray, batch_np)
    compiled, compile_s, _ = tc.compile_step(learner, state, batch, args, key)
    keys = list(jax.random.split(key, iters))
    t, losses, state = tc.time_steps(compiled, state, batch, keys, weights, repeats)
    b = batch_np["obs"].shape[0]
    flops = tc.flops_of(compiled)
    lowered = tc.lowered_flops(learner, batch_np["obs"].shape)
    row = {
        **_rates(t, b, iters),
        "compile_s": compile_s,
        "flops_per_sample": flops / b if flops else None,
        "flops_per_sample_lowered": lowered / b if lowered else None,
        "params": tc.n_params(state.params),
        **_losses(losses),
        "memory_analysis": tc.memory_analysis(compiled),
        "device_memory_after": tc.device_memory(),
    }
    # The rate of the model's arithmetic as written (the lowered count): the compiled count
    # leaves out what XLA hands to a library (cuDNN's convolutions on a GPU).
    per = row["flops_per_sample_lowered"] or row["flops_per_sample"]
    row["achieved_flops_per_s"] = per * row["samples_per_s"] if per else None
    return row


def flops_part(args, backbones, dtypes) -> dict[str, Any]:
    """Cost-analysis FLOPs per sample of the training step from the lowered (unoptimised) HLO:
    no compile, no run, so it works for the full-size models on any machine."""
    from neonav_jax.train.imitation import make_train_step

    size = tc.step_image_size(args)
    batch_np = tc.random_batch(np.random.default_rng(args.seed), args.batch, size)
    batch = jax.tree.map(jnp.asarray, batch_np)
    rows = []
    for backbone in backbones:
        for dtype in dtypes:
            learner = tc.backbone_learner(backbone, dtype, args)
            state = jax.eval_shape(lambda lr=learner: tc.init_state(lr, args))
            step = jax.jit(make_train_step(learner[2]), donate_argnums=(0,))
            with tc.matmul_precision(args):
                lowered = step.lower(state, batch, jax.random.key(0), learner[4])
            cost = lowered.cost_analysis()
            cost = cost[0] if isinstance(cost, list | tuple) else cost
            row = {
                "backbone": backbone,
                "dtype": dtype,
                "batch": args.batch,
                "image_size": size,
                "flops_per_sample_lowered": float(cost["flops"]) / args.batch,
                "params": tc.n_params(state.params),
            }
            rows.append(row)
            print(
                f"[train] flops {backbone:14s} {dtype:8s}: "
                f"{row['flops_per_sample_lowered'] / 1e9:.3f} GFLOP per sample (train step, "
                f"lowered HLO), {row['params']:,} params",
                flush=True,
            )
    return {"rows": rows}


# ----------------------------------------------------------------------------- PyTorch
def _torch_available() -> str | None:
    try:
        import timm  # noqa: F401
        import torch  # noqa: F401
    except Exception as e:  # noqa: BLE001 - any import failure means "no torch peer"
        return f"{type(e).__name__}: {e}"
    return None


def torch_step(backbone: str, dtype: str, args, batch_np, iters: int, repeats: int) -> dict:
    """The same measurement as `jax_step` for the PyTorch peer of the same config."""
    import torch

    from experiments.bench import torch_neonav as tn

    cfg = tc.config(tc.BACKBONE_VARIANT[backbone], dtype, args)
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    torch.manual_seed(args.seed)
    model = tn.TorchNeoNav(
        tn.make_backbone(backbone, **cfg.model.backbone_kwargs.to_dict()),
        image_size=cfg.env.image_size,
        **{k: v for k, v in cfg.model.kwargs.to_dict().items() if k != "generator"},
        weights=(cfg.loss.weights.alpha, cfg.loss.weights.beta, cfg.loss.weights.gamma),
    )
    model = model.to(device).to(memory_format=torch.channels_last).train()
    opt_cfg = cfg.optimizer
    step = tn.make_train_step(
        model,
        lr=opt_cfg.learning_rate,
        grad_clip=opt_cfg.grad_clip,
        bf16=dtype == "bfloat16",
        compile=args.torch_compile,
    )
    batch = {k: torch.from_numpy(np.asarray(v)).to(device) for k, v in batch_np.items()}
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    if device.type == "cuda":
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats()
    losses = []
    t0 = time.perf_counter()
    losses.append(float(step(batch)))  # first call: cudnn autotuning / torch.compile
    sync()
    first_s = time.perf_counter() - t0

    def run():
        for _ in range(iters):
            loss = step(batch)
        sync()
        losses.append(float(loss))

    t = common.time_fn(run, warmup=1, repeats=repeats)
    b = batch_np["obs"].shape[0]
    row = {
        **_rates(t, b, iters),
        "first_step_s": first_s,
        "params": tn.num_params(model),
        **_losses(losses),
        "peak_bytes": int(torch.cuda.max_memory_allocated()) if device.type == "cuda" else None,
        "device": torch.cuda.get_device_name() if device.type == "cuda" else "cpu",
        "backbone": tc.TORCH_BACKBONE[backbone],
        "optimizer": f"Adam(lr={opt_cfg.learning_rate}, fused={device.type == 'cuda'}) + "
        f"clip_grad_norm_({opt_cfg.grad_clip})",
    }
    return row


def _torch_setup(args) -> dict[str, Any]:
    import torch

    tf32 = args.f32_matmul == "tf32"
    torch.backends.cudnn.benchmark = True
    torch.backends.cudnn.allow_tf32 = tf32
    torch.backends.cuda.matmul.allow_tf32 = tf32
    torch.set_float32_matmul_precision("high" if tf32 else "highest")
    return {
        "torch": torch.__version__,
        "cuda": torch.version.cuda,
        "cudnn": torch.backends.cudnn.version() if torch.backends.cudnn.is_available() else None,
        "cudnn_benchmark": True,
        "allow_tf32": tf32,
        "compile": args.torch_compile,
    }


# ----------------------------------------------------------------------------- the part
def step_part(args, budget: tc.Budget, backbones, dtypes) -> dict[str, Any]:
    """`jax_step` and `torch_step` per backbone x dtype at ``--batch``, and their ratio."""
    batch = args.batch
    iters = args.steps_per_call or (2 if args.quick else 10)
    repeats = args.repeats or (2 if args.quick else 5)
    rng = np.random.default_rng(args.seed)
    size = tc.step_image_size(args)
    batch_np = tc.random_batch(rng, batch, size)
    why_no_torch = "--no-torch" if args.no_torch else _torch_available()
    out: dict[str, Any] = {
        "batch": batch,
        "image_size": size,
        "steps_per_call": iters,
        "repeats": repeats,
        "f32_matmul": args.f32_matmul,
        "torch": None if why_no_torch else _torch_setup(args),
        "torch_skipped": why_no_torch,
        "rows": [],
    }
    for backbone in backbones:
        for dtype in dtypes:
            row: dict[str, Any] = {"backbone": backbone, "dtype": dtype, "batch": batch}
            if budget.allows("jax_step"):
                with budget.item("jax_step"):
                    row["jax"] = jax_step(backbone, dtype, args, batch_np, iters, repeats)
            else:
                row["jax"] = tc.skipped("jax_step", budget)
            if why_no_torch:
                row["torch"] = {"skipped": why_no_torch}
            elif budget.allows("torch_step"):
                with budget.item("torch_step"):
                    row["torch"] = torch_step(backbone, dtype, args, batch_np, iters, repeats)
            else:
                row["torch"] = tc.skipped("torch_step", budget)
            j, t = row["jax"].get("samples_per_s"), row["torch"].get("samples_per_s")
            row["ratio_jax_over_torch"] = j / t if j and t else None
            out["rows"].append(row)
            tc.free_device_memory()
            print(f"[train] step {_row_line(row)}  ({budget.elapsed():.0f} s)", flush=True)
    return out


def _row_line(row) -> str:
    j, t, r = row["jax"], row["torch"], row["ratio_jax_over_torch"]
    js = "skipped"
    if "samples_per_s" in j:
        js = f"{j['samples_per_s']:,.0f}/s (compile {j['compile_s']:.0f} s)"
    ts = f"{t['samples_per_s']:,.0f}/s" if "samples_per_s" in t else "skipped"
    rs = f"{r:.2f}x" if r else "-"
    return f"{row['backbone']:14s} {row['dtype']:8s} jax {js}  torch {ts}  ratio {rs}"
