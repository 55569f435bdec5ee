"""The shortest-path expert: BFS distance fields over (heading, cell) states, optimal actions.

A distance field ``d[h, r, c]`` is the least number of actions (Stop excluded) that takes the
agent from state (h, r, c) into a *success region*: the free states within `success_distance`
of a goal pose, heading within tolerance of that pose's heading. With goal_mode "pose" there is
one field per goal pose (the region of that pose alone: the episode's goal is the displayed
pose); with "object" one per target (the union of the regions of all its valid goal poses).
The region is where stopping succeeds, so Stop is optimal exactly where d == 0; elsewhere an
action is optimal when it leads to a state with d one less. Fields are computed in JAX by
synchronous relaxation (one BFS frontier per iteration), scene by scene, all of a scene's
fields at once.

The fields are stored as ``dist [N, T, G', nh, H, W]`` with G' = G (pose) or 1 (object);
`goal_field` picks an episode's field (goal slot `goal`, or the only one when G' == 1). The
per-step readers (`optimal_actions`, `geodesic_distance`, the env's start draw) index `dist`
at the cells they need with the same slot rule: slicing the field first would copy all
``nh * H * W`` of it for every env of a batch.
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
    "goal_field",
    "distance_fields",
    "optimal_actions",
    "optimal_actions_at",
    "geodesic_distance",
    "metre_fields",
    "geodesic_metres",
    "UNREACHABLE_METRES",
]

_INF = np.int32(2**30)


def sentinel(dtype) -> int:
    """The value that marks unreachable states in a field of `dtype`."""
    return int(np.iinfo(np.dtype(dtype)).max)


def success_regions(
    bank: SceneBank,
    n_headings: int,
    success_distance: float,
    heading_tolerance_deg: float,
    per_pose: bool = False,
) -> jax.Array:
    """``[N, T, n_headings, H, W] bool``: states where stopping succeeds, per target slot; with
    `per_pose`, ``[N, T, G, n_headings, H, W]``: the region of each goal pose alone (empty for
    invalid goal slots).

    A state is in the region of a goal pose when its cell is free, the pose is valid and lies
    within `success_distance` metres (cell centre to cell centre) and the state's heading
    differs from the pose's heading by strictly less than `heading_tolerance_deg`; in a
    target's region when it is in the region of one of the target's goal poses.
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
    region = near[:, :, :, None] & facing[..., None, None]  # [N, T, G, nh, H, W]
    region &= bank.free[:, None, None, None]
    return region if per_pose else jnp.any(region, axis=2)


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


def _goal_regions(bank, n_headings, success_distance, heading_tolerance_deg, goal_mode):
    """``[N, T, G', nh, H, W]`` bool: the success region of each goal slot, with goal_mode
    "pose" one per goal pose (G' = G), with "object" their union per target (G' = 1)."""
    if goal_mode not in core.GOAL_MODES:
        raise ValueError(f"goal_mode must be one of {core.GOAL_MODES}; got {goal_mode!r}")
    region = success_regions(
        bank, n_headings, success_distance, heading_tolerance_deg, per_pose=True
    )  # [N, T, G, nh, H, W]
    if goal_mode == "object":
        region = jnp.any(region, axis=2, keepdims=True)
    return region


_STATIC = ("n_headings", "success_distance", "heading_tolerance_deg", "dtype", "goal_mode")


# Compiled optimised whatever XLA_FLAGS ask for: a long loop over every room's grid, run once
# per env and seconds long (the test suite compiles its tiny programs at level 0, where these
# loops run 6x slower).
@partial(jax.jit, static_argnames=_STATIC, compiler_options={"xla_backend_optimization_level": 3})
def distance_fields(
    bank: SceneBank,
    n_headings: int = 4,
    success_distance: float = 0.5,
    heading_tolerance_deg: float = 90.0,
    dtype: str = "int16",
    goal_mode: str = "pose",
) -> jax.Array:
    """``[N, T, G', n_headings, H, W]`` distances in actions: with goal_mode "pose" (G' = G),
    ``[s, t, g]`` leads to the success region of goal pose g of target t alone; with "object"
    (G' = 1), ``[s, t, 0]`` to the region of any valid goal pose of target t.

    Unreachable states (and invalid goal slots, padding targets, blocked cells) hold
    `sentinel(dtype)`.
    """
    region = _goal_regions(bank, n_headings, success_distance, heading_tolerance_deg, goal_mode)
    n, t, g = region.shape[:3]
    region = region.reshape(n, t * g, *region.shape[3:])
    per_scene = jax.vmap(lambda f, rg: _field(f, rg, n_headings), in_axes=(None, 0))
    # Scene by scene: a batched while loop runs until its slowest field converges, so a loop
    # per scene stops each room at its own depth (6x faster than one vmap over all on a CPU).
    d = jax.lax.map(lambda a: per_scene(*a), (bank.free, region))
    d = d.reshape(n, t, g, *region.shape[2:])
    return jnp.where(d >= _INF, sentinel(dtype), d).astype(dtype)


