"""The main job's training step on this device: what each change bought, and where time goes.

    python -m experiments.benchmark step [--config end_to_end] [--frozen-config default]
        [--steps 20] [--repeats 3] [--num-envs 64] [--frozen-num-envs 256] [--no-components]

``rows``: frames/s of the real training chunk (`imitation.make_chunk`: env stepping, rendering
or view lookup, DAgger forward and update) of one config, under settings that differ in one
knob at a time, all in this one process, so each ratio is against a row of the same run:

- ``reference``: the step as it was before the CPU work of e8040b8: one ``lax.scan`` per
  chunk, XLA's own grouped and transposed convolutions (`layers.reference_ops`), 16 envs,
  the earlier width-16 model (`PREVIOUS_MODEL`). ``speedup`` is against this row.
- ``default_reference``: today's default model and batch (`default.py`: width 8, 64 envs)
  as it trained before the view table of 6712256: a host loop over one jitted step, every
  observation ray cast (``view_table=False``). ``speedup_same_model`` is against this row.
- ``view_table``: the same, every observation looked up in the view table
  (`neonav_jax.tables.views`; built once before the timed calls, its size in ``view_table_mb``).
- ``view_table, num_envs=N``: plus the batch size N (``--num-envs``).
- ``<config>.py as it is``: the config's own settings.

``frozen_rows``: the frozen-feature path (`--frozen-config`, default.py: every view's feature
computed once, the heads trained on lookups), as it is, at other batch sizes and with other
heads, each with ``vs_end_to_end``: its frames/s over the end-to-end config's last row
(``<config>.py as it is``) of the same run. They are timed first, in a process that has
compiled nothing else (after the end-to-end rows they read 1.5x below the training run's own
chunks).

Every row carries its roofline (`roofline`): FLOPs and bytes accessed per frame from XLA's
cost analysis of the compiled step (divided by the frames it consumes), the achieved GFLOP/s
at the measured time, and ``roofline_fraction`` / ``matmul_fraction`` against the two ceilings
of this device measured in the same run (``ceilings``: float32 matmul rate, memory bandwidth).
``backbone`` places the backbone's forward+backward on the 2B images of a step the same way.

Each finished row is written at once (the JSON marked ``"partial": true`` until the suite
ends), so a run cut off by a time limit keeps the rows it finished.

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

from experiments.bench import common, roofline
from neonav_jax.options import decode


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--config", default="end_to_end", help="a module of experiments/configs (end to end)"
    )
    parser.add_argument(
        "--frozen-config", default="default", help="the frozen-feature config of `frozen` rows"
    )
    parser.add_argument("--frozen-num-envs", default="256", help="extra frozen batch sizes")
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


def _time_chunk(cfg, world, learner, steps: int, repeats: int, reference: bool, ceil) -> dict:
    from neonav_jax.models import layers
    from neonav_jax.train import build, imitation

    env, params = world
    model, loss_fn, act_fn, weights = learner
    cfg.steps_per_chunk = steps
    state = build.create_train_state(model, decode(cfg), jax.random.PRNGKey(0))
    carry = imitation.init_carry(env, params, state, jax.random.PRNGKey(1), cfg.num_envs)
    key = jax.random.PRNGKey(2)
    with layers.reference_ops(reference):
        chunk = imitation.make_chunk(decode(cfg), env, params, loss_fn, act_fn)
        # XLA's cost analysis of what one call compiles: the step (host loop) or the chunk
        one = getattr(chunk, "step_fn", None)
        start = jnp.asarray(0, jnp.int32)
        if one is not None:
            c = roofline.cost(one.lower(carry, start, key, weights).compile())
            per_frame = {k: v / cfg.num_envs for k, v in c.items()}
        else:  # XLA's cost analysis counts a while loop's body once: one step's cost
            c = roofline.cost(chunk.lower(carry, key, start, weights).compile())
            per_frame = {k: v / cfg.num_envs for k, v in c.items()}
        t0 = time.perf_counter()
        carry, m = chunk(carry, key, start, weights)
        jax.block_until_ready(m)
        first_s = time.perf_counter() - t0
        times = []
        for i in range(repeats):
            t0 = time.perf_counter()
            start = jnp.asarray(steps * (i + 1), jnp.int32)
            carry, m = chunk(carry, key, start, weights)
            jax.block_until_ready(m)
            times.append(time.perf_counter() - t0)
    med = float(np.median(times))
    frames = cfg.num_envs * steps
    return {
        "num_envs": cfg.num_envs,
        "chunk_loop": cfg.chunk_loop,
        "reference_ops": reference,
        "view_table": bool(cfg.get("view_table", False)),
        "steps": steps,
        "first_call_s": first_s,
        "median_chunk_s": med,
        "ms_per_step": 1e3 * med / steps,
        "frames_per_s": frames / med,
        "flops_per_frame": per_frame["flops"],
        "bytes_per_frame": per_frame["bytes"],
        **roofline.place(per_frame["flops"] * frames, per_frame["bytes"] * frames, med, ceil),
    }


#: The model of `default.py` before e8040b8 (the `reference` row and the rows that change one
#: knob at a time start from it): a width-16 CSP-ResNeSt.
PREVIOUS_MODEL = ("model.backbone_kwargs.width=16", "model.backbone_kwargs.stem_width=16")


def rows(args, cfg, world, ceil, saved=lambda done: None) -> list[dict[str, Any]]:
    from neonav_jax.config import apply_overrides
    from neonav_jax.tables.views import table_bytes
    from neonav_jax.train import build

    # --quick (tests): the tiny config throughout, no earlier model.
    previous = (
        cfg
        if args.quick
        else apply_overrides(cfg.copy_and_resolve_references(), list(PREVIOUS_MODEL))
    )
    sizes = [int(s) for s in args.num_envs.split(",") if s]
    n0 = cfg.num_envs if args.quick else 16
    n = cfg.num_envs
    # (name, config, chunk loop, reference ops, num_envs, view table)
    plan = [
        ("reference", previous, "scan", True, n0, False),
        ("default_reference", cfg, "host", False, n, False),
        ("view_table", cfg, "host", False, n, True),
    ]
    plan += [(f"view_table, num_envs={b}", cfg, "host", False, b, True) for b in sizes if b != n]
    plan += [
        (f"{args.config}.py as it is", cfg, cfg.chunk_loop, False, n, cfg.get("view_table", False))
    ]
    out, learners, timed = [], {}, {}
    for name, base, loop, ref, b, table in plan:
        c = base.copy_and_resolve_references()
        c.chunk_loop, c.num_envs, c.view_table = loop, b, table
        if id(base) not in learners:
            learners[id(base)] = build.build_learner(decode(c))
        same = (id(base), loop, ref, b, table)
        if same in timed:  # the config as it is may be an earlier row: its numbers, not a rerun
            out.append(dict(timed[same], name=name, same_as=timed[same]["name"]))
            print(f"[step] {name}: the same program as {timed[same]['name']!r}")
            saved(out)
            continue
        row = _time_chunk(c, world, learners[id(base)], args.steps, args.repeats, ref, ceil)
        row = {"name": name, "backbone_kwargs": c.model.backbone_kwargs.to_dict(), **row}
        timed[same] = row
        if table:
            row["view_table_mb"] = table_bytes(world[0]) / 2**20
        out.append(row)
        print(
            f"[step] {name}: {row['frames_per_s']:.0f} frames/s ({row['ms_per_step']:.1f} "
            f"ms/step), {row['achieved_gflops']:.1f} GFLOP/s, roofline "
            f"{row['roofline_fraction']:.2f}, matmul {row['matmul_fraction']:.3f}"
        )
        saved(out)
    for r in out:
        r["speedup"] = r["frames_per_s"] / out[0]["frames_per_s"]
        r["speedup_same_model"] = r["frames_per_s"] / out[1]["frames_per_s"]
    return out


def backbone_roofline(cfg, ceil) -> dict[str, Any]:
    """The backbone's forward+backward (train mode) on the 2B images of one step, placed
    under this device's roofline."""
    from neonav_jax.train import build

    model = build.build_learner(decode(cfg))[0]
    state = build.create_train_state(model, decode(cfg), jax.random.PRNGKey(0))
    b, s = cfg.num_envs, cfg.env.image_size
    images = jnp.asarray(np.random.default_rng(0).random((2 * b, s, s, 3)), jnp.float32)
    stats = state.batch_stats["backbone"]

    def loss(p, x):
        (f, _), _ = model.backbone.apply(
            {"params": p, "batch_stats": stats}, x, train=True, mutable=["batch_stats"]
        )
        return jnp.sum(f)

    fn = jax.jit(jax.grad(loss))
    p = state.params["backbone"]
    c = roofline.cost(fn.lower(p, images).compile())
    t = common.time_fn(lambda: jax.block_until_ready(fn(p, images)), warmup=1, repeats=5)
    return {
        "images": 2 * b,
        "ms": 1e3 * t["median_s"],
        "flops": c["flops"],
        "bytes": c["bytes"],
        **roofline.place(c["flops"], c["bytes"], t["median_s"], ceil),
    }


