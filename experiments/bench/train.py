"""Training speed on one device: the NeoNav step against its PyTorch peer, end-to-end imitation
frames/s with the env / model split, peak memory and the largest batch that fits.

    python -m experiments.benchmark train [--quick] [--parts ceilings,flops,step,e2e,memory]
        [--backbones resnet50,resnest50,csp_resnest50] [--dtypes float32,bfloat16]
        [--batch 256] [--e2e-configs improved,neonav] [--e2e-num-envs 256,1024]
        [--maxbatch-configs resnet50:bfloat16,...] [--budget-s 480] [--no-torch]

Parts (docs/performance.md says more):

- ``ceilings``: the device's own rates, measured: a bf16 and a float32 matrix product, a
  device-to-device copy, and a fused chain of float32 min/max/mul (the slab test's kind of
  arithmetic), so each figure below can be stated as a fraction of what this card does.
- ``flops`` (not in the default parts): XLA cost-analysis FLOPs per sample of the training
  step from the lowered HLO, no compile (full-size figures on a CPU in seconds).
- ``step``: samples/s of one jitted training step (``trainer.build_learner``'s loss,
  ``imitation.make_train_step``: value_and_grad, the config's optax chain, state donated) per
  backbone x dtype at ``--batch``, and the same model in PyTorch (`torch_neonav`: timm backbone,
  same heads and loss, channels_last, bf16 autocast for bfloat16, Adam + the same clipping)
  timed in the same process; ``ratio_jax_over_torch`` per config. Also XLA's cost-analysis
  FLOPs per sample, the compiled program's memory analysis and the process's peak memory.
- ``e2e``: the real ``imitation.make_train_chunk`` (env stepping + rendering + update in one
  ``lax.scan``) for the named configs at each ``--e2e-num-envs``: frames/s, and in the same
  run the env alone (the same chunk with a null learner) and the model alone (the config's
  train step on a fixed batch), as fractions of their sum.
- ``memory``: per ``--maxbatch-configs`` entry, a doubling search for the largest batch whose
  step compiles and runs (OOM caught), seeded by a linear fit of the compiled memory analysis
  against the device's limit, bounded by ``--maxbatch-budget-s`` per config.

Every item checks ``--budget-s`` (seconds since the suite started) against the last duration
of its kind and is recorded as skipped instead of run when it would overrun; ``--parts`` and
the lists above split a run. ``--quick``: tiny models (width 8, one block per stage, 32x32),
a 4-scene world, batch 4 (CPU smoke test).
"""

from __future__ import annotations

import os

# JAX must not take 75% of the GPU before torch runs in the same process (read at backend
# start, so this only helps when the suite is the first to touch the device).
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import gc  # noqa: E402
import importlib  # noqa: E402
import time  # noqa: E402
from typing import Any  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from experiments.bench import common  # noqa: E402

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
#: Images `imitation.make_train_chunk` renders per env step: the step's observation and the
#: reset observation of the would-be new episode (vmapped reset, then select); goal views are
#: looked up in `NavEnv.goal_view_table`, rendered once per chunk build.
IMAGES_PER_CHUNK_STEP = 2
#: Operations per (ray, box) pair of `neonav_jax.env.render.cast_fused`, by kind.
SLAB_OPS = {
    "slab_mul": 6,  # t1, t2 = inv * lo, inv * hi per axis
    "slab_minmax": 6,  # near = min(t1, t2), far = max(t1, t2) per axis
    "combine_minmax": 4,  # t_near = max over axes, t_far = min over axes
    "hit_test": 3,  # max(t_near, 0), t_far >= it, & valid
    "select": 3,  # t_near >= 0, where(., t_near, t_far), where(hit, ., inf)
    "reduce": 4,  # min over boxes (1) and argmin (compare, select value, select index)
}
OOM_MARKERS = ("RESOURCE_EXHAUSTED", "Out of memory", "out of memory", "OOM")


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--parts", default="ceilings,step,e2e,memory")
    parser.add_argument("--backbones", default="resnet50,resnest50,csp_resnest50")
    parser.add_argument("--dtypes", default="float32,bfloat16")
    parser.add_argument("--batch", type=int, default=None, help="step batch (256; quick 4)")
    parser.add_argument("--steps-per-call", type=int, default=None, help="steps per timed call")
    parser.add_argument("--repeats", type=int, default=None, help="timed calls (5; quick 2)")
    parser.add_argument("--no-torch", action="store_true", help="skip the PyTorch peer")
    parser.add_argument("--torch-compile", action="store_true", help="torch.compile the peer")
    parser.add_argument(
        "--f32-matmul",
        default="tf32",
        choices=["tf32", "highest"],
        help="float32 convs/matmuls on both sides: TF32 tensor cores (both libraries' GPU "
        "default for convs) or full float32",
    )
    parser.add_argument("--e2e-configs", default="improved,neonav")
    parser.add_argument("--e2e-num-envs", default=None, help="comma-separated (256,1024)")
    parser.add_argument("--e2e-steps", type=int, default=None, help="scan steps per call (20)")
    parser.add_argument(
        "--maxbatch-configs",
        default=None,
        help="backbone:dtype,... (default: every step config)",
    )
    parser.add_argument("--maxbatch-budget-s", type=float, default=90.0)
    parser.add_argument("--maxbatch-limit", type=int, default=None, help="largest batch tried")
    parser.add_argument("--budget-s", type=float, default=480.0, help="whole-suite time budget")
    parser.add_argument("--seed", type=int, default=0)