def goal_field(dist: jax.Array, scene: jax.Array, target: jax.Array, goal: jax.Array):
    """The ``[nh, H, W]`` field of an episode from the env's ``[N, T, G', nh, H, W]`` fields:
    goal slot `goal`'s (goal_mode "pose") or the target's only one (G' == 1: "object", or a
    bank with one goal slot, where `goal` is 0 anyway)."""
    index = goal if dist.shape[2] > 1 else 0
    return dist[scene, target, index]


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
    """``[7] bool`` optimal actions at `state`, from the env's ``[N, T, G', nh, H, W]`` fields
    (the field of `state.goal`'s pose, or of its target in object mode: `goal_field`).

    `optimal_actions_at` on the field's 3x3 `core.neighbourhood` of the pose (every heading),
    read straight from `dist`: the same actions, without a copy of the field per state."""
    index = state.goal if dist.shape[2] > 1 else 0
    headings = jnp.arange(dist.shape[3], dtype=jnp.int32)[:, None, None]
    window = core.neighbourhood(
        lambda r, c: dist[state.scene, state.target, index, headings, r, c],
        dist.shape[-2:],
        state.pos,
        sentinel(dist.dtype),
    )
    return optimal_actions_at(window, jnp.asarray(core.CENTRE, jnp.int32), state.heading)


def geodesic_distance(dist: jax.Array, state: core.EnvState) -> jax.Array:
    """int32 actions (Stop excluded) from `state` into its success region (`goal_field`); the
    field's sentinel where unreachable."""
    index = state.goal if dist.shape[2] > 1 else 0
    d = dist[state.scene, state.target, index, state.heading, state.pos[0], state.pos[1]]
    return d.astype(jnp.int32)


#: `geodesic_metres` where the success region cannot be reached (`metrics.UNREACHABLE`).
UNREACHABLE_METRES = -1.0


def _metre_field(free: jax.Array, cells: jax.Array, n_headings: int) -> jax.Array:
    """One ``[H, W] float32`` field of metres (inf: unreachable): the shortest path of the
    env's moves (each `core.can_move` offset of any heading, `CELL_SIZE` times its length) from
    each cell into `cells` ``[H, W] bool``, by synchronous relaxation."""
    offsets = {tuple(int(v) for v in o) for o in core.move_offsets(n_headings).reshape(-1, 2)}
    rr = jnp.arange(free.shape[0])[:, None]
    cc = jnp.arange(free.shape[1])[None, :]
    steps = [
        (dr, dc, core.can_move(free, rr, cc, dr, dc), np.float32(CELL_SIZE * np.hypot(dr, dc)))
        for dr, dc in sorted(offsets)
    ]
    inf = jnp.float32(jnp.inf)

    def relax(d):
        best = d
        for dr, dc, allowed, length in steps:
            best = jnp.minimum(best, jnp.where(allowed, _shift(d, dr, dc, inf) + length, inf))
        return jnp.where(free, best, inf)

    d0 = jnp.where(cells & free, 0.0, inf).astype(jnp.float32)

    def body(carry):
        d, _ = carry
        new = relax(d)
        return new, jnp.any(new != d)

    d, _ = jax.lax.while_loop(lambda c: c[1], body, (d0, jnp.array(True)))
    return d


@partial(
    jax.jit,
    static_argnames=_STATIC[:3] + ("goal_mode",),
    compiler_options={"xla_backend_optimization_level": 3},
)
def metre_fields(
    bank: SceneBank,
    n_headings: int = 4,
    success_distance: float = 0.5,
    heading_tolerance_deg: float = 90.0,
    goal_mode: str = "pose",
) -> jax.Array:
    """``[N, T, G', H, W] float32`` geodesic distances in metres (module docstring) into the
    cells of the success regions of `distance_fields` (the same slots), `UNREACHABLE_METRES`
    where none is reached (invalid goal slots, padding targets, blocked cells). `NavEnv` keeps
    them with 8 headings only: with 4, `geodesic_metres` reads the same values off the action
    fields."""
    region = _goal_regions(bank, n_headings, success_distance, heading_tolerance_deg, goal_mode)
    cells = jnp.any(region, axis=3)  # any heading: turning costs no distance
    n, t, g = cells.shape[:3]
    cells = cells.reshape(n, t * g, *cells.shape[3:])
    per_scene = jax.vmap(lambda f, c: _metre_field(f, c, n_headings), in_axes=(None, 0))
    d = jax.lax.map(lambda a: per_scene(*a), (bank.free, cells))
    d = d.reshape(n, t, g, *cells.shape[2:])
    return jnp.where(jnp.isfinite(d), d, UNREACHABLE_METRES).astype(jnp.float32)


def geodesic_metres(dist: jax.Array, state: core.EnvState, metres: jax.Array | None = None):
    """float32 geodesic distance in metres (moves only, module docstring) from `state`'s cell
    into its success region (`goal_field`'s slot rule), `UNREACHABLE_METRES` where none.

    `metres`: the episode fields of `metre_fields` (8 headings); None (4 headings) reads them
    off the action fields `dist`: `CELL_SIZE` times the least distance over the cell's
    headings (a raise for another heading count)."""
    index = state.goal if dist.shape[2] > 1 else 0
    r, c = state.pos[0], state.pos[1]
    if metres is not None:
        return metres[state.scene, state.target, index, r, c].astype(jnp.float32)
    if dist.shape[3] != 4:
        raise ValueError(
            f"geodesic_metres needs metre_fields with {dist.shape[3]} headings (only with 4 "
            "is every move one cell from any heading)"
        )
    d = jnp.min(dist[state.scene, state.target, index, :, r, c].astype(jnp.int32))
    far = d == sentinel(dist.dtype)
    return jnp.where(far, UNREACHABLE_METRES, d.astype(jnp.float32) * CELL_SIZE)
