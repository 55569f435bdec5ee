"""The frozen encoder of the feature-table path: made once on this world, then only looked up.

No ImageNet weights can be fetched, so the encoder that turns views into features is made
here, by one of three recipes (``config.features.encoder``):

- ``"random"``: the backbone at its initialisation (a random-features baseline);
- ``"imitation"``: a short end-to-end imitation phase of the same variant (the backbone
  trained with the heads on pixels, `train/imitation/encoder_phase.py`, handed to
  `make_encoder` by the imitation trainer), then frozen;
- ``"dense"``: the backbone pretrained on the training rooms' views to predict what the
  renderer gives for free, a coarse depth map and the semantic category of each cell of a
  ``G x G`` grid over the view, from its global feature (a dense task, as ImageNet
  classification was for ResNet-50; the features must then encode the room's layout).
  ``features.pretrain_views = 0`` trains on every view of the rooms instead of a sample, and
  ``features.pretrain_procedural_per_type = N`` adds N procedural rooms of each type to the
  encoder's rooms only (the heads still train on ``data.train_split``);
- ``"file"``: a shipped encoder (``features.encoder_file``, made once by
  ``python -m experiments.make_encoder``, e.g. on a GPU), read as a timm weight would be;
  the file names its architecture and the config must ask for the same one.

Every recipe keeps the variant's backbone (ResNet-50, ResNeSt-50, CSP-ResNeSt-50 at the
config's width), so the ablations of Figure 8 still compare backbones. The encoder is saved
to ``<workdir>/encoder.msgpack`` once made; a resumed run or `experiments.evaluate` loads it
(a corrupt or foreign file is an `EncoderError` naming it and what to do). A dense encoder is
also kept in the render cache (`render_cache`), keyed by everything its training reads, so
that the next run of the same recipe (a baseline after `make train`, another seed of the
heads) loads it instead of pretraining again.
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import shutil
import time
from pathlib import Path
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from tqdm.auto import tqdm

from neonav_jax.env import NavEnv, render_cache
from neonav_jax.models.neonav import IMAGENET_MEAN, IMAGENET_STD, normalize_images
from neonav_jax.options import Features, expect
from neonav_jax.scenes.categories import CATEGORIES
from neonav_jax.tables import encoder_file, world

# The file's API is re-exported (callers write `encoder.load_encoder`): its __all__ is ours.
from neonav_jax.tables.encoder_file import *  # noqa: F403
from neonav_jax.tables.encoder_file import (  # what the recipes below use
    ENCODER_FILE,
    Encoder,
    EncoderError,
    _init,
    architecture_of,
    backbone_of,
    check_architecture,
    dense_poses,
    load_encoder,
    project_dim,
    read_shipped,
    save_encoder,
)

__all__ = [
    "RECIPES",
    "dense_targets",
    "encoder_seed",
    "make_encoder",
    "pretrain_dense",
    "pretrain_env",
    *encoder_file.__all__,
]

RECIPES = ("random", "imitation", "dense", "file")


# ----------------------------------------------------------------------------- recipes
def make_encoder(
    opts, workdir: Path | None, train_env=None, env_params=None, *, imitation_phase=None
) -> Encoder:
    """The run's frozen encoder: loaded from ``<workdir>/encoder.msgpack`` when a previous
    run of this workdir made it, else made by ``config.features.encoder`` and saved there.

    The "imitation" recipe trains the imitation learner, a layer above this one: the trainer
    hands its phase in as ``imitation_phase(config, module, phase_dir) -> Encoder``
    (`train.imitation.encoder_phase.train_phase`)."""
    opts = expect(opts, "make_encoder")
    module = backbone_of(opts)
    size = opts.env.image_size
    path = Path(workdir) / ENCODER_FILE if workdir is not None else None
    if path is not None and path.exists():
        enc, meta = load_encoder(path, module, size, project_dim(opts))
        if "architecture" in meta:  # older workdirs' files name none; their shapes checked
            check_architecture(path, meta, opts)
        print(f"encoder: {meta['recipe']} (loaded from {path})", flush=True)
        return enc
    recipe = opts.features.encoder
    if recipe not in RECIPES:
        raise ValueError(f"features.encoder must be one of {RECIPES}, got {recipe!r}")
    if recipe == "file":
        enc, meta = read_shipped(opts)
        if path is not None:
            shutil.copyfile(opts.features.encoder_file, path)
        return enc
    if project_dim(opts):
        raise EncoderError(
            f"features.project_dim={project_dim(opts)} belongs to a shipped file: make one "
            "with `python -m experiments.make_encoder` and read it with features.encoder=file"
        )
    key = jax.random.fold_in(jax.random.PRNGKey(encoder_seed(opts)), 0xE0C)
    t0 = time.perf_counter()
    cached = None
    if recipe == "random":
        enc = Encoder(module, _init(module, key, size))
    elif recipe == "imitation":
        if imitation_phase is None:
            raise EncoderError(
                "features.encoder=imitation trains an imitation phase: run it with "
                "`python -m experiments.train` (the imitation trainer hands the phase in)"
            )
        enc = imitation_phase(opts, module, Path(workdir) / "encoder_phase")
    else:
        if train_env is None or opts.features.pretrain_procedural_per_type:
            train_env = pretrain_env(opts)
        params = env_params or opts.env_params
        cached = dense_cache_path(opts, train_env, params)
        if cached is not None and cached.exists():
            try:
                enc, meta = load_encoder(cached, module, size)  # made without a projection
            except EncoderError as e:  # a torn or stale cache entry: pretrain again
                print(f"encoder cache: {e}; pretraining again", flush=True)
            else:
                print(f"encoder: dense (from the render cache, {cached.name})", flush=True)
                if path is not None:
                    shutil.copyfile(cached, path)
                return enc
        enc = pretrain_dense(opts, module, train_env, params, key)
    meta = encoder_meta(opts, time.perf_counter() - t0)
    if recipe == "dense" and cached is not None:
        try:
            save_encoder(cached, enc, meta)
        except OSError as e:  # a full or read-only disk costs a pretraining, nothing else
            print(f"encoder cache: could not write {cached} ({e})", flush=True)
    if path is not None:
        save_encoder(path, enc, meta)
    return enc


def encoder_meta(opts, seconds: float) -> dict:
    """What an encoder file records beside its weights: the recipe and its settings, the
    rooms it saw, the architecture (`architecture_of`) and the time it took."""
    f = opts.features
    return {
        "recipe": f.encoder,
        "settings": recipe_settings(f),
        "rooms": opts.data.train_split,
        "seed": encoder_seed(opts),
        "architecture": architecture_of(opts),
        "seconds": round(seconds, 1),
    }


def recipe_settings(f: Features) -> dict:
    """The dense and imitation recipes' settings: the ``pretrain_*`` fields and the grid."""
    keep = lambda k: k.startswith("pretrain_") or k == "dense_grid"  # noqa: E731
    return {k: v for k, v in sorted(dataclasses.asdict(f).items()) if keep(k)}