# ----------------------------------------------------------------------------- helpers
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


def _skipped(kind: str, budget: Budget) -> dict[str, Any]:
    return {
        "skipped": f"time budget: {budget.elapsed():.0f} s used of {budget.seconds:.0f} s, "
        f"the last {kind} item took {budget.last.get(kind, 0.0):.0f} s"
    }


def _jit(quick: bool):
    """`jax.jit`, with LLVM -O0 on the CPU quick path (XLA's CPU compile dominates there)."""
    if quick and jax.default_backend() == "cpu":
        opts = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}
        return lambda f, **kw: jax.jit(f, compiler_options=opts, **kw)
    return jax.jit


def _flops(compiled) -> float | None:
    try:
        cost = compiled.cost_analysis()
    except Exception:  # noqa: BLE001 - not every backend implements it
        return None
    if isinstance(cost, list | tuple):
        cost = cost[0] if cost else None
    return float(cost["flops"]) if cost and "flops" in cost else None


def _memory_analysis(compiled) -> dict[str, int] | None:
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


def _device_memory() -> dict[str, int] | None:
    try:
        stats = jax.devices()[0].memory_stats()
    except Exception:  # noqa: BLE001
        return None
    if not stats:
        return None
    keys = ("peak_bytes_in_use", "bytes_in_use", "bytes_limit")
    return {k: int(stats[k]) for k in keys if k in stats}


def _free_device_memory() -> None:
    """Collect dropped arrays and hand torch's cached blocks back (JAX keeps its own pool)."""
    gc.collect()
    with contextlib.suppress(Exception):
        import torch

        if torch.cuda.is_available():
            torch.cuda.empty_cache()


def _is_oom(e: BaseException) -> bool:
    return any(m in str(e) for m in OOM_MARKERS)


def _precision(args):
    return jax.default_matmul_precision("tensorfloat32" if args.f32_matmul == "tf32" else "highest")


def _config(variant: str, precision: str, args, *, name: str | None = None):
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


def _n_params(tree) -> int:
    return sum(int(np.prod(x.shape)) for x in jax.tree.leaves(tree))


# ----------------------------------------------------------------------------- ceilings
def ceilings(args) -> dict[str, Any]:
    """Rates this device reaches on simple kernels (the denominators of the fractions)."""
    quick = args.quick
    n = 256 if quick else 8192
    elems = 1 << (16 if quick else 28)
    repeats = 2 if quick else 10
    key = jax.random.key(1)
    out: dict[str, Any] = {}
    for dt, prec in (("bfloat16", "default"), ("float32", "tensorfloat32"), ("float32", "highest")):
        a = jax.random.normal(key, (n, n), jnp.float32).astype(dt)
        b = jax.random.normal(jax.random.fold_in(key, 1), (n, n), jnp.float32).astype(dt)
        mm = jax.jit(lambda a, b, p=prec: jnp.matmul(a, b, precision=p))
        t = common.time_fn(
            lambda mm=mm, a=a, b=b: jax.block_until_ready(mm(a, b)), warmup=2, repeats=repeats
        )
        out[f"matmul_{dt}_{prec}_flops_per_s"] = 2 * n**3 / t["median_s"]
    x = jax.random.normal(key, (elems,), jnp.float32)
    copy = jax.jit(lambda x: x * 1.0 + 1.0)  # one read, one write, one fused loop
    t = common.time_fn(lambda: jax.block_until_ready(copy(x)), warmup=2, repeats=repeats)
    out["copy_bytes_per_s"] = 8 * elems / t["median_s"]
    iters = 128

    def chain(x):  # 4 ops per iteration: mul, min, max, add; one fused elementwise loop
        y = x
        for i in range(iters):
            y = jnp.maximum(jnp.minimum(y * 1.0001, 3.0 + i * 1e-3), -3.0) + 1e-4
        return y

    chain = jax.jit(chain)
    t = common.time_fn(lambda: jax.block_until_ready(chain(x)), warmup=2, repeats=repeats)
    out["f32_elementwise_ops_per_s"] = 4 * iters * elems / t["median_s"]
    out["sizes"] = {"matmul_n": n, "elements": elems, "chain_ops_per_element": 4 * iters}
    print(
        "[train] ceilings: "
        + ", ".join(f"{k} {v:.3g}" for k, v in out.items() if isinstance(v, float)),
        flush=True,
    )
    return out