def components(cfg, world) -> dict[str, float]:
    """Milliseconds per call of each part of one training step, jitted alone."""
    from neonav_jax import losses
    from neonav_jax.models import dummy_batch
    from neonav_jax.models.neonav import Generator
    from neonav_jax.train import build, imitation

    env, params = world
    model, loss_fn, act_fn, weights = build.build_learner(decode(cfg))
    state = build.create_train_state(model, decode(cfg), jax.random.PRNGKey(0))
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


#: The frozen rows' variants beside the config as it is: one knob each (the heads only).
FROZEN_VARIANTS = (
    ("Sinkhorn (improved heads)", ("model.variant=improved",)),
    ("no generative part (ablation_a heads)", ("model.variant=ablation_a",)),
    # docs/learning.md F6: 1.6x the frames, 2.6 points less held-out SR
    (
        "hidden 128 heads",
        ("model.kwargs.hidden_dim=128", "model.kwargs.classifier_dims=(128, 64, 32)"),
    ),
)


def frozen_rows(args, ceil, saved=lambda done: None) -> list[dict[str, Any]]:
    """The frozen-feature path's training chunk (`features.frozen`: feature lookups, heads
    only): the config as it is, other batch sizes and head variants, each with its frames/s
    (`run` adds ``vs_end_to_end``, the ratio to the end-to-end row of the same run). The
    encoder is the config's file (default.py's shipped one), else a random one: its values do
    not change the step's cost, and a recipe would pretrain here."""
    import tempfile
    from pathlib import Path

    from neonav_jax.config import apply_overrides
    from neonav_jax.train import build
    from neonav_jax.train.imitation import trainer

    name = args.frozen_config
    cfg = _config(name, False)
    if args.quick:
        cfg = apply_overrides(
            _config("tiny", False),
            ["features.frozen=True", "model.kwargs.generator=feature", "steps_per_chunk=2"],
        )
    if cfg.features.encoder != "file":  # a shipped file is read; a recipe is not run here
        cfg = apply_overrides(cfg, ["features.encoder=random"])
    with tempfile.TemporaryDirectory() as tmp:
        train_env, _, params = trainer.feature_world(decode(cfg), Path(tmp))
    sizes = [int(b) for b in args.frozen_num_envs.split(",") if b and not args.quick]
    plan = [(f"frozen: {name}.py as it is", ())]
    plan += [(f"frozen: num_envs={b}", (f"num_envs={b}",)) for b in sizes if b != cfg.num_envs]
    plan += [(f"frozen: {n}", o) for n, o in FROZEN_VARIANTS] if not args.quick else []
    out = []
    for row_name, overrides in plan:
        c = apply_overrides(cfg, list(overrides))
        learner = build.build_learner(decode(c))
        row = _time_chunk(c, (train_env, params), learner, args.steps, args.repeats, False, ceil)
        row = {"name": row_name, "variant": c.model.variant, **row}
        row["feature_table_mb"] = train_env.table.nbytes / 2**20
        out.append(row)
        print(f"[step] {row_name}: {row['frames_per_s']:,.0f} frames/s")
        saved(out)
    return out