def pretrain_env(opts):
    """The dense recipe's rooms: ``data.train_split`` plus, when
    ``features.pretrain_procedural_per_type`` is N > 0, N procedural rooms of each type (for
    the encoder alone: `world.build_env` of the heads never sees them). Views of procedural
    rooms are ray cast as drawn, not tabled."""
    n = int(opts.features.pretrain_procedural_per_type)
    if not n:
        return world.build_env(opts, opts.data.train_split)
    data = dataclasses.replace(opts.data, procedural_per_type=opts.data.procedural_per_type + n)
    bank = world.build_bank(data, data.train_split, encoder_seed(opts))
    return NavEnv(bank, opts.env)


def encoder_seed(opts) -> int:
    """The seed the encoder is made with: ``features.encoder_seed`` if the config has it (the
    frozen baselines: the imitation learners' encoder whatever their own seed), else
    ``config.seed``."""
    return int(opts.encoder_seed)


def encoder_code_files() -> list[Path]:
    """The source files of a dense encoder: this module, the backbones and their layers."""
    models = Path(__file__).resolve().parents[1] / "models"
    return [Path(__file__), *sorted((models / "backbones").rglob("*.py")), models / "layers.py"]


def dense_cache_path(opts, train_env, env_params) -> Path | None:
    """Where the render cache keeps the dense encoder of `config` (None: cache off).

    The key is the render key of the training rooms and camera (`render_cache.render_key`:
    the bank, the env config, jax and the env code) plus what else the recipe reads: its
    ``features.pretrain_*`` and ``dense_grid`` settings, the backbone and its kwargs, the
    precision, the seed and the source the encoder runs (`encoder_code_files` and
    `normalize_images`): not the heads' modules, so a new variant or head keeps it."""
    folder = render_cache.cache_dir()
    if folder is None:
        return None
    f = opts.features
    code = hashlib.sha256()
    for src in encoder_code_files():
        code.update(src.read_bytes())
    # the one function of the heads' module the encoder reads, and its constants
    code.update(inspect.getsource(normalize_images).encode())
    code.update(repr((IMAGENET_MEAN, IMAGENET_STD)).encode())
    extra = {
        "recipe": recipe_settings(f),
        "backbone": world.encoder_backbone(opts),
        "backbone_kwargs": dict(opts.model.backbone_kwargs),
        "precision": opts.precision,
        "seed": encoder_seed(opts),
        "encoder_code": code.hexdigest(),
    }
    key = render_cache.render_key("dense_encoder", train_env, env_params, extra)
    return None if key is None else folder / f"encoder-{key}.msgpack"


class DenseHead(nn.Module):
    """Global feature ``[B, D]`` -> coarse depth ``[B, G, G]`` and category logits
    ``[B, G, G, C]`` (an MLP: the feature alone must carry the layout)."""

    grid: int
    num_classes: int
    hidden: int = 512

    @nn.compact
    def __call__(self, f: jax.Array) -> tuple[jax.Array, jax.Array]:
        g, c = self.grid, self.num_classes
        h = nn.relu(nn.Dense(self.hidden)(f))
        out = nn.Dense(g * g * (1 + c))(h).reshape(-1, g, g, 1 + c)
        return out[..., 0], out[..., 1:]