def render_ops(image_size: int, num_boxes: int) -> dict[str, Any]:
    """Arithmetic of `cast_fused` per image: S*S rays x K boxes x `SLAB_OPS` per pair, plus
    the per-ray reciprocal (3 + 6 guard ops) and per-box slab bounds (12)."""
    per_pair = sum(SLAB_OPS.values())
    pairs = image_size * image_size * num_boxes
    return {
        "image_size": image_size,
        "num_boxes": num_boxes,
        "ops_per_pair": per_pair,
        "ops_per_pair_by_kind": dict(SLAB_OPS),
        "pairs_per_image": pairs,
        "ops_per_image": pairs * per_pair + image_size * image_size * 9 + num_boxes * 12,
    }


# ----------------------------------------------------------------------------- step (a)
_LEARNERS: dict[tuple, tuple] = {}
_STEPS: dict[tuple, Any] = {}


def _learner_key(cfg, args) -> tuple:
    parts = (cfg.model, cfg.loss, cfg.optimizer)
    return (*(repr(p.to_dict()) for p in parts), cfg.precision, cfg.env.image_size, args.quick)


def _learner_for(cfg, args) -> tuple:
    """``(key, model, loss_fn, act_fn, weights, init)`` of a config, shared by every part that
    trains the same model (so its step compiles once per batch size)."""
    from neonav_jax.train.trainer import build_learner, create_train_state

    key = _learner_key(cfg, args)
    if key not in _LEARNERS:
        model, loss_fn, act_fn, weights = build_learner(cfg)
        init = _jit(args.quick)(lambda k: create_train_state(model, cfg, k))
        _LEARNERS[key] = (key, model, loss_fn, act_fn, weights, init)
    return _LEARNERS[key]


def _learner(backbone: str, dtype: str, args) -> tuple:
    return _learner_for(_config(BACKBONE_VARIANT[backbone], dtype, args), args)


def _init_state(learner, args):
    """A fresh TrainState. Always under the same precision context: it is part of jit's cache
    key, and a retrace would build a new optimizer, whose pytree metadata the compiled step
    would then reject."""
    key = jax.random.key(args.seed, impl="rbg") if args.quick else jax.random.key(args.seed)
    with _precision(args):
        return learner[5](key)


def _compile_step(learner, state, batch, args, key):
    """The jitted, donating `make_train_step` of a learner for this batch's shapes, compiled
    (cached per learner and batch size): ``(compiled, compile_s, cached)``."""
    from neonav_jax.train.imitation import make_train_step

    ck = (learner[0], batch["obs"].shape)
    if ck in _STEPS:
        return _STEPS[ck], 0.0, True
    step = _jit(args.quick)(make_train_step(learner[2]), donate_argnums=(0,))
    t = time.perf_counter()
    with _precision(args):
        compiled = step.lower(state, batch, key, learner[4]).compile()
    _STEPS[ck] = compiled
    return compiled, time.perf_counter() - t, False


def jax_step(backbone: str, dtype: str, args, batch_np, iters: int, repeats: int) -> dict:
    learner = _learner(backbone, dtype, args)
    weights = learner[4]
    key = jax.random.key(args.seed)
    state = _init_state(learner, args)
    batch = jax.tree.map(jnp.asarray, batch_np)
    compiled, compile_s, _ = _compile_step(learner, state, batch, args, key)
    keys = list(jax.random.split(key, iters))
    holder = {"state": state}
    losses = []

    def run():
        s = holder["state"]
        for k in keys:
            s, metrics = compiled(s, batch, k, weights)
        holder["state"] = s
        losses.append(float(jax.block_until_ready(metrics["loss"])))

    t = common.time_fn(run, warmup=1, repeats=repeats)
    b = batch_np["obs"].shape[0]
    flops = _flops(compiled)
    row = {
        "samples_per_s": b * iters / t["median_s"],
        "step_median_s": t["median_s"] / iters,
        "step_min_s": t["min_s"] / iters,
        "compile_s": compile_s,
        "flops_per_sample": flops / b if flops else None,
        "params": _n_params(holder["state"].params),
        "loss_first": losses[0],
        "loss_last": losses[-1],
        "loss_finite": bool(np.all(np.isfinite(losses))),
        "memory_analysis": _memory_analysis(compiled),
        "device_memory_after": _device_memory(),
    }
    row["achieved_flops_per_s"] = row["flops_per_sample"] * row["samples_per_s"] if flops else None
    return row


