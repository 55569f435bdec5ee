"""What every part of the `train` suite shares: the configs it times, the time budget, what a
compiled program says about itself, and one learner and compiled step per config.

A helper of `experiments/bench/train.py`, not a suite (`experiments.benchmark` runs the
modules of `experiments.bench`, not its subpackages).
"""

from __future__ import annotations

import contextlib
import gc
import importlib
import time
from typing import Any

import jax
import numpy as np

from experiments.bench import common

__all__ = [
    "BACKBONE_VARIANT",
    "TORCH_BACKBONE",
    "QUICK_BACKBONE",
    "QUICK_MODEL",
    "Budget",
    "skipped",
    "jit_for",
    "flops_of",
    "memory_analysis",
    "device_memory",
    "free_device_memory",
    "matmul_precision",
    "config",
    "random_batch",
    "step_image_size",
    "n_params",
    "clear_caches",
    "learner_for",
    "backbone_learner",
    "init_state",
    "compile_step",
    "lowered_flops",
    "forget_step",
    "time_steps",
]

BACKBONE_VARIANT = {
    "resnet50": "neonav",
    "resnest50": "neonav_resnest",
    "csp_resnest50": "neonav_csp",
}
TORCH_BACKBONE = {
    "resnet50": "timm resnet50",
    "resnest50": "timm resnest50d",
    "csp_resnest50": "torch CSPResNeSt (timm ResNestBottleneck blocks; no timm model exists)",
}
QUICK_BACKBONE = {
    "resnet50": dict(width=8, stage_sizes=(1, 1, 1, 1), stem_width=64),  # timm's stem is 64
    "resnest50": dict(width=8, stage_sizes=(1, 1, 1, 1)),
    "csp_resnest50": dict(width=8, stage_sizes=(1, 1, 1, 1)),
}
QUICK_MODEL = dict(
    latent_dim=16, hidden_dim=32, classifier_dims=(32, 32, 16), deconv_channels=(32, 16, 16, 8, 8)
)


# ----------------------------------------------------------------------------- budget
class Budget:
    """Seconds since the suite started; an item is skipped when its kind's last duration
    would take the suite past the budget."""

    def __init__(self, seconds: float, first_guess: dict[str, float] | None = None):
        self.t0, self.seconds = time.perf_counter(), seconds
        self.last = dict(first_guess or {})  # a kind not yet seen is assumed to take this

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def allows(self, kind: str) -> bool:
        return self.elapsed() + self.last.get(kind, 0.0) <= self.seconds

    @contextlib.contextmanager
    def item(self, kind: str):
        t = time.perf_counter()
        yield
        self.last[kind] = max(self.last.get(kind, 0.0), time.perf_counter() - t)


def skipped(kind: str, budget: Budget) -> dict[str, Any]:
    """The record of an item the budget did not allow."""
    return {
        "skipped": f"time budget: {budget.elapsed():.0f} s used of {budget.seconds:.0f} s, "
        f"the last {kind} item took {budget.last.get(kind, 0.0):.0f} s"
    }


# ----------------------------------------------------------------------------- programs
def jit_for(quick: bool):
    """`jax.jit`, with LLVM -O0 on the CPU quick path (XLA's CPU compile dominates there)."""
    if quick and jax.default_backend() == "cpu":
        opts = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}
        return lambda f, **kw: jax.jit(f, compiler_options=opts, **kw)
    return jax.jit


def flops_of(compiled) -> float | None:
    """XLA's cost-analysis FLOPs of a compiled or lowered program; None where there are none."""
    try:
        cost = compiled.cost_analysis()
    except Exception:  # noqa: BLE001 - not every backend implements it
        return None
    if isinstance(cost, list | tuple):
        cost = cost[0] if cost else None
    return float(cost["flops"]) if cost and "flops" in cost else None


def memory_analysis(compiled) -> dict[str, int] | None:
    """The compiled program's buffer sizes in bytes, and their ``total`` (aliases counted once)."""
    try:
        m = compiled.memory_analysis()
    except Exception:  # noqa: BLE001
        return None
    if m is None:
        return None
    out = {
        k: int(getattr(m, f"{k}_size_in_bytes"))
        for k in ("argument", "output", "temp", "alias", "generated_code")
        if hasattr(m, f"{k}_size_in_bytes")
    }
    out["total"] = out["argument"] + out["output"] + out["temp"] - out.get("alias", 0)
    return out


def device_memory() -> dict[str, int] | None:
    """The first device's peak, current and limit bytes, where it reports them."""
    try:
        stats = jax.devices()[0].memory_stats()
    except Exception:  # noqa: BLE001
        return None
    if not stats:
        return None
    keys = ("peak_bytes_in_use", "bytes_in_use", "bytes_limit")
    return {k: int(stats[k]) for k in keys if k in stats}


def free_device_memory() -> None:
    """Collect dropped arrays and hand torch's cached blocks back (JAX keeps its own pool)."""
    gc.collect()
    with contextlib.suppress(Exception):
        import torch

        if torch.cuda.is_available():
            torch.cuda.empty_cache()


def matmul_precision(args):
    """The matmul-precision context of ``--f32-matmul``."""
    return jax.default_matmul_precision("tensorfloat32" if args.f32_matmul == "tf32" else "highest")