def run(args) -> dict[str, Any]:
    from neonav_jax.train import build

    cfg = _config(args.config, args.quick)
    if args.quick:
        args.steps, args.repeats, args.num_envs = 2, 1, ""  # no extra batch-size row
    env, _, params = build.build_world(decode(cfg))
    world = (env, params)
    ceil = roofline.ceilings(args.quick)
    print(
        f"[step] ceilings: matmul {ceil['matmul_gflops']:.1f} GFLOP/s, bandwidth "
        f"{ceil['bandwidth_gbs']:.1f} GB/s"
    )
    # The frozen rows first: timed after the end-to-end rows in the same process they read
    # 1.5x below make train's own chunks (9,613 against 14,692 frames/s at a22d996), and
    # 13,900 first, as in a fresh process. The ratio is filled in once both are measured.
    save = getattr(args, "save_partial", lambda result: None)
    frozen = frozen_rows(args, ceil, lambda done: save({"ceilings": ceil, "frozen_rows": done}))
    e2e = rows(
        args,
        cfg,
        world,
        ceil,
        lambda done: save({"ceilings": ceil, "frozen_rows": frozen, "rows": done}),
    )
    for row in frozen:
        row["vs_end_to_end"] = row["frames_per_s"] / e2e[-1]["frames_per_s"]
        print(f"[step] {row['name']}: x{row['vs_end_to_end']:.1f} the end-to-end row")
    result = {
        "config": args.config if not args.quick else "tiny",
        "ceilings": ceil,
        "rows": e2e,
        "frozen_rows": frozen,
        "backbone": backbone_roofline(cfg, ceil),
    }
    if not args.no_components:
        result["components_ms"] = components(cfg, world)
        result["components_num_envs"] = cfg.num_envs
    return result