def flops_part(args, backbones, dtypes) -> dict[str, Any]:
    """Cost-analysis FLOPs per sample of the training step from the lowered (unoptimised) HLO:
    no compile, no run, so it works for the full-size models on any machine."""
    size = 32 if args.quick else 64
    batch_np = random_batch(np.random.default_rng(args.seed), args.batch, size)
    batch = jax.tree.map(jnp.asarray, batch_np)
    rows = []
    for backbone in backbones:
        for dtype in dtypes:
            learner = _learner(backbone, dtype, args)
            state = jax.eval_shape(lambda lr=learner: _init_state(lr, args))
            from neonav_jax.train.imitation import make_train_step

            step = jax.jit(make_train_step(learner[2]), donate_argnums=(0,))
            with _precision(args):
                lowered = step.lower(state, batch, jax.random.key(0), learner[4])
            cost = lowered.cost_analysis()
            cost = cost[0] if isinstance(cost, list | tuple) else cost
            row = {
                "backbone": backbone,
                "dtype": dtype,
                "batch": args.batch,
                "image_size": size,
                "flops_per_sample_lowered": float(cost["flops"]) / args.batch,
                "params": _n_params(state.params),
            }
            rows.append(row)
            print(
                f"[train] flops {backbone:14s} {dtype:8s}: "
                f"{row['flops_per_sample_lowered'] / 1e9:.3f} GFLOP per sample (train step, "
                f"lowered HLO), {row['params']:,} params",
                flush=True,
            )
    return {"rows": rows}


def _torch_available() -> str | None:
    try:
        import timm  # noqa: F401
        import torch  # noqa: F401
    except Exception as e:  # noqa: BLE001 - any import failure means "no torch peer"
        return f"{type(e).__name__}: {e}"
    return None


def torch_step(backbone: str, dtype: str, args, batch_np, iters: int, repeats: int) -> dict:
    import torch

    from experiments.bench import torch_neonav as tn

    cfg = _config(BACKBONE_VARIANT[backbone], dtype, args)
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
        "samples_per_s": b * iters / t["median_s"],
        "step_median_s": t["median_s"] / iters,
        "step_min_s": t["min_s"] / iters,
        "first_step_s": first_s,
        "params": tn.num_params(model),
        "loss_first": losses[0],
        "loss_last": losses[-1],
        "loss_finite": bool(np.all(np.isfinite(losses))),
        "peak_bytes": int(torch.cuda.max_memory_allocated()) if device.type == "cuda" else None,
        "device": torch.cuda.get_device_name() if device.type == "cuda" else "cpu",
        "backbone": TORCH_BACKBONE[backbone],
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


def step_part(args, budget: Budget, backbones, dtypes) -> dict[str, Any]:
    batch = args.batch
    iters = args.steps_per_call or (2 if args.quick else 10)
    repeats = args.repeats or (2 if args.quick else 5)
    rng = np.random.default_rng(args.seed)
    size = 32 if args.quick else 64
    batch_np = random_batch(rng, batch, size)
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
                row["jax"] = _skipped("jax_step", budget)
            if why_no_torch:
                row["torch"] = {"skipped": why_no_torch}
            elif budget.allows("torch_step"):
                with budget.item("torch_step"):
                    row["torch"] = torch_step(backbone, dtype, args, batch_np, iters, repeats)
            else:
                row["torch"] = _skipped("torch_step", budget)
            j, t = row["jax"].get("samples_per_s"), row["torch"].get("samples_per_s")
            row["ratio_jax_over_torch"] = j / t if j and t else None
            out["rows"].append(row)
            _free_device_memory()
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


# ----------------------------------------------------------------------------- e2e (b)
def _world(cfg):
    from neonav_jax.env import EnvConfig, EnvParams, NavEnv
    from neonav_jax.train.trainer import build_bank

    env = NavEnv(build_bank(cfg.data, cfg.data.train_split), EnvConfig(**cfg.env.to_dict()))
    return env, EnvParams(**cfg.env_params.to_dict())


def _null_learner():
    """A learner with one scalar parameter whose loss reads every batch field: the chunk then
    costs what the env costs (its outputs stay live through the carry and this loss)."""
    import optax

    from neonav_jax.train.state import TrainState

    state = TrainState.create(
        apply_fn=None, params={"w": jnp.zeros((), jnp.float32)}, batch_stats={}, tx=optax.sgd(0.0)
    )

    def loss_fn(params, batch_stats, batch, key, weights):
        touch = sum(jnp.mean(v.astype(jnp.float32)) for v in jax.tree.leaves(batch))
        return params["w"] * touch, ({}, batch_stats)

    return state, loss_fn


