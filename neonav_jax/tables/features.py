"""Feature tables: every view of a bank passed once through a frozen encoder, then looked up.

A bank has finitely many views (`views.ViewTable`: one per free cell and heading) and finitely
many goal views (`NavEnv.goal_view_table`), so for a frozen encoder ``f`` the features of
every view can be computed once: a training step then gathers ``f(x)`` and ``f(g)`` instead of
running the backbone, and costs the heads' FLOPs per frame (TD-A3C's authors trained on stored
ResNet-50 features the same way). Data flow:

    env state -> (scene, cell, heading) -> view table -> encoder, once -> feature table -> heads

`FeatureTableEnv` wraps a `NavEnv` so that `reset` / `step` return ``{"feat", "goal_feat"}``
(``[D]`` float32 each) instead of images; the dynamics, expert and bank stay the env's. The
table is stored in the render cache (`render_cache`) under a key that names the bank, the
camera, the code and a digest of the encoder (architecture, parameters, storage dtype), so a
second run or an evaluation of the same rooms loads it. It is checked against a memory budget
before anything is computed (`FeatureTableTooLarge` names the size it needs).

Storage is float16 by default (half the bytes; docs/learning.md measures that it does not
change the results); lookups return float32.
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from neonav_jax.env import render_cache
from neonav_jax.tables.views import ViewTable, build_view_table

__all__ = [
    "FEATURE_KEYS",
    "FeatureTable",
    "FeatureTableEnv",
    "FeatureTableTooLarge",
    "build_feature_table",
    "encoder_digest",
    "feature_table_bytes",
]

#: The observation keys of a feature env: the current view's and the goal view's features.
FEATURE_KEYS = ("feat", "goal_feat")
_DTYPES = {"float16": jnp.float16, "float32": jnp.float32}


class FeatureTableTooLarge(ValueError):
    """The feature table would not fit the configured memory budget."""


@struct.dataclass
class FeatureTable:
    """Attributes:
    slot: ``[N, H, W] int32`` the free cell's row in `feat`, -1 where the cell is not free
      (the view table's index).
    feat: ``[M, nh, D]`` (float16 or float32) the encoder's features of each free cell's views.
    goal: ``[N, T, G, D]`` the features of every goal view (zeros where no goal is defined).
    """

    slot: jax.Array
    feat: jax.Array
    goal: jax.Array

    def lookup(self, scene: jax.Array, pos: jax.Array, heading: jax.Array) -> jax.Array:
        """``[D] float32`` the feature of the view at a pose (vmap for a batch)."""
        i = self.slot[scene, pos[0], pos[1]]
        return self.feat[jnp.maximum(i, 0), heading].astype(jnp.float32)

    def goal_lookup(self, scene: jax.Array, target: jax.Array, goal: jax.Array) -> jax.Array:
        """``[D] float32`` the feature of a goal slot's view."""
        return self.goal[scene, target, goal].astype(jnp.float32)

    @property
    def dim(self) -> int:
        return int(self.feat.shape[-1])

    @property
    def nbytes(self) -> int:
        return int(
            self.feat.size * self.feat.dtype.itemsize
            + self.goal.size * self.goal.dtype.itemsize
            + self.slot.size * 4
        )


def feature_table_bytes(env, dim: int, dtype: str = "float16") -> int:
    """Bytes of `env`'s feature table of width `dim`, computed without encoding anything."""
    free = np.asarray(env.bank.free, bool)
    n, t, g = env.bank.goal_valid.shape
    item = np.dtype(dtype).itemsize
    return (int(free.sum()) * env.n_headings + n * t * g) * dim * item + free.size * 4


def _architecture(module) -> str:
    """`module`'s repr with its list fields as tuples: a config restored from a run's
    config.json holds ``stage_sizes=[1, 1, 1, 1]`` where the config file said ``(1, 1, 1, 1)``,
    the same network, and `experiments.evaluate` must find the tables the run made."""
    lists = {
        f.name: tuple(getattr(module, f.name))
        for f in dataclasses.fields(module)
        if f.name not in ("parent", "name") and isinstance(getattr(module, f.name), list)
    }
    return repr(module.clone(**lists) if lists else module)


def encoder_digest(module, variables, dtype: str, code: Sequence[str | Path] = ()) -> str:
    """SHA-256 of what a feature depends on beyond the views: the encoder's architecture
    (its repr, sequences as tuples), its variables (bytes), the storage dtype, the models'
    source and the files of `code` (what applies the module, e.g. a projection after it:
    without them a change there would reuse stale cached tables)."""
    h = hashlib.sha256(f"{_architecture(module)}|{dtype}".encode())
    for f in code:
        h.update(Path(f).read_bytes())
    for path, leaf in jax.tree_util.tree_flatten_with_path(variables)[0]:
        a = np.asarray(leaf)
        h.update(f"{jax.tree_util.keystr(path)}{a.dtype}{a.shape}".encode())
        h.update(np.ascontiguousarray(a).tobytes())
    models = Path(__file__).resolve().parents[1] / "models"
    for f in sorted(models.rglob("*.py")):
        h.update(f.read_bytes())
    return h.hexdigest()


def _encode_all(encode: Callable, images: jax.Array, batch_size: int, dtype) -> jax.Array:
    """``[n, S, S, 3] uint8 -> [n, D] dtype`` in jitted batches of `batch_size` (a host loop,
    so memory holds one batch of activations; the last batch is padded, not recompiled).
    Compiled fully optimised whatever XLA_FLAGS say: the tests compile at LLVM level 0, where
    these convolutions ran several times slower (a tiny world's two tables: 19.6 s)."""
    n = images.shape[0]
    opts = {"xla_backend_optimization_level": 3}
    run = jax.jit(lambda x: encode(x).astype(dtype), compiler_options=opts)
    out = []
    for i in range(0, n, batch_size):
        chunk = images[i : i + batch_size]
        pad = batch_size - chunk.shape[0]
        if pad:
            chunk = jnp.concatenate([chunk, jnp.zeros((pad, *chunk.shape[1:]), chunk.dtype)])
        out.append(np.asarray(run(chunk))[: batch_size - pad])
    return jnp.asarray(np.concatenate(out))


def build_feature_table(
    env,
    params,
    encode: Callable[[jax.Array], jax.Array],
    digest: str,
    *,
    dim: int,
    dtype: str = "float16",
    max_bytes: int | None = None,
    views: ViewTable | None = None,
    batch_size: int = 1024,
    cache: bool = True,
    verbose: bool = True,
) -> FeatureTable:
    """Encode every (scene, free cell, heading) view and every goal view of `env` once.

    Args:
      env: a `NavEnv` (its views are rendered with `params`' camera, or loaded from the
        render cache; `views` passes a view table already built).
      encode: ``images [n, S, S, 3] uint8 -> features [n, dim] float32``, a pure function of
        the frozen encoder (jitted here in batches of `batch_size`).
      digest: names the encoder in the cache key (`encoder_digest`).
      dtype: storage, "float16" or "float32".
      max_bytes: the budget; over it, `FeatureTableTooLarge` names the size (None: no limit).

    Returns the `FeatureTable`; prints its size and build time when `verbose`.
    """
    if dtype not in _DTYPES:
        raise ValueError(f"feature dtype must be one of {sorted(_DTYPES)}, got {dtype!r}")
    need = feature_table_bytes(env, dim, dtype)
    if max_bytes is not None and need > max_bytes:
        raise FeatureTableTooLarge(
            f"the feature table would need {need / 2**20:,.0f} MiB "
            f"({int(np.asarray(env.bank.free).sum()):,} free cells x {env.n_headings} headings "
            f"+ goal views, x {dim} features x {np.dtype(dtype).itemsize} bytes), over "
            f"features.max_mb = {max_bytes / 2**20:,.0f}: raise features.max_mb, store "
            f"float16 (features.dtype), or train end to end (features.frozen=False)"
        )
    t0 = time.perf_counter()
    views = views if views is not None else build_view_table(env, params, verbose=verbose)
    computed = []
    dt = _DTYPES[dtype]

    def compute_views():
        computed.append(True)
        m, nh = views.rgb.shape[:2]
        flat = views.rgb.reshape(m * nh, *views.rgb.shape[2:])
        return _encode_all(encode, flat, batch_size, dt).reshape(m, nh, dim)

    def compute_goals():
        g = env.goal_view_table(params)
        n, t, k = g.shape[:3]
        feats = _encode_all(encode, g.reshape(n * t * k, *g.shape[3:]), batch_size, dt)
        valid = jnp.asarray(env.bank.goal_valid).reshape(-1, 1)
        return jnp.where(valid, feats, 0).astype(dt).reshape(n, t, k, dim)

    # features.py is not in the render key's code (`render_cache.code_files`): it is here.
    extra = {
        "encoder": digest,
        "feature_dtype": dtype,
        "features_code": render_cache.source_digest([__file__]),
    }
    key_v = render_cache.render_key("feature_table", env, params, extra) if cache else None
    key_g = render_cache.render_key("goal_feature_table", env, params, extra) if cache else None
    feat = render_cache.cached_render(key_v, compute_views)
    goal = render_cache.cached_render(key_g, compute_goals)
    table = FeatureTable(slot=views.slot, feat=feat.astype(dt), goal=goal.astype(dt))
    if verbose:
        how = "computed" if computed else f"loaded from {render_cache.cache_dir()}"
        print(
            f"feature table: {int(feat.shape[0] * feat.shape[1]):,} views + "
            f"{int(np.asarray(env.bank.goal_valid).sum()):,} goal views x {dim} {dtype}, "
            f"{table.nbytes / 2**20:,.1f} MiB, {how} in {time.perf_counter() - t0:.1f} s",
            flush=True,
        )
    return table


class FeatureTableEnv:
    """`env` (a `NavEnv`) whose observations are the frozen encoder's features.

    `reset`, `step` and `observe` return ``{"feat": [D] f32, "goal_feat": [D] f32}``, the
    features of the view `env.observe` would render and of the episode's goal view; the
    dynamics, expert, bank and everything else are `env`'s. No image is rendered: the state's
    ``goal_rgb`` stays zeros.
    """

    obs_keys = FEATURE_KEYS
    renders_goal = False  # `AutoReset` leaves state.goal_rgb alone: `observe` reads the table

    def __init__(self, env, table: FeatureTable):
        self.env = env
        self.table = table

    def __getattr__(self, name):
        if name in ("env", "table"):
            raise AttributeError(name)
        return getattr(self.env, name)

    def observe(self, state, params=None) -> dict:
        del params  # the table's camera
        t = self.table
        return {
            "feat": t.lookup(state.scene, state.pos, state.heading),
            "goal_feat": t.goal_lookup(state.scene, state.target, state.goal),
        }

    def reset(self, key: jax.Array, params):
        state = self.env.reset_state(key, params)
        return self.observe(state), state

    def reset_to(self, episode, params):
        """`reset` of a given episode (`NavEnv.episode_state`)."""
        del params
        state = self.env.episode_state(episode)
        return self.observe(state), state

    def step(self, key: jax.Array, state, action: jax.Array, params):
        state, reward, terminated, truncated, info = self.env.step_state(key, state, action, params)
        return self.observe(state), state, reward, terminated, truncated, info
