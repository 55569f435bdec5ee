"""The main job's training step on this device: what each change bought, and where time goes.

    python -m experiments.benchmark step [--config default] [--steps 20] [--repeats 3]
        [--num-envs 64] [--no-components]

``rows``: frames/s of the real training chunk (`trainer.make_chunk`: env stepping, rendering,
DAgger forward and update) of one config, under settings that differ in one knob at a time,
all in this one process, so each ``speedup`` is a ratio against the first row on the same
machine:

- ``reference``: the step as it was before the CPU work (issue 16): one ``lax.scan`` per
  chunk, XLA's own grouped and transposed convolutions (`layers.reference_ops`), 16 envs. It
  already renders one image per env step (the earlier code rendered two), so the ratios are
  conservative.
- ``host_loop``: the same, the chunk a Python loop over one jitted step.
- ``dense_convs``: plus the split-attention grouped conv as dense convs per group and the
  generator's transposed convs as sub-pixel convs (same numbers, tested).
- ``dense_convs, num_envs=N``: plus the batch size N.
- ``<config>.py as it is``: the config's own model and batch (`default.py`: a width-8
  backbone, 64 envs); the rows above keep the earlier width-16 model (`PREVIOUS_MODEL`).

``components`` (the config's model at the first batch size): milliseconds per jitted call of
the renderer, the backbone forward and forward+backward on the 2B images of a step, the
generator, the latent divergence, the DAgger forward, and the whole train step, each alone.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from experiments.bench import common


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default="default", help="a module of experiments/configs")
    parser.add_argument("--steps", type=int, default=20, help="env steps per timed chunk")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--num-envs", default="64", help="batch sizes of the extra rows")
    parser.add_argument("--no-components", action="store_true")


def _config(name: str, quick: bool):
    import importlib

    cfg = importlib.import_module(f"experiments.configs.{name}").get_config()
    if quick:
        from experiments.configs import tiny

        cfg = tiny.get_config()
    return cfg


def _time_chunk(cfg, world, learner, steps: int, repeats: int, reference: bool) -> dict:
    from neonav_jax.models import layers
    from neonav_jax.train import imitation, trainer

    env, params = world
    model, loss_fn, act_fn, weights = learner
    cfg.steps_per_chunk = steps
    state = trainer.create_train_state(model, cfg, jax.random.PRNGKey(0))
    carry = imitation.init_carry(env, params, state, jax.random.PRNGKey(1), cfg.num_envs)
    with layers.reference_ops(reference):
        chunk = trainer.make_chunk(cfg, env, params, loss_fn, act_fn)
        t0 = time.perf_counter()
        carry, m = chunk(carry, jax.random.PRNGKey(2), jnp.asarray(0, jnp.int32), weights)
        jax.block_until_ready(m)
        first_s = time.perf_counter() - t0
        times = []
        for i in range(repeats):
            t0 = time.perf_counter()
            start = jnp.asarray(steps * (i + 1), jnp.int32)
            carry, m = chunk(carry, jax.random.PRNGKey(2), start, weights)
            jax.block_until_ready(m)
            times.append(time.perf_counter() - t0)
    med = float(np.median(times))
    return {
        "num_envs": cfg.num_envs,
        "chunk_loop": cfg.chunk_loop,
        "reference_ops": reference,
        "steps": steps,
        "first_call_s": first_s,
        "median_chunk_s": med,
        "ms_per_step": 1e3 * med / steps,
        "frames_per_s": cfg.num_envs * steps / med,
    }


#: The model of `default.py` before issue 16 (the `reference` row and the rows that change one
#: knob at a time start from it): a width-16 CSP-ResNeSt.
PREVIOUS_MODEL = ("model.backbone_kwargs.width=16", "model.backbone_kwargs.stem_width=16")


def rows(args, cfg, world) -> list[dict[str, Any]]:
    from neonav_jax.train import trainer
    from neonav_jax.train.config import apply_overrides

    # --quick (tests): the tiny config throughout, no earlier model.
    previous = (
        cfg
        if args.quick
        else apply_overrides(cfg.copy_and_resolve_references(), list(PREVIOUS_MODEL))
    )
    sizes = [int(s) for s in args.num_envs.split(",") if s]
    # --quick: the tiny config's own batch, so the last row repeats the dense_convs program
    # (a compilation-cache hit) instead of compiling another.
    n0 = cfg.num_envs if args.quick else 16
    plan = [
        ("reference", previous, "scan", True, n0),
        ("host_loop", previous, "host", True, n0),
        ("dense_convs", previous, "host", False, n0),
    ]
    plan += [(f"dense_convs, num_envs={n}", previous, "host", False, n) for n in sizes if n != n0]
    plan += [(f"{args.config}.py as it is", cfg, cfg.chunk_loop, False, cfg.num_envs)]
    out, learners = [], {}
    for name, base, loop, ref, n in plan:
        c = base.copy_and_resolve_references()
        c.chunk_loop, c.num_envs = loop, n
        if id(base) not in learners:
            learners[id(base)] = trainer.build_learner(c)
        row = _time_chunk(c, world, learners[id(base)], args.steps, args.repeats, ref)
        row = {"name": name, "backbone_kwargs": c.model.backbone_kwargs.to_dict(), **row}
        out.append(row)
        print(
            f"[step] {name}: {row['frames_per_s']:.0f} frames/s ({row['ms_per_step']:.1f} ms/step)"
        )
    base_fps = out[0]["frames_per_s"]
    for r in out:
        r["speedup"] = r["frames_per_s"] / base_fps
    return out


def components(cfg, world) -> dict[str, float]:
    """Milliseconds per call of each part of one training step, jitted alone."""
    from neonav_jax import losses
    from neonav_jax.models import dummy_batch
    from neonav_jax.models.neonav import Generator
    from neonav_jax.train import imitation, trainer

    env, params = world
    model, loss_fn, act_fn, weights = trainer.build_learner(cfg)
    state = trainer.create_train_state(model, cfg, jax.random.PRNGKey(0))
    b, s = cfg.num_envs, cfg.env.image_size
    rng = np.random.default_rng(0)
    batch = dummy_batch(b, s)
    for k in ("obs", "goal", "next_obs"):
        batch[k] = jnp.asarray(rng.integers(0, 255, (b, s, s, 3)), jnp.uint8)
    batch["labels"] = jnp.asarray(rng.integers(0, 2, (b, 7)), bool)
    batch["next_valid"] = jnp.ones((b,), bool)
    key = jax.random.PRNGKey(1)

    def ms(fn, *a):
        fn = jax.jit(fn)
        t = common.time_fn(lambda: jax.block_until_ready(fn(*a)), warmup=1, repeats=5)
        return 1e3 * t["median_s"]

    _, env_state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(key, b), params)
    out = {"render_B_images": ms(jax.vmap(env.observe, in_axes=(0, None)), env_state, params)}
    images = jnp.concatenate([batch["obs"], batch["goal"]]).astype(jnp.float32) / 255.0
    bb_vars = {"params": state.params["backbone"], "batch_stats": state.batch_stats["backbone"]}

    def backbone_loss(p, x):
        v = {"params": p, "batch_stats": bb_vars["batch_stats"]}
        (f, _), _ = model.backbone.apply(v, x, train=True, mutable=["batch_stats"])
        return jnp.sum(f)

    out["backbone_fwd_2B"] = ms(backbone_loss, bb_vars["params"], images)
    out["backbone_fwd_bwd_2B"] = ms(jax.grad(backbone_loss), bb_vars["params"], images)
    if "gen" in state.params:
        z = jnp.zeros((b, model.latent_dim))
        gen = Generator(model.generator, model.hidden_dim, tuple(model.deconv_channels))

        def gen_loss(p, z):
            x_hat, _ = gen.apply({"params": p}, z, out_dim=1, image_size=s)
            return jnp.sum(x_hat)

        out["generator_fwd_bwd"] = ms(jax.grad(gen_loss), state.params["gen"], z)
        mean, sigma = jnp.zeros((b, model.latent_dim)), jnp.ones((b, model.latent_dim))
        kw = cfg.loss.kwargs.to_dict()

        def div(m1, m2):
            return jnp.sum(
                losses.latent_sinkhorn(
                    key, m1, sigma, m2, sigma, weights.epsilon, num_samples=kw["num_samples"]
                )
            )

        out["sinkhorn_fwd_bwd"] = ms(jax.grad(div, argnums=(0, 1)), mean, mean + 0.1)
    obs = {"rgb": batch["obs"], "goal_rgb": batch["goal"]}
    out["dagger_forward"] = ms(act_fn, state.params, state.batch_stats, obs, batch["prev_action"])
    step = imitation.make_train_step(loss_fn)
    out["train_step"] = ms(step, state, batch, key, weights)
    return out


def run(args) -> dict[str, Any]:
    from neonav_jax.train import trainer

    cfg = _config(args.config, args.quick)
    if args.quick:
        args.steps, args.repeats, args.num_envs = 2, 1, ""  # no extra batch-size row
    env, _, params = trainer.build_world(cfg)
    world = (env, params)
    result = {"config": args.config if not args.quick else "tiny", "rows": rows(args, cfg, world)}
    if not args.no_components:
        result["components_ms"] = components(cfg, world)
        result["components_num_envs"] = cfg.num_envs
    return result