def _time_chunk(chunk, carry, weights, steps, repeats, key):
    t = time.perf_counter()
    compiled = chunk.lower(carry, key, jnp.int32(0), weights).compile()
    compile_s = time.perf_counter() - t
    holder = {"carry": carry, "start": 0}

    def run():
        c, m = compiled(holder["carry"], key, jnp.int32(holder["start"]), weights)
        holder["carry"], holder["start"] = c, holder["start"] + steps
        jax.block_until_ready((c, m))

    timing = common.time_fn(run, warmup=1, repeats=repeats)
    return timing, compile_s, _memory_analysis(compiled)


def e2e_one(name: str, num_envs: int, args, world_cache: dict) -> dict[str, Any]:
    from neonav_jax.train import imitation

    mod = importlib.import_module(f"experiments.configs.{name}").get_config()
    cfg = _config(mod.model.variant, mod.precision, args, name=name)
    cfg.num_envs = num_envs
    steps = args.e2e_steps or (2 if args.quick else 20)
    repeats = args.repeats or (2 if args.quick else 3)
    wkey = repr(cfg.env.to_dict()) + repr(cfg.data.to_dict())
    if wkey not in world_cache:
        world_cache[wkey] = _world(cfg)
    env, env_params = world_cache[wkey]
    jit = _jit(args.quick)
    learner = _learner_for(cfg, args)
    _, model, loss_fn, act_fn, weights, _ = learner
    _, k_env, k_run = jax.random.split(jax.random.key(args.seed), 3)
    state = _init_state(learner, args)
    init_carry = jit(
        lambda s, k: imitation.init_carry(env, env_params, s, k, num_envs), static_argnums=()
    )
    row: dict[str, Any] = {
        "config": name,
        "variant": cfg.model.variant,
        "precision": cfg.precision,
        "num_envs": num_envs,
        "steps_per_call": steps,
        "image_size": cfg.env.image_size,
        "scenes": env.bank.num_scenes,
        "max_boxes": env.bank.max_boxes,
        "images_rendered_per_env_step": IMAGES_PER_CHUNK_STEP,
    }
    with _precision(args):
        # The real chunk.
        carry = init_carry(state, k_env)
        first_batch = {
            "obs": carry.obs["rgb"],
            "goal": carry.obs["goal_rgb"],
            "prev_action": carry.prev_action,
            "action": imitation.expert_action(k_run, carry.labels),
            "labels": carry.labels,
            "next_obs": carry.obs["rgb"],
        }
        first_batch = jax.tree.map(jnp.copy, first_batch)
        chunk = jit(
            imitation.make_train_chunk(env, env_params, loss_fn, act_fn, steps, cfg.dagger_prob),
            donate_argnums=(0,),
        )
        t, c_s, mem = _time_chunk(chunk, carry, weights, steps, repeats, k_run)
        row["e2e"] = {**t, "compile_s": c_s, "memory_analysis": mem}
        row["frames_per_s"] = num_envs * steps / t["median_s"]
        del carry, chunk
        # The env alone: the same chunk, a null learner.
        null_state, null_loss = _null_learner()
        carry = init_carry(null_state, k_env)
        chunk = jit(
            imitation.make_train_chunk(env, env_params, null_loss, None, steps, 0.0),
            donate_argnums=(0,),
        )
        t, c_s, _ = _time_chunk(chunk, carry, weights, steps, repeats, k_run)
        row["env_only"] = {**t, "compile_s": c_s}
        del carry, chunk
        # The same, rendering each new episode's goal view (goal_table=False: 3 images per
        # step), the peer of the goal-view lookup (docs/performance.md, optimisation 1).
        carry = init_carry(null_state, k_env)
        chunk = jit(
            imitation.make_train_chunk(env, env_params, null_loss, None, steps, goal_table=False),
            donate_argnums=(0,),
        )
        t, c_s, _ = _time_chunk(chunk, carry, weights, steps, repeats, k_run)
        row["env_only_rendered_goal_views"] = {**t, "compile_s": c_s}
        row["goal_table_speedup_env_only"] = t["median_s"] / row["env_only"]["median_s"]
        del carry, chunk
        # The model alone: the config's train step on a fixed batch, `steps` times per call.
        state = _init_state(learner, args)  # the chunk consumed the first one
        compiled, c_s, cached = _compile_step(learner, state, first_batch, args, k_run)
        keys = list(jax.random.split(k_run, steps))
        holder = {"state": state}

        def run():
            s = holder["state"]
            for k in keys:
                s, m = compiled(s, first_batch, k, weights)
            holder["state"] = s
            jax.block_until_ready(m["loss"])

        t = common.time_fn(run, warmup=1, repeats=repeats)
        row["model_only"] = {**t, "compile_s": c_s, "compile_shared_with_step_part": cached}
    env_s, model_s = row["env_only"]["median_s"], row["model_only"]["median_s"]
    row["env_only_frames_per_s"] = num_envs * steps / env_s
    row["model_only_samples_per_s"] = num_envs * steps / model_s
    row["env_fraction"] = env_s / (env_s + model_s)
    row["model_fraction"] = model_s / (env_s + model_s)
    row["e2e_over_sum"] = row["e2e"]["median_s"] / (env_s + model_s)
    ro = render_ops(cfg.env.image_size, env.bank.max_boxes)
    row["render_ops_per_env_step"] = ro["ops_per_image"] * IMAGES_PER_CHUNK_STEP
    row["env_only_render_ops_per_s"] = row["render_ops_per_env_step"] * row["env_only_frames_per_s"]
    gc.collect()
    return row


