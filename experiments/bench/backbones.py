"""Backbone size and speed: parameters, FLOPs at 64x64 and forward / train-step throughput.

    python -m experiments.benchmark backbones [--quick] [--backbones resnet50,csp_resnest50]
        [--image-size 64] [--batch 64] [--dtypes float32,bfloat16] [--no-throughput]

Per backbone (a name from ``get_backbone``, ``+cbam`` for the CBAM variant):
- ``params``: parameters without a head (the NeoNav feature extractor) and ``params_head1000``
  with timm's 1000-class head (the figure to compare with timm's counts);
- ``flops``: XLA's cost analysis (``jit(...).lower(...).compile().cost_analysis()["flops"]``)
  of one eval-mode forward of one ``image_size`` image, no head; XLA counts a multiply-add as
  2 FLOPs. Compiled from shapes only, so nothing is initialised or run for it;
- throughput (unless ``--no-throughput``), per dtype: images/s of the jitted eval forward and of
  a jitted train step (forward + backward + SGD update, batch statistics updated) at ``batch``,
  and the train step's cost-analysis FLOPs per image.
``--quick`` measures throughput at batch 8 with 2 repeats (CPU smoke run).
"""

from __future__ import annotations

import argparse
import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

from experiments.bench import common
from neonav_jax.models.backbones import get_backbone

DEFAULT_BACKBONES = (
    "resnet50",
    "resnest50",
    "csp_resnest50",
    "resnet50+cbam",
    "resnest50+cbam",
    "csp_resnest50+cbam",
)
DTYPES = {"float32": jnp.float32, "bfloat16": jnp.bfloat16}


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--backbones", default=",".join(DEFAULT_BACKBONES))
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--batch", type=int, default=None, help="throughput batch (64; quick 8)")
    parser.add_argument("--dtypes", default="float32", help="comma-separated: float32,bfloat16")
    parser.add_argument("--no-throughput", action="store_true", help="params and FLOPs only")
    parser.add_argument("--repeats", type=int, default=None)


def _module(spec: str, **kwargs) -> Any:
    name, _, extra = spec.partition("+")
    if extra not in ("", "cbam"):
        raise ValueError(f"backbone spec {spec!r}: only '+cbam' may follow the name")
    return get_backbone(name, cbam=extra == "cbam", **kwargs)


def _abstract_variables(module, size: int) -> Any:
    x = jax.ShapeDtypeStruct((1, size, size, 3), jnp.float32)
    return jax.eval_shape(lambda x: module.init(jax.random.key(0), x, train=False), x)


def _n_params(tree) -> int:
    return sum(int(np.prod(x.shape)) for x in jax.tree.leaves(tree))


def _flops(compiled) -> float:
    cost = compiled.cost_analysis()
    if isinstance(cost, list | tuple):  # older jax: one dict per computation
        cost = cost[0]
    return float(cost["flops"])


def forward_flops(module, size: int, batch: int = 1) -> float:
    """Cost-analysis FLOPs of one eval-mode forward of ``batch`` images, from shapes alone."""
    variables = _abstract_variables(module, size)
    x = jax.ShapeDtypeStruct((batch, size, size, 3), jnp.float32)
    apply = jax.jit(functools.partial(module.apply, train=False))
    return _flops(apply.lower(variables, x).compile())


def _train_step(module):
    tx = optax.sgd(1e-3, momentum=0.9)

    def step(params, stats, opt, x):
        def loss_fn(params):
            (feats, _), upd = module.apply(
                {"params": params, "batch_stats": stats}, x, train=True, mutable=["batch_stats"]
            )
            return jnp.mean(feats**2), upd["batch_stats"]

        (loss, stats), grads = jax.value_and_grad(loss_fn, has_aux=True)(params)
        updates, opt = tx.update(grads, opt, params)
        return optax.apply_updates(params, updates), stats, opt, loss

    return tx, jax.jit(step, donate_argnums=(0, 1, 2))


def throughput(module, size: int, batch: int, repeats: int) -> dict[str, float]:
    """Images/s of the eval forward and of a train step (forward + backward + SGD update)."""
    x = jax.random.uniform(jax.random.key(1), (batch, size, size, 3))
    init = jax.jit(functools.partial(module.init, train=False))
    variables = init(jax.random.key(0, impl="rbg"), x[:1])
    apply = jax.jit(functools.partial(module.apply, train=False))
    fwd = common.time_fn(lambda: jax.block_until_ready(apply(variables, x)), repeats=repeats)

    tx, step = _train_step(module)
    params, stats = variables["params"], variables["batch_stats"]
    opt = tx.init(params)
    train_flops = _flops(step.lower(params, stats, opt, x).compile()) / batch
    state = [params, stats, opt]

    def one_step():
        *new, loss = step(*state, x)
        state[:] = new
        jax.block_until_ready(loss)

    trn = common.time_fn(one_step, repeats=repeats)
    return {
        "forward_images_per_s": batch / fwd["median_s"],
        "forward_median_s": fwd["median_s"],
        "train_step_images_per_s": batch / trn["median_s"],
        "train_step_median_s": trn["median_s"],
        "train_step_flops_per_image": train_flops,
    }


def table(rows: list[dict[str, Any]], size: int) -> str:
    """The markdown table of docs/backbones.md."""
    lines = [
        f"| backbone | params (no head) | params (1000-class head) | GFLOPs {size}x{size} |",
        "|---|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['backbone']} | {r['params']:,} | {r['params_head1000']:,} | "
            f"{r['flops'] / 1e9:.3f} |"
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> dict[str, Any]:
    specs = [s for s in args.backbones.split(",") if s]
    dtypes = [d for d in args.dtypes.split(",") if d]
    for d in dtypes:
        if d not in DTYPES:
            raise ValueError(f"--dtypes: unknown dtype {d!r}; choose from {sorted(DTYPES)}")
    batch = args.batch or (8 if args.quick else 64)
    repeats = args.repeats or (2 if args.quick else 5)
    size = args.image_size
    rows = []
    for spec in specs:
        module = _module(spec)
        row: dict[str, Any] = {
            "backbone": spec,
            "num_features": module.num_features,
            "params": _n_params(_abstract_variables(module, size)["params"]),
            "params_head1000": _n_params(
                _abstract_variables(_module(spec, num_classes=1000), size)["params"]
            ),
            "flops": forward_flops(module, size),
        }
        if not args.no_throughput:
            row["throughput"] = {
                d: throughput(_module(spec, dtype=DTYPES[d]), size, batch, repeats) for d in dtypes
            }
        rows.append(row)
        print(f"[backbones] {spec}: {row}", flush=True)
    text = table(rows, size)
    print(text)
    return {"image_size": size, "batch": batch, "flops_batch": 1, "rows": rows, "table": text}
