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
- ``step``: samples/s of one jitted training step (``build.build_learner``'s loss,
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

This module is the suite (its flags, the order of the parts, the fractions and the table);
each part is a module of `experiments.bench.train_parts`: `ceilings` (``ceilings``, the
renderer's arithmetic), `step` (``step``, ``flops``), `e2e` and `memory`, over `common` (the
configs, the time budget, one learner and compiled step per config).
"""

from __future__ import annotations

import os

# JAX must not take 75% of the GPU before torch runs in the same process (read at backend
# start, so this only helps when the suite is the first to touch the device).
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")

import argparse  # noqa: E402
from typing import Any  # noqa: E402

import jax  # noqa: E402

from experiments.bench.train_parts import common as tc  # noqa: E402
from experiments.bench.train_parts.ceilings import ceilings, render_ops  # noqa: E402
from experiments.bench.train_parts.common import BACKBONE_VARIANT, Budget  # noqa: E402
from experiments.bench.train_parts.e2e import e2e_part  # noqa: E402
from experiments.bench.train_parts.memory import memory_part  # noqa: E402
from experiments.bench.train_parts.step import flops_part, step_part  # noqa: E402

__all__ = ["add_args", "run", "table"]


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
    parser.add_argument(
        "--e2e-configs", default="improved,neonav", help="configs, each as name[:precision]"
    )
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
    """The Markdown tables printed at the end of a run: step, end-to-end, largest batch."""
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
            flops = j.get("flops_per_sample_lowered") or j.get("flops_per_sample")
            lines.append(
                f"| {r['backbone']} | {r['dtype']} | {_fmt(j.get('samples_per_s'))} | "
                f"{_fmt(t.get('samples_per_s'))} | {_fmt(r['ratio_jax_over_torch'], '.2f')} | "
                f"{_fmt(flops / 1e9 if flops else None, '.2f')} | "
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
    """The parts named by ``--parts``, in priority order within ``--budget-s``; the result
    carries the device, the renderer's arithmetic, each part's rows, fractions and the table."""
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
    tc.clear_caches()
    result: dict[str, Any] = {
        "device": jax.devices()[0].device_kind,
        "platform": jax.default_backend(),
        "quick": args.quick,
        "xla_python_client_preallocate": os.environ.get("XLA_PYTHON_CLIENT_PREALLOCATE"),
        "xla_flags": os.environ.get("XLA_FLAGS"),
        "budget_s": args.budget_s,
    }
    size = tc.step_image_size(args)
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
    tc.clear_caches()
    _fractions(result)
    result["elapsed_s"] = budget.elapsed()
    result["table"] = table(result)
    print(result["table"], flush=True)
    return result