def e2e_part(args, budget: Budget) -> dict[str, Any]:
    configs = [c for c in args.e2e_configs.split(",") if c]
    sizes = [int(s) for s in (args.e2e_num_envs or ("4" if args.quick else "256,1024")).split(",")]
    rows, cache = [], {}
    for n in sizes:  # every config at the first size before any at the next
        for name in configs:
            if not budget.allows("e2e"):
                rows.append({"config": name, "num_envs": n, **_skipped("e2e", budget)})
                continue
            with budget.item("e2e"):
                row = e2e_one(name, n, args, cache)
            rows.append(row)
            print(
                f"[train] e2e {name:9s} envs {n:6d}: {row['frames_per_s']:,.0f} frames/s; "
                f"env alone {row['env_only_frames_per_s']:,.0f}/s, model alone "
                f"{row['model_only_samples_per_s']:,.0f}/s, env {row['env_fraction']:.0%} of "
                f"the sum; goal-view lookup {row['goal_table_speedup_env_only']:.2f}x the "
                f"rendered goal views (env alone)  ({budget.elapsed():.0f} s)",
                flush=True,
            )
    return {"rows": rows}


# ----------------------------------------------------------------------------- memory (c)
def _try_batch(b: int, args, learner) -> dict[str, Any]:
    """Compile and run one step at batch b: ``{"ok": bool, ...}``; an OOM is caught."""
    key = jax.random.key(args.seed)
    t = time.perf_counter()
    state = batch = compiled = None
    try:
        state = _init_state(learner, args)
        batch_np = random_batch(np.random.default_rng(b), b, 32 if args.quick else 64)
        batch = jax.tree.map(jnp.asarray, batch_np)
        compiled, _, _ = _compile_step(learner, state, batch, args, key)
        mem = _memory_analysis(compiled)
        state, metrics = compiled(state, batch, key, learner[4])
        jax.block_until_ready(metrics["loss"])
        res = {"ok": True, "memory_analysis": mem}
    except Exception as e:  # noqa: BLE001 - only OOMs are expected; others re-raised
        if not _is_oom(e):
            raise
        res = {"ok": False, "error": str(e).splitlines()[0][:300]}
    finally:
        _STEPS.pop((learner[0], (b, *batch_np_shape(args))), None)  # one-off programs
    del state, batch, compiled
    gc.collect()
    res["batch"], res["seconds"] = b, time.perf_counter() - t
    return res


def batch_np_shape(args) -> tuple[int, int, int]:
    s = 32 if args.quick else 64
    return (s, s, 3)