def dense_targets(depth: jax.Array, semantic: jax.Array, grid: int, max_depth: float):
    """Per-cell targets of a ``grid x grid`` split of the view: depth ``[..., S, S]`` metres
    -> block means / max_depth ``[..., G, G]`` in [0, 1]; semantic ``[..., S, S]`` ids (-1:
    miss) -> the id at each block's centre, shifted by one (0: miss) ``[..., G, G] int32``."""
    s = depth.shape[-1]
    if s % grid:
        raise ValueError(f"features.dense_grid={grid} must divide the image side {s}")
    k = s // grid
    d = depth.reshape(*depth.shape[:-2], grid, k, grid, k).mean((-3, -1)) / max_depth
    c = semantic[..., k // 2 :: k, k // 2 :: k] + 1
    return d.astype(jnp.float32), c.astype(jnp.int32)


def _dense_data(opts, env, env_params, key):
    """The views the dense recipe trains on (`dense_poses`): ``(rgb [n, S, S, 3] uint8,
    depth [n, G, G] f32, classes [n, G, G] int32)``."""
    seed = int(jax.random.randint(key, (), 0, 2**31 - 1))
    idx = jnp.asarray(dense_poses(env, int(opts.features.pretrain_views), seed))
    grid, max_depth = opts.features.dense_grid, float(env_params.max_depth)

    def one(i):
        rgb, depth, sem = env.render_pose(i[0], i[1:3], i[3], env_params)
        d, c = dense_targets(depth, sem, grid, max_depth)
        return rgb, d, c

    return jax.jit(lambda ix: jax.lax.map(one, ix, batch_size=256))(idx)


def pretrain_dense(opts, module: nn.Module, env, env_params, key) -> Encoder:
    """Pretrain `module` on ``features.pretrain_views`` training views for
    ``features.pretrain_steps`` Adam steps of ``features.pretrain_batch`` views: MSE on the
    coarse depth plus cross-entropy on the cell categories (`dense_targets`)."""
    f = opts.features
    params_env = env_params or opts.env_params
    k_data, k_init, k_head, k_steps = jax.random.split(key, 4)
    t0 = time.perf_counter()
    rgb, depth, cls = _dense_data(opts, env, params_env, k_data)
    print(f"encoder (dense): {rgb.shape[0]:,} training views rendered in "
          f"{time.perf_counter() - t0:.1f} s", flush=True)  # fmt: skip
    head = DenseHead(f.dense_grid, len(CATEGORIES) + 1)
    backbone_vars = _init(module, k_init, opts.env.image_size)
    head_params = jax.jit(head.init)(k_head, jnp.zeros((1, module.num_features)))["params"]
    params = {"backbone": backbone_vars["params"], "head": head_params}
    stats = backbone_vars.get("batch_stats", {})
    tx = optax.adam(optax.cosine_decay_schedule(f.pretrain_lr, f.pretrain_steps, 0.05))
    opt = tx.init(params)

    def loss_fn(params, stats, x, d, c):
        variables = {"params": params["backbone"]}
        if stats:
            variables["batch_stats"] = stats
        (feat, _), upd = module.apply(
            variables, normalize_images(x), train=True, mutable=["batch_stats"]
        )
        d_hat, logits = head.apply({"params": params["head"]}, feat.astype(jnp.float32))
        mse = jnp.mean((d_hat - d) ** 2)
        ce = optax.softmax_cross_entropy_with_integer_labels(logits, c).mean()
        acc = jnp.mean(jnp.argmax(logits, -1) == c)
        return mse + ce, (upd.get("batch_stats", {}), dict(depth_mse=mse, ce=ce, acc=acc))

    # The views are arguments, not closed over: a closed-over table of every view (1.4 GB
    # with procedural rooms) is embedded in the program where constants are not hoisted.
    @jax.jit
    def step(params, stats, opt, k, rgb, depth, cls):
        i = jax.random.randint(k, (f.pretrain_batch,), 0, rgb.shape[0])
        (_, (stats, m)), g = jax.value_and_grad(loss_fn, has_aux=True)(
            params, stats, rgb[i], depth[i], cls[i]
        )
        upd, opt = tx.update(g, opt, params)
        return optax.apply_updates(params, upd), stats, opt, m

    bar = tqdm(
        range(f.pretrain_steps),
        desc="encoder (dense)",
        unit="step",
        dynamic_ncols=True,
        mininterval=1,
    )
    for s in bar:
        k = jax.random.fold_in(k_steps, s)
        params, stats, opt, m = step(params, stats, opt, k, rgb, depth, cls)
        if s % 50 == 0 or s == f.pretrain_steps - 1:
            m = jax.device_get(m)
            bar.set_postfix(
                depth_mse=f"{m['depth_mse']:.4f}",
                cell_acc=f"{m['acc']:.2f}",
                views_s=f"{f.pretrain_batch * bar.n / max(bar.format_dict['elapsed'], 1e-9):,.0f}",
            )
    bar.close()
    variables: dict[str, Any] = {"params": params["backbone"]}
    if stats:
        variables["batch_stats"] = stats
    return Encoder(module, jax.device_get(variables))