# ----------------------------------------------------------------------------- inputs
def config(variant: str, precision: str, args, *, name: str | None = None):
    """A full-size config (`experiments/configs/<name or base>`), or the tiny one with
    ``--quick``; the variant and precision set."""
    mod = importlib.import_module(f"experiments.configs.{name or 'base'}")
    c = mod.get_config()
    c.model.variant = variant
    c.precision = precision
    if args.quick:
        c.env.image_size = 32
        c.data.max_scenes_per_type = 2
        c.data.room_types = ("kitchen", "bathroom")
        c.model.backbone_kwargs = dict(QUICK_BACKBONE[_variant_backbone(variant)])
        c.model.kwargs = dict(generator="pixel", **QUICK_MODEL)
        c.loss.kwargs.num_samples = 4
    return c


def _variant_backbone(variant: str) -> str:
    from neonav_jax.models import VARIANTS

    return VARIANTS[variant].backbone


def random_batch(rng: np.random.Generator, batch: int, size: int) -> dict[str, np.ndarray]:
    """A training batch of the contract's shapes: random images and actions, >= 1 label."""
    img = lambda: rng.integers(0, 256, (batch, size, size, 3), dtype=np.uint8)
    labels = rng.random((batch, 7)) < 0.3
    labels[np.arange(batch), rng.integers(0, 7, batch)] = True
    return dict(
        obs=img(),
        goal=img(),
        next_obs=img(),
        prev_action=rng.integers(-1, 7, batch).astype(np.int32),
        action=rng.integers(0, 7, batch).astype(np.int32),
        labels=labels,
    )


def step_image_size(args) -> int:
    """The side of the step parts' images: 32 with ``--quick``, else 64."""
    return 32 if args.quick else 64


def n_params(tree) -> int:
    return sum(int(np.prod(x.shape)) for x in jax.tree.leaves(tree))


# ----------------------------------------------------------------------------- learners
_LEARNERS: dict[tuple, tuple] = {}
_STEPS: dict[tuple, Any] = {}
_LOWERED_FLOPS: dict[tuple, float | None] = {}


def clear_caches() -> None:
    """Forget every learner and compiled step (at the start and end of a suite run)."""
    _LEARNERS.clear()
    _STEPS.clear()
    _LOWERED_FLOPS.clear()


def _learner_key(cfg, args) -> tuple:
    parts = (cfg.model, cfg.loss, cfg.optimizer)
    return (*(repr(p.to_dict()) for p in parts), cfg.precision, cfg.env.image_size, args.quick)


def learner_for(cfg, args) -> tuple:
    """``(key, model, loss_fn, act_fn, weights, init)`` of a config, shared by every part that
    trains the same model (so its step compiles once per batch size)."""
    from neonav_jax.options import decode
    from neonav_jax.train.build import build_learner, create_train_state

    key = _learner_key(cfg, args)
    if key not in _LEARNERS:
        opts = decode(cfg)
        model, loss_fn, act_fn, weights = build_learner(opts)
        init = jit_for(args.quick)(lambda k: create_train_state(model, opts, k))
        _LEARNERS[key] = (key, model, loss_fn, act_fn, weights, init)
    return _LEARNERS[key]


def backbone_learner(backbone: str, dtype: str, args) -> tuple:
    """`learner_for` the base config with this backbone's variant and this precision."""
    return learner_for(config(BACKBONE_VARIANT[backbone], dtype, args), args)


def init_state(learner, args):
    """A fresh TrainState. Always under the same precision context: it is part of jit's cache
    key, and a retrace would build a new optimizer, whose pytree metadata the compiled step
    would then reject."""
    key = jax.random.key(args.seed, impl="rbg") if args.quick else jax.random.key(args.seed)
    with matmul_precision(args):
        return learner[5](key)


def compile_step(learner, state, batch, args, key):
    """The jitted, donating `make_train_step` of a learner for this batch's shapes, compiled
    (cached per learner and batch size): ``(compiled, compile_s, cached)``. XLA's FLOPs of the
    lowered program are kept beside it (`lowered_flops`)."""
    from neonav_jax.train.imitation import make_train_step

    ck = (learner[0], batch["obs"].shape)
    if ck in _STEPS:
        return _STEPS[ck], 0.0, True
    step = jit_for(args.quick)(make_train_step(learner[2]), donate_argnums=(0,))
    t = time.perf_counter()
    with matmul_precision(args):
        lowered = step.lower(state, batch, key, learner[4])
        compiled = lowered.compile()
    _STEPS[ck] = compiled
    _LOWERED_FLOPS[ck] = flops_of(lowered)
    return compiled, time.perf_counter() - t, False


def lowered_flops(learner, obs_shape: tuple) -> float | None:
    """XLA's FLOPs of the lowered (unoptimised) step that `compile_step` compiled: the model's
    arithmetic as written. On a GPU the compiled program's count leaves out the convolutions
    that run as cuDNN calls (resnet50's step: 0.18 against 3.89 GFLOP a sample on an H100)."""
    return _LOWERED_FLOPS.get((learner[0], obs_shape))


def forget_step(learner, obs_shape: tuple) -> None:
    """Drop the compiled step of a learner at these observation shapes (one-off programs)."""
    _STEPS.pop((learner[0], obs_shape), None)
    _LOWERED_FLOPS.pop((learner[0], obs_shape), None)


def time_steps(compiled, state, batch, keys, weights, repeats: int):
    """`common.time_fn` of one call = ``len(keys)`` compiled steps on a fixed batch, the state
    carried across calls: ``(timing, losses, state)``, the loss read after every call."""
    holder = {"state": state}
    losses = []

    def run():
        s = holder["state"]
        for k in keys:
            s, metrics = compiled(s, batch, k, weights)
        holder["state"] = s
        losses.append(float(jax.block_until_ready(metrics["loss"])))

    timing = common.time_fn(run, warmup=1, repeats=repeats)
    return timing, losses, holder["state"]
