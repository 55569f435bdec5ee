"""Cost of the latent divergence: Sinkhorn (equation 11) against the closed-form KL (equation 4).

    python -m experiments.benchmark loss [--batch 256 --samples 16 --dim 400 --epsilons 1,10]

Both terms are timed as jitted value-and-gradient with respect to the four Gaussian parameter
arrays (q mean, q sigma, p mean, p sigma; ``[batch, dim]`` each), batch-mean reduced exactly as
`neonav_jax.losses.objective` does, on the same device in the same run; the figure of interest
is ``sinkhorn_s / kl_s``. Sinkhorn uses K reparameterised samples of q and of p per example,
epsilon absolute, ott-jax defaults otherwise (threshold 1e-3, at most 2000 iterations). Inputs:
means N(0, 1), sigmas U(0.5, 1.5) (a freshly initialised model's scale). Also reported: the
mean number of Sinkhorn iterations of the x-y problem, per epsilon.
"""

from __future__ import annotations

import argparse
from typing import Any

import jax
import jax.numpy as jnp
from ott.geometry import pointcloud
from ott.tools import sinkhorn_divergence as ott_sd

from experiments.bench import common
from neonav_jax import losses


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--batch", type=int, default=256, help="examples per batch")
    parser.add_argument("--samples", type=int, default=16, help="K samples of q and of p")
    parser.add_argument("--dim", type=int, default=400, help="latent dimension")
    parser.add_argument("--epsilons", default="1.0,10.0", help="comma-separated absolute eps")
    parser.add_argument("--repeats", type=int, default=5, help="timed calls per figure")
    parser.add_argument("--seed", type=int, default=0)


def _inputs(key: jax.Array, batch: int, dim: int) -> tuple[jax.Array, ...]:
    k = jax.random.split(key, 4)
    mq, mp = (jax.random.normal(kk, (batch, dim)) for kk in k[:2])
    sq, sp = (jax.random.uniform(kk, (batch, dim), minval=0.5, maxval=1.5) for kk in k[2:])
    return mq, sq, mp, sp


def _timed(fn, args, repeats: int) -> dict[str, float]:
    fn = jax.jit(jax.value_and_grad(fn, argnums=(0, 1, 2, 3)))
    compiled = fn.lower(*args).compile()
    timing = common.time_fn(lambda: jax.block_until_ready(compiled(*args)), repeats=repeats)
    value, grads = compiled(*args)
    finite = bool(jnp.isfinite(value)) and all(bool(jnp.all(jnp.isfinite(g))) for g in grads)
    return {**timing, "value": float(value), "finite": finite}


def _mean_iterations(key, args, eps: float, samples: int) -> float:
    mq, sq, mp, sp = args
    kq, kp = jax.random.split(key)
    xs = losses.sample_gaussian(kq, mq, sq, samples)
    ys = losses.sample_gaussian(kp, mp, sp, samples)

    def iters(x, y):
        _, out = ott_sd.sinkhorn_divergence(pointcloud.PointCloud, x, y, epsilon=eps)
        return out.n_iters[0]  # (xy, xx, yy)

    return float(jnp.mean(jax.jit(jax.vmap(iters))(xs, ys)))


def run(args: argparse.Namespace) -> dict[str, Any]:
    batch = 32 if args.quick else args.batch
    key_in, key_s = jax.random.split(jax.random.key(args.seed))
    inputs = _inputs(key_in, batch, args.dim)

    kl = _timed(lambda *a: jnp.mean(losses.gaussian_kl(*a)), inputs, args.repeats)
    result: dict[str, Any] = {
        "batch": batch,
        "samples": args.samples,
        "dim": args.dim,
        "kl": kl,
        "sinkhorn": {},
    }
    print(
        f"[loss] batch {batch}, K {args.samples}, dim {args.dim}: KL value+grad "
        f"{kl['median_s'] * 1e3:.3f} ms"
    )
    for eps in (float(e) for e in args.epsilons.split(",")):
        fn = lambda *a, eps=eps: jnp.mean(
            losses.latent_sinkhorn(key_s, *a, eps, num_samples=args.samples)
        )
        sk = _timed(fn, inputs, args.repeats)
        sk["mean_iterations_xy"] = _mean_iterations(key_s, inputs, eps, args.samples)
        sk["ratio_to_kl"] = sk["median_s"] / kl["median_s"]
        result["sinkhorn"][str(eps)] = sk
        print(
            f"[loss] Sinkhorn eps {eps:g}: value+grad {sk['median_s'] * 1e3:.3f} ms, "
            f"{sk['ratio_to_kl']:.1f}x KL, {sk['mean_iterations_xy']:.0f} iterations (x-y)"
        )
    return result
