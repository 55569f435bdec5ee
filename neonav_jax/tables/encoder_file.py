"""The frozen encoder as a thing and a file: the `Encoder` (a backbone, its variables and an
optional PCA projection), its versioned file (`params_file`: kind "encoder", format 2), the
architecture a file names and the check of a config against it, and the shipped file of
``features.encoder = "file"``. The recipes that make an encoder live in `tables/encoder.py`,
which re-exports these names.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from neonav_jax.models.backbones import get_backbone
from neonav_jax.models.neonav import normalize_images
from neonav_jax.tables import params_file, world
from neonav_jax.tables.features import encoder_digest

__all__ = [
    "ENCODER_FILE",
    "Encoder",
    "EncoderError",
    "architecture_of",
    "backbone_of",
    "check_architecture",
    "dense_poses",
    "file_sha256",
    "fit_projection",
    "load_encoder",
    "meta_architecture",
    "project_dim",
    "read_exported",
    "read_shipped",
    "save_encoder",
]

ENCODER_FILE = "encoder.msgpack"
# bump when the file layout changes (2: the shared params_file layout; the meta's
# "architecture", which a shipped file is checked against, is an optional JSON key)
_FORMAT = 2


class EncoderError(RuntimeError):
    """An encoder file that cannot be used; the message names it and what to do."""


class Encoder(NamedTuple):
    """A frozen backbone: `module` (Flax) and its `variables` (params, batch_stats, and an
    optional ``projection``: ``{"mean": [D], "basis": [D, K]}``, a PCA of its features on the
    training views that the feature tables store instead of the D-wide features)."""

    module: nn.Module
    variables: dict

    def encode(self, images: jax.Array) -> jax.Array:
        """``[n, S, S, 3] uint8 -> [n, D] float32`` (``[n, K]`` with a projection),
        BatchNorm in inference mode."""
        net = {k: v for k, v in self.variables.items() if k != "projection"}
        feats, _ = self.module.apply(net, normalize_images(images), train=False)
        feats = feats.astype(jnp.float32)
        if "projection" in self.variables:
            p = self.variables["projection"]
            feats = (feats - p["mean"]) @ p["basis"]
        return feats

    @property
    def dim(self) -> int:
        if "projection" in self.variables:
            return int(self.variables["projection"]["basis"].shape[1])
        return int(self.module.num_features)

    def digest(self, dtype: str) -> str:
        """The feature tables' cache key: `encoder_digest` with this file's source, which
        holds `encode` (the projection's arithmetic)."""
        return encoder_digest(self.module, self.variables, dtype, code=(__file__,))


def fit_projection(enc: Encoder, env, env_params, k: int, views: int = 16384, seed: int = 0):
    """``(projected, kept)``: `enc` with a projection onto the top `k` principal directions
    of its features on `views` views of `env` drawn uniformly (`dense_poses`), and the share
    of their variance those directions keep. The heads then read K-wide features (their cost
    per frame grows with the width; docs/learning.md F8)."""
    if "projection" in enc.variables:
        raise ValueError("the encoder already has a projection")
    if not 0 < k <= enc.dim:
        raise ValueError(f"features.project_dim={k} must be in [1, {enc.dim}]")
    idx = jnp.asarray(dense_poses(env, views, seed))

    def one(i):
        rgb = env.render_pose(i[0], i[1:3], i[3], env_params)[0]
        return enc.encode(rgb[None])[0]

    feats = np.asarray(jax.jit(lambda ix: jax.lax.map(one, ix, batch_size=512))(idx), np.float64)
    mean = feats.mean(0)
    _, sv, vt = np.linalg.svd(feats - mean, full_matrices=False)
    kept = float((sv[:k] ** 2).sum() / (sv**2).sum())
    proj = {"mean": jnp.asarray(mean, jnp.float32), "basis": jnp.asarray(vt[:k].T, jnp.float32)}
    return Encoder(enc.module, {**enc.variables, "projection": proj}), kept


def backbone_of(opts) -> nn.Module:
    """The encoder's backbone (`world.encoder_backbone`: the variant's, unless
    ``config.features.backbone`` names one) at ``config.model.backbone_kwargs``."""
    kwargs = dict(opts.model.backbone_kwargs)
    if opts.precision == "bfloat16":
        kwargs["dtype"] = jnp.bfloat16
    return get_backbone(world.encoder_backbone(opts), **kwargs)


def project_dim(opts) -> int:
    """K of the encoder's PCA projection (``features.project_dim``; 0: none)."""
    return int(opts.features.project_dim)


def meta_architecture(path: Path) -> dict | None:
    """The architecture an encoder file's meta names, read without a template (None when
    the file names none or is not readable: `load_encoder` then says what is wrong)."""
    try:
        payload = serialization.msgpack_restore(Path(path).read_bytes())
        return json.loads(payload["meta"]).get("architecture")
    except Exception:  # torn or foreign: load_encoder reports it with its own message
        return None


def architecture_of(opts) -> dict:
    """What an encoder file must match to serve `config`: the backbone's name, its kwargs
    (sequences as lists, as JSON has them) and the view size."""
    kwargs = {
        k: list(v) if isinstance(v, tuple | list) else v
        for k, v in sorted(dict(opts.model.backbone_kwargs).items())
    }
    return {
        "backbone": world.encoder_backbone(opts),
        "backbone_kwargs": kwargs,
        "image_size": int(opts.env.image_size),
        "precision": opts.precision,
        "project_dim": project_dim(opts),
    }


def check_architecture(path: Path, meta: dict, opts) -> None:
    """Raise `EncoderError` naming both sides when the file at `path` (its `meta`) holds
    another architecture than `config` asks for."""
    want, got = architecture_of(opts), meta.get("architecture")
    if got is None:
        raise EncoderError(
            f"{path} names no architecture (a workdir's encoder made before shipped files "
            "were), so it cannot be shipped; remake it with `python -m experiments.make_encoder`"
        )
    got = {"project_dim": 0, **got}  # files made before projections have none
    diff = [k for k in want if want[k] != got.get(k)]
    if diff:
        parts = ", ".join(f"{k}: file {got.get(k)!r}, config {want[k]!r}" for k in diff)
        raise EncoderError(
            f"{path} holds another encoder than the config asks for ({parts}); set the "
            "config's model.backbone_kwargs / features.backbone / env.image_size / "
            "features.project_dim to the file's"
        )


def _init(module: nn.Module, key: jax.Array, image_size: int) -> dict:
    x = jnp.zeros((2, image_size, image_size, 3), jnp.float32)
    return dict(jax.jit(lambda k: module.init(k, x, train=False))(key))


# ----------------------------------------------------------------------------- files
_FIX = "delete it and rerun to make the encoder again (or use the run's own config)"


def save_encoder(path: Path, encoder: Encoder, meta: dict) -> None:
    """Write `encoder`'s variables and `meta` (the recipe, its time) atomically."""
    params_file.write(path, "encoder", _FORMAT, encoder.variables, meta)


def load_encoder(
    path: Path, module: nn.Module, image_size: int, project_dim: int = 0
) -> tuple[Encoder, dict]:
    """``(encoder, meta)`` from `path`, checked against `module`'s variable structure (and a
    ``[D, project_dim]`` projection when `project_dim` > 0)."""
    # Shapes only: an initialisation would compile the backbone's init (40 programs, ~30 s
    # on a cold cache) to be thrown away.
    x = jax.ShapeDtypeStruct((2, image_size, image_size, 3), jnp.float32)
    like = dict(jax.eval_shape(lambda x: module.init(jax.random.PRNGKey(0), x, train=False), x))
    if project_dim:
        d = int(module.num_features)
        like["projection"] = {
            "mean": jax.ShapeDtypeStruct((d,), jnp.float32),
            "basis": jax.ShapeDtypeStruct((d, project_dim), jnp.float32),
        }
    variables, meta = params_file.read(path, "encoder", _FORMAT, like, EncoderError, _FIX)
    return Encoder(module, variables), meta


def read_shipped(opts) -> tuple[Encoder, dict]:
    """The encoder file ``config.features.encoder_file`` and its meta, checked against the
    architecture `config` asks for (`EncoderError` naming the file and what differs)."""
    name = opts.features.encoder_file
    if not name:
        raise EncoderError("features.encoder='file' needs features.encoder_file (a path)")
    path = Path(name)
    if not path.exists():
        raise EncoderError(
            f"{path} not found: make it with `python -m experiments.make_encoder --config "
            "<config> --workdir <folder>` or point features.encoder_file at a shipped encoder"
        )
    arch = meta_architecture(path) or {}
    k, k_file = project_dim(opts), int(arch.get("project_dim", 0))
    # project_dim 0 reads a projected file's backbone alone (its full-width features)
    strip = k == 0 and k_file > 0
    if k_file != k and not strip:
        check_architecture(path, {"architecture": arch}, opts)  # names the difference
    enc, meta = load_encoder(path, backbone_of(opts), opts.env.image_size, k_file if strip else k)
    if strip:
        enc = Encoder(enc.module, {n: v for n, v in enc.variables.items() if n != "projection"})
        meta = {**meta, "architecture": {**meta["architecture"], "project_dim": 0}}
        meta.pop("projection", None)
    check_architecture(path, meta, opts)
    how = f"its {enc.dim}-D backbone alone" if strip else "shipped"
    print(f"encoder: {meta['recipe']} ({how}, {path})", flush=True)
    return enc, meta


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def read_exported(opts, folder: Path) -> Encoder:
    """The shipped encoder an exported policy in `folder` was trained on: its
    ``features.encoder_file``, checked against the bytes ``export.json`` recorded (another
    file there would give the heads other features: an `EncoderError` naming both)."""
    enc, _ = read_shipped(opts)
    export = Path(folder) / "export.json"
    want = json.loads(export.read_text()).get("encoder_sha256") if export.exists() else None
    got = file_sha256(opts.features.encoder_file)
    if want is not None and want != got:
        raise EncoderError(
            f"{opts.features.encoder_file} is not the encoder {folder} was trained on "
            f"(sha256 {got[:12]}, export.json says {want[:12]}); restore that file or retrain"
        )
    return enc


def dense_poses(env, n: int, seed: int) -> np.ndarray:
    """``[n, 4] int32`` (scene, row, col, heading) poses of `env`'s views: n drawn uniformly
    over free cells and headings (with replacement), or with ``n = 0`` every view once."""
    free = np.asarray(env.bank.free)
    scene, row, col = (a.astype(np.int32) for a in np.nonzero(free))
    if n == 0:
        h = np.arange(env.n_headings, dtype=np.int32)
        cells = np.stack([scene, row, col], -1)
        return np.concatenate(
            [np.repeat(cells, env.n_headings, 0), np.tile(h, scene.size)[:, None]], -1
        )
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, scene.size, n)
    heading = rng.integers(0, env.n_headings, n).astype(np.int32)
    return np.stack([scene[pick], row[pick], col[pick], heading], -1)
