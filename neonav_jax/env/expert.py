"""The shortest-path expert: BFS distance fields over (heading, cell) states, optimal actions.

A distance field ``d[h, r, c]`` is the least number of actions (Stop excluded) that takes the
agent from state (h, r, c) into the *success region* of a target: the free states within
`success_distance` of one of the target's goal poses, heading within tolerance. The region is
where stopping succeeds, so Stop is optimal exactly where d == 0; elsewhere an action is optimal
when it leads to a state with d one less. Fields are computed in JAX by synchronous relaxation
(one BFS frontier per iteration) over every target slot of every scene at once.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from neonav_jax.env import core
from neonav_jax.scenes.bank import CELL_SIZE, SceneBank

__all__ = [
    "sentinel",
    "success_regions",
    "distance_fields",
    "optimal_actions",
    "optimal_actions_at",
    "geodesic_distance",
]

_INF = np.int32(2**30)


def sentinel(dtype) -> int:
    """The value that marks unreachable states in a field of `dtype`."""
    return int(np.iinfo(np.dtype(dtype)).max)


def success_regions(
    bank: SceneBank, n_headings: int, success_distance: float, heading_tolerance_deg: float
) -> jax.Array:
    """``[N, T, n_headings, H, W] bool``: states where stopping succeeds, per target slot.

    A state is in the region when its cell is free, a valid goal pose of the target lies within
    `success_distance` metres (cell centre to cell centre) and its heading differs from that
    pose's heading by strictly less than `heading_tolerance_deg`.
    """
    h_cells, w_cells = bank.grid_shape
    rows = jnp.arange(h_cells)[:, None]
    cols = jnp.arange(w_cells)[None, :]
    gr, gc = bank.goal_pose[..., 0], bank.goal_pose[..., 1]  # [N, T, G]
    gh = core.convert_heading(bank.goal_pose[..., 2], bank.n_headings, n_headings)
    d2 = (rows[None, None, None] - gr[..., None, None]) ** 2 + (
        cols[None, None, None] - gc[..., None, None]
    ) ** 2  # [N, T, G, H, W] in cells^2
    near = d2.astype(jnp.float32) * CELL_SIZE**2 <= success_distance**2 + 1e-6
    near &= bank.goal_valid[..., None, None]
    hs = jnp.arange(n_headings)
    dh = jnp.abs(hs[None, None, None, :] - gh[..., None]) % n_headings  # [N, T, G, nh]
    dh = jnp.minimum(dh, n_headings - dh)
    facing = dh.astype(jnp.float32) * (360.0 / n_headings) < heading_tolerance_deg - 1e-6
    region = jnp.any(near[:, :, :, None] & facing[..., None, None], axis=2)  # [N, T, nh, H, W]
    return region & bank.free[:, None, None]


def _shift(x: jax.Array, dr: int, dc: int, fill) -> jax.Array:
    """``out[r, c] = x[r + dr, c + dc]`` (fill outside), for offsets in {-1, 0, 1}."""
    h, w = x.shape
    p = jnp.pad(x, 1, constant_values=fill)
    return jax.lax.slice(p, (1 + dr, 1 + dc), (1 + dr + h, 1 + dc + w))


def _field(free: jax.Array, region: jax.Array, n_headings: int) -> jax.Array:
    """One ``[nh, H, W] int32`` field (unreachable = _INF) for one scene's `free` and region."""
    offsets = core.move_offsets(n_headings)
    # allowed[h][a]: the move a from heading h is possible from each cell.
    rr = jnp.arange(free.shape[0])[:, None]
    cc = jnp.arange(free.shape[1])[None, :]
    allowed = [
        [
            core.can_move(free, rr, cc, int(offsets[h, a, 0]), int(offsets[h, a, 1]))
            for a in range(4)
        ]
        for h in range(n_headings)
    ]

    def relax(d):
        best = jnp.minimum(jnp.roll(d, -1, axis=0), jnp.roll(d, 1, axis=0))  # rotations
        moves = []
        for h in range(n_headings):
            m = jnp.full(free.shape, _INF, jnp.int32)
            for a in range(4):
                dr, dc = int(offsets[h, a, 0]), int(offsets[h, a, 1])
                m = jnp.minimum(m, jnp.where(allowed[h][a], _shift(d[h], dr, dc, _INF), _INF))
            moves.append(m)
        best = jnp.minimum(best, jnp.stack(moves))
        new = jnp.minimum(d, jnp.where(best < _INF, best + 1, _INF))
        return jnp.where(free[None], new, _INF)

    d0 = jnp.where(region, 0, _INF).astype(jnp.int32)

    def cond(carry):
        return carry[1]

    def body(carry):
        d, _ = carry
        new = relax(d)
        return new, jnp.any(new != d)

    d, _ = jax.lax.while_loop(cond, body, (d0, jnp.array(True)))
    return d


@partial(
    jax.jit, static_argnames=("n_headings", "success_distance", "heading_tolerance_deg", "dtype")
)
def distance_fields(
    bank: SceneBank,
    n_headings: int = 4,
    success_distance: float = 0.5,
    heading_tolerance_deg: float = 90.0,
    dtype: str = "int16",
) -> jax.Array:
    """``[N, T, n_headings, H, W]`` distances to each target's success region, in actions.

    Unreachable states (and padding targets, and blocked cells) hold `sentinel(dtype)`.
    """
    region = success_regions(bank, n_headings, success_distance, heading_tolerance_deg)
    per_scene = jax.vmap(lambda f, rg: _field(f, rg, n_headings), in_axes=(None, 0))
    d = jax.vmap(per_scene)(bank.free, region)
    return jnp.where(d >= _INF, sentinel(dtype), d).astype(dtype)


def optimal_actions_at(field: jax.Array, pos: jax.Array, heading: jax.Array) -> jax.Array:
    """``[7] bool`` the optimal actions at (pos, heading) given one ``[nh, H, W]`` field.

    Stop is optimal exactly in the success region (d == 0); elsewhere the actions that lower d
    by one. The cells a move may enter are read off the field (reachable cells are free and
    every free cell next to a reachable one is reachable), so no occupancy grid is needed.
    Nothing is optimal in an unreachable state.
    """
    n_headings = field.shape[0]
    unreachable = sentinel(field.dtype)
    d = field.astype(jnp.int32)
    here = d[heading, pos[0], pos[1]]
    reach = d[0] != unreachable

    def value_after(a):
        p, h, _ = core.transition(reach, pos, heading, a, n_headings)
        return d[h, p[0], p[1]]

    after = jax.vmap(value_after)(jnp.arange(core.STOP, dtype=jnp.int32))
    moves = (after == here - 1) & (here > 0) & (here != unreachable)
    return jnp.concatenate([moves, (here == 0)[None]])


def optimal_actions(dist: jax.Array, state: core.EnvState) -> jax.Array:
    """``[7] bool`` optimal actions at `state`, from the env's ``[N, T, nh, H, W]`` fields."""
    return optimal_actions_at(dist[state.scene, state.target], state.pos, state.heading)


def geodesic_distance(dist: jax.Array, state: core.EnvState) -> jax.Array:
    """int32 actions (Stop excluded) from `state` into the success region; the field's
    sentinel where unreachable."""
    return dist[state.scene, state.target, state.heading, state.pos[0], state.pos[1]].astype(
        jnp.int32
    )
