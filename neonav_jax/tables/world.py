"""From a config to the world a run trains and is evaluated in: the scene banks, the envs,
their view tables and the frozen encoder's feature tables.

    train_env, test_env, env_params = build_world(config)
    env = build_feature_env(config, split, encoder)   # the frozen path

Shared by every trainer, the tables' encoder recipes, workdir evaluation and the benchmarks,
so each builds its world the same way.
"""

from __future__ import annotations

import jax

from neonav_jax.config import ConfigError
from neonav_jax.env import EnvParams, NavEnv
from neonav_jax.models import VARIANTS
from neonav_jax.models.backbones import num_features
from neonav_jax.options import Data, expect
from neonav_jax.scenes import ROOM_TYPES, compile_bank, concat_banks, load_ithor
from neonav_jax.scenes.procedural import sample_rooms
from neonav_jax.tables.features import FeatureTableEnv, FeatureTableTooLarge, build_feature_table
from neonav_jax.tables.views import ViewTableEnv, ViewTableTooLarge

__all__ = [
    "build_bank",
    "build_env",
    "build_feature_env",
    "build_world",
    "encoder_backbone",
    "feature_dim",
    "frozen_features",
    "with_view_table",
]


def build_bank(data: Data, split: str, seed: int = 0):
    """The iTHOR rooms of `split` (optionally the first few per room type), compiled; on the
    training split plus `data.procedural_per_type` procedural rooms of each type."""
    types = tuple(data.room_types) or None
    rooms = load_ithor(split=split, room_types=types)
    if data.max_scenes_per_type:
        rooms = _per_type_prefix(rooms, data.max_scenes_per_type)
    bank = compile_bank(rooms)
    n_proc = data.procedural_per_type
    if n_proc and split == data.train_split:
        key = jax.random.PRNGKey(seed)
        extra = [
            sample_rooms(jax.random.fold_in(key, i), n_proc, t)
            for i, t in enumerate(types or ROOM_TYPES)
        ]
        bank = concat_banks(bank, *extra)
    return bank


def _per_type_prefix(rooms, n):
    counts, keep = {}, []
    for r in rooms:
        counts[r.room_type] = counts.get(r.room_type, 0) + 1
        if counts[r.room_type] <= n:
            keep.append(r)
    return keep


def with_view_table(env: NavEnv, opts, params: EnvParams):
    """`env` looking its observations up in a view table (`views.ViewTableEnv`, rendered on
    first use with `params`' camera) when ``config.view_table``, else `env` itself. A table
    over ``config.view_table_max_mb`` is a `ConfigError` that names the size it needs."""
    if not opts.view_table:
        return env
    mb = opts.view_table_max_mb
    try:
        return ViewTableEnv(env, params, max_bytes=None if mb is None else int(mb * 2**20))
    except ViewTableTooLarge as e:  # a config choice: exit 2 with the message, no traceback
        raise ConfigError(f"config.view_table: {e}") from e


def build_env(opts, split: str):
    """One split's `NavEnv` (``config.env`` holds its `EnvConfig` fields), its views looked
    up in a table when ``config.view_table`` (`with_view_table`)."""
    opts = expect(opts, "build_env")
    env = NavEnv(build_bank(opts.data, split, opts.seed), opts.env)
    return with_view_table(env, opts, opts.env_params)


def frozen_features(opts) -> bool:
    """Whether `config` trains heads on a frozen encoder's feature table."""
    return bool(opts.features.frozen)


def build_feature_env(opts, split: str, encoder, params: EnvParams | None = None):
    """One split's `FeatureTableEnv`: its views encoded once by `encoder`
    (`train.encoder.Encoder`), loaded from the render cache when the same encoder made them
    before. A table over ``config.features.max_mb`` is a `ConfigError` naming its size."""
    opts = expect(opts, "build_feature_env")
    params = params or opts.env_params
    env = NavEnv(build_bank(opts.data, split, opts.seed), opts.env)
    f = opts.features
    try:
        table = build_feature_table(
            env,
            params,
            encoder.encode,
            encoder.digest(f.dtype),
            dim=encoder.dim,
            dtype=f.dtype,
            max_bytes=int(f.max_mb * 2**20),
            batch_size=f.encode_batch,
        )
    except FeatureTableTooLarge as e:
        raise ConfigError(f"config.features: {e}") from e
    return FeatureTableEnv(env, table)


def build_world(opts):
    """Train and test environments (same config, different banks) and their shared params.

    `config.env` holds `EnvConfig` fields (static: renderer, image size, headings, success
    radius); `config.env_params` holds `EnvParams` fields (numeric: episode limit, rewards).
    With ``config.view_table`` both look their views up in a table (`with_view_table`),
    each rendered the first time an episode runs in it.
    """
    opts = expect(opts, "build_world")
    env_cfg = opts.env
    train_env = NavEnv(build_bank(opts.data, opts.data.train_split, opts.seed), env_cfg)
    test_env = NavEnv(build_bank(opts.data, opts.data.test_split), env_cfg)
    params = opts.env_params
    return (
        with_view_table(train_env, opts, params),
        with_view_table(test_env, opts, params),
        params,
    )


def encoder_backbone(opts) -> str:
    """The frozen encoder's backbone name: ``config.features.backbone`` where set (the
    baselines read the imitation learners' encoder), else the imitation variant's own."""
    name = opts.features.backbone
    return name or VARIANTS[opts.model.variant].backbone


def feature_dim(opts) -> int | None:
    """D of the frozen encoder's features on the frozen path (`encoder_backbone` at the
    config's width), None end to end."""
    if not frozen_features(opts):
        return None
    if opts.features.project_dim:  # the encoder's PCA projection (encoder.py)
        return int(opts.features.project_dim)
    return num_features(encoder_backbone(opts), **dict(opts.model.backbone_kwargs))