def search_max_batch(
    try_fn, start: int, limit: int, over, *, bytes_limit=None, start_total=None
) -> dict[str, Any]:
    """Largest batch in ``start * 2**k`` (<= ``limit``) for which ``try_fn(b)["ok"]``.

    ``start`` is known to fit. Doubles from it; after the first probe (``2 * start``), a line
    through the memory-analysis totals of ``start`` (``start_total``) and of that probe, against
    ``bytes_limit``, predicts the largest batch, and the next probe jumps to the largest
    doubling under the prediction. A failed probe halves back towards the largest success.
    Stops when a success and a failure at twice it bracket the answer, at ``limit``, or when
    ``over()``. Returns the largest success, the smallest failure and every probe.
    """
    ok, bad, predicted, tries = start, None, None, []
    b = 2 * start
    while b is not None and b <= limit and not over():
        r = try_fn(b)
        tries.append(r)
        if r["ok"]:
            ok = max(ok, b)
            total = (r.get("memory_analysis") or {}).get("total")
            if len(tries) == 1 and start_total and total and bytes_limit and total > start_total:
                per = (total - start_total) / (b - start)
                predicted = int(start + (bytes_limit - start_total) / per)
            nxt = 2 * b
            if len(tries) == 1 and predicted:
                while 2 * nxt <= min(predicted, limit):
                    nxt *= 2
            b = nxt if bad is None or nxt < bad else None
        else:
            bad = b if bad is None else min(bad, b)
            b = b // 2 if b // 2 > ok else None
    bracketed = bad is not None and bad <= 2 * ok
    if bracketed:
        stopped = None
    elif b is not None and b > limit:
        stopped = "limit"
    else:
        stopped = "time budget"
    return {
        "largest_ok": ok,
        "smallest_failed": bad,
        "bracketed": bracketed,
        "stopped_by": stopped,
        "predicted_from_memory_analysis": predicted,
        "tries": tries,
    }


def maxbatch_one(backbone: str, dtype: str, args, budget: Budget, known: dict | None) -> dict:
    """`search_max_batch` from the step batch, one compiled and run step per probe."""
    learner = _learner(backbone, dtype, args)
    limit = args.maxbatch_limit or (4 * args.batch if args.quick else 1 << 16)
    bytes_limit = (_device_memory() or {}).get("bytes_limit")
    t0 = time.perf_counter()

    def try_fn(b):
        with budget.item("maxbatch"):
            return _try_batch(b, args, learner)

    def over():
        return time.perf_counter() - t0 > args.maxbatch_budget_s or not budget.allows("maxbatch")

    res = search_max_batch(
        try_fn,
        args.batch,
        limit,
        over,
        bytes_limit=bytes_limit,
        start_total=((known or {}).get("memory_analysis") or {}).get("total"),
    )
    return {
        "backbone": backbone,
        "dtype": dtype,
        **res,
        "bytes_limit": bytes_limit,
        "seconds": time.perf_counter() - t0,
    }


def memory_part(args, budget: Budget, step_rows: list[dict], backbones, dtypes) -> dict:
    if args.maxbatch_configs:
        pairs = [tuple(s.split(":")) for s in args.maxbatch_configs.split(",") if s]
    else:
        pairs = [(b, d) for b in backbones for d in dtypes]
    _free_device_memory()
    known = {(r["backbone"], r["dtype"]): r["jax"] for r in step_rows}
    rows = []
    for backbone, dtype in pairs:
        if not budget.allows("maxbatch"):
            rows.append({"backbone": backbone, "dtype": dtype, **_skipped("maxbatch", budget)})
            continue
        row = maxbatch_one(backbone, dtype, args, budget, known.get((backbone, dtype)))
        rows.append(row)
        print(
            f"[train] max batch {backbone:14s} {dtype:8s}: fits {row['largest_ok']}, "
            f"fails {row['smallest_failed']}, predicted {row['predicted_from_memory_analysis']} "
            f"({row['seconds']:.0f} s; {budget.elapsed():.0f} s)",
            flush=True,
        )
    return {"rows": rows}


# ----------------------------------------------------------------------------- run
def _fractions(result: dict[str, Any]) -> None:
    """Each rate over the card's measured ceiling of the same kind (when both were measured):
    the step's achieved FLOP/s over the matrix-product rate of its dtype (TF32 for float32
    under ``--f32-matmul tf32``), the env's ray-box ops/s over the float32 elementwise rate."""
    ceil = result.get("ceilings") or {}
    tf32 = (result.get("step") or {}).get("f32_matmul", "tf32") == "tf32"
    peak = {
        "bfloat16": ceil.get("matmul_bfloat16_default_flops_per_s"),
        "float32": ceil.get(f"matmul_float32_{'tensorfloat32' if tf32 else 'highest'}_flops_per_s"),
    }
    for r in (result.get("step") or {}).get("rows", []):
        a, p = r["jax"].get("achieved_flops_per_s"), peak.get(r["dtype"])
        r["jax"]["fraction_of_matmul_ceiling"] = a / p if a and p else None
    vpeak = ceil.get("f32_elementwise_ops_per_s")
    for r in (result.get("e2e") or {}).get("rows", []):
        a = r.get("env_only_render_ops_per_s")
        r["env_only_fraction_of_elementwise_ceiling"] = a / vpeak if a and vpeak else None


