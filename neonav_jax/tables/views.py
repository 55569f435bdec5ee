"""View tables: every view an agent can see in a bank, rendered once, then looked up.

The world is a grid: an agent stands on a free cell facing one of ``nh`` headings, and the
camera parameters are fixed for a run, so a bank has finitely many views. Training renders the
same (scene, cell, heading) views again and again; a `ViewTable` renders each once (as
`NavEnv.goal_view_table` does for goal views) and turns the render of a training step into a
gather. Only free cells get a slot (the agent never stands anywhere else), so the table holds
``sum(free cells) * nh`` images: about 290 MB for the 80 iTHOR training rooms at 32x32 and
4 headings, 1.2 GB at 64x64 (`table_bytes` says before anything is rendered).

The views are `NavEnv.render_pose`'s RGB, bit for bit (tests/env/test_views.py checks sampled
states of real rooms against fresh renders). `ViewTableEnv` wraps an env so that its `reset`,
`step` and `observe` look the view up: evaluation's episodes (a 1000-step Table 4 run renders
400 x 1000 views per policy) and the actor-critic baselines' training steps then gather too.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from neonav_jax.env import render_cache

__all__ = ["ViewTable", "ViewTableEnv", "ViewTableTooLarge", "build_view_table", "table_bytes"]


class ViewTableTooLarge(ValueError):
    """The table would not fit the configured memory budget."""


@struct.dataclass
class ViewTable:
    """Attributes:
    slot: ``[N, H, W] int32`` the free cell's row in `rgb`, -1 where the cell is not free.
    rgb: ``[M, nh, S, S, 3] uint8`` the view from each free cell and heading.
    """

    slot: jax.Array
    rgb: jax.Array

    def lookup(self, scene: jax.Array, pos: jax.Array, heading: jax.Array) -> jax.Array:
        """``[S, S, 3] uint8`` the view at a pose: scene int32, pos ``[2] int32`` (row, col),
        heading int32 in the env's headings (vmap for a batch)."""
        i = self.slot[scene, pos[0], pos[1]]
        return self.rgb[jnp.maximum(i, 0), heading]

    @property
    def nbytes(self) -> int:
        return int(self.rgb.size * self.rgb.dtype.itemsize + self.slot.size * 4)


def _free_cells(env) -> np.ndarray:
    return np.asarray(env.bank.free, bool)


def table_bytes(env) -> int:
    """Bytes of `env`'s table (views and slot index), computed without rendering."""
    free = _free_cells(env)
    s = env.image_size
    return int(free.sum()) * env.n_headings * s * s * 3 + free.size * 4


def check_table_size(env, max_bytes: int | None) -> None:
    """Raise `ViewTableTooLarge`, naming the size it would need, when `env`'s table exceeds
    `max_bytes` (None: no limit)."""
    need = table_bytes(env)
    if max_bytes is not None and need > max_bytes:
        raise ViewTableTooLarge(
            f"the view table would need {need / 2**20:,.0f} MiB "
            f"({int(_free_cells(env).sum()):,} free cells x {env.n_headings} headings x "
            f"{env.image_size}x{env.image_size}x3 bytes), over view_table_max_mb = "
            f"{max_bytes / 2**20:,.0f}: raise view_table_max_mb or set view_table=False "
            f"(render every step instead)"
        )


def build_view_table(
    env,
    params,
    *,
    max_bytes: int | None = None,
    batch_size: int = 512,
    verbose: bool = True,
    cache: bool = True,
) -> ViewTable:
    """Render every (scene, free cell, heading) view of `env` with `params`' camera, or load
    the same table from the render cache (`render_cache`; ``cache=False`` always renders).

    Raises `ViewTableTooLarge` naming the size it would need when that exceeds `max_bytes`
    (None: no limit). Prints the table's size and render time when `verbose`.
    """
    check_table_size(env, max_bytes)
    need = table_bytes(env)
    free = _free_cells(env)
    scene, row, col = (a.astype(np.int32) for a in np.nonzero(free))
    slot = np.full(free.shape, -1, np.int32)
    slot[scene, row, col] = np.arange(scene.size, dtype=np.int32)
    nh = env.n_headings
    idx = np.stack([scene, row, col], -1)

    def one(i):
        pos = i[1:]
        render = lambda h: env.render_pose(i[0], pos, h, params)[0]
        return jax.vmap(render)(jnp.arange(nh, dtype=jnp.int32))

    t0 = time.perf_counter()
    per_map = max(1, batch_size // nh)
    rendered = []

    def render():
        rendered.append(True)
        return jax.jit(lambda ix: jax.lax.map(one, ix, batch_size=per_map))(jnp.asarray(idx))

    key = render_cache.render_key("view_table", env, params) if cache else None
    rgb = render_cache.cached_render(key, render) if cache else render()
    rgb = jax.block_until_ready(rgb)
    if verbose:
        how = "rendered" if rendered else f"loaded from {render_cache.cache_dir()}"
        print(
            f"view table: {scene.size * nh:,} views ({scene.size:,} free cells x {nh} "
            f"headings, {env.bank.free.shape[0]} rooms), {need / 2**20:,.0f} MiB, {how} in "
            f"{time.perf_counter() - t0:.1f} s",
            flush=True,
        )
    return ViewTable(slot=jnp.asarray(slot), rgb=rgb)


class ViewTableEnv:
    """`env` (a `NavEnv`) whose observations are looked up in a `ViewTable` of its bank.

    `reset`, `step` and `observe` return ``{"rgb", "goal_rgb"}`` (no depth or semantic
    image: no learner reads them) with the RGB of `env.observe`, bit for bit; everything else
    (dynamics, expert, bank, goal views) is `env`'s. The table is rendered with `params`'
    camera (``camera_height``, ``fov_deg``) the first time it is needed, also when that is
    inside a jit trace (it is computed eagerly then and becomes a constant of the program),
    so wrapping costs nothing until an episode runs; the camera fields of the params later
    passed to `reset` / `step` are not read for the observation. The size is checked here:
    `ViewTableTooLarge` when it exceeds `max_bytes`.
    """

    def __init__(
        self, env, params, *, max_bytes: int | None = None, table: ViewTable | None = None
    ):
        check_table_size(env, max_bytes)
        self.env = env
        self.table_params = params
        self._table = table

    def __getattr__(self, name):
        if name in ("env", "_table", "table_params"):
            raise AttributeError(name)
        return getattr(self.env, name)

    @property
    def table(self) -> ViewTable:
        """The `ViewTable` (rendered on first use)."""
        if self._table is None:
            with jax.ensure_compile_time_eval():  # a constant, also when first used in a trace
                self._table = build_view_table(self.env, self.table_params)
        return self._table

    def observe(self, state, params) -> dict:
        del params  # the table's camera
        rgb = self.table.lookup(state.scene, state.pos, state.heading)
        return {"rgb": rgb, "goal_rgb": state.goal_rgb}

    def reset(self, key: jax.Array, params):
        return self._begin(self.env.reset_state(key, params), params)

    def reset_to(self, episode, params):
        """`reset` of a given episode (`NavEnv.episode_state`)."""
        return self._begin(self.env.episode_state(episode), params)

    def _begin(self, state, params):
        state = state.replace(goal_rgb=self.env.goal_view(state, params))
        return self.observe(state, params), state

    def step(self, key: jax.Array, state, action: jax.Array, params):
        state, reward, terminated, truncated, info = self.env.step_state(key, state, action, params)
        return self.observe(state, params), state, reward, terminated, truncated, info