def table(result: dict[str, Any]) -> str:
    lines = []
    step = result.get("step")
    if step:
        lines += [
            f"step, batch {step['batch']}, {step['image_size']}x{step['image_size']} "
            f"(samples/s; f32 = {step['f32_matmul']})",
            "| backbone | dtype | JAX | PyTorch | JAX/PyTorch | GFLOP/sample | peak MiB (XLA) |",
            "|---|---|---:|---:|---:|---:|---:|",
        ]
        for r in step["rows"]:
            j, t = r["jax"], r["torch"]
            mem = (j.get("memory_analysis") or {}).get("total")
            lines.append(
                f"| {r['backbone']} | {r['dtype']} | {_fmt(j.get('samples_per_s'))} | "
                f"{_fmt(t.get('samples_per_s'))} | {_fmt(r['ratio_jax_over_torch'], '.2f')} | "
                f"{_fmt((j.get('flops_per_sample') or 0) / 1e9 or None, '.2f')} | "
                f"{_fmt(mem / 2**20 if mem else None)} |"
            )
    e2e = result.get("e2e")
    if e2e:
        lines += [
            "",
            "end-to-end imitation (frames/s)",
            "| config | envs | e2e | env alone | model alone | env share |",
            "|---|---:|---:|---:|---:|---:|",
        ]
        for r in e2e["rows"]:
            lines.append(
                f"| {r['config']} | {r['num_envs']} | {_fmt(r.get('frames_per_s'))} | "
                f"{_fmt(r.get('env_only_frames_per_s'))} | "
                f"{_fmt(r.get('model_only_samples_per_s'))} | "
                f"{_fmt(100 * r['env_fraction'] if 'env_fraction' in r else None, '.0f')}% |"
            )
    mem = result.get("memory")
    if mem:
        lines += ["", "largest batch", "| backbone | dtype | fits | fails | predicted |"]
        lines.append("|---|---|---:|---:|---:|")
        for r in mem["rows"]:
            lines.append(
                f"| {r['backbone']} | {r['dtype']} | {r.get('largest_ok', '-')} | "
                f"{r.get('smallest_failed') or '-'} | "
                f"{r.get('predicted_from_memory_analysis') or '-'} |"
            )
    return "\n".join(lines)


def _fmt(v, spec: str = ",.0f") -> str:
    return "-" if v is None else format(v, spec)


def run(args: argparse.Namespace) -> dict[str, Any]:
    parts = {p for p in args.parts.split(",") if p}
    unknown = parts - {"ceilings", "flops", "step", "e2e", "memory"}
    if unknown:
        raise ValueError(f"--parts: unknown {sorted(unknown)}")
    backbones = [b for b in args.backbones.split(",") if b]
    dtypes = [d for d in args.dtypes.split(",") if d]
    for b in backbones:
        if b not in BACKBONE_VARIANT:
            raise ValueError(f"--backbones: unknown {b!r}; choose from {sorted(BACKBONE_VARIANT)}")
    for d in dtypes:
        if d not in ("float32", "bfloat16"):
            raise ValueError(f"--dtypes: unknown {d!r}")
    args.batch = args.batch or (4 if args.quick else 256)
    # Before the first item of a kind has run, assume it takes this long (full-size GPU guesses).
    guess = {} if args.quick else {"jax_step": 60.0, "torch_step": 20.0, "e2e": 120.0}
    budget = Budget(args.budget_s, guess | ({} if args.quick else {"maxbatch": 60.0}))
    _LEARNERS.clear()
    _STEPS.clear()
    result: dict[str, Any] = {
        "device": jax.devices()[0].device_kind,
        "platform": jax.default_backend(),
        "quick": args.quick,
        "xla_python_client_preallocate": os.environ.get("XLA_PYTHON_CLIENT_PREALLOCATE"),
        "xla_flags": os.environ.get("XLA_FLAGS"),
        "budget_s": args.budget_s,
    }
    size = 32 if args.quick else 64
    from neonav_jax.scenes.compile import compile_bank
    from neonav_jax.scenes.ithor import load_ithor

    result["render_ops"] = render_ops(size, compile_bank(load_ithor("train")).max_boxes)
    print(f"[train] renderer arithmetic: {result['render_ops']}", flush=True)
    if "ceilings" in parts:
        result["ceilings"] = ceilings(args)
    if "flops" in parts:
        result["flops"] = flops_part(args, backbones, dtypes)
    if "step" in parts:
        result["step"] = step_part(args, budget, backbones, dtypes)
    if "e2e" in parts:
        result["e2e"] = e2e_part(args, budget)
    if "memory" in parts:
        rows = result.get("step", {}).get("rows", [])
        result["memory"] = memory_part(args, budget, rows, backbones, dtypes)
    _LEARNERS.clear()
    _STEPS.clear()
    _fractions(result)
    result["elapsed_s"] = budget.elapsed()
    result["table"] = table(result)
    print(result["table"], flush=True)
    return result
