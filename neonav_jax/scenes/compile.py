"""Scene graphs -> `SceneBank`: padded box arrays (numpy), then the shared JAX grid compiler.

    bank = compile_bank(load_ithor("all"))

Per room the boxes are, in this order (the order `mjcf.to_mjcf` uses too):
0 floor slab (0.1 m thick, top at z = 0), 1 ceiling slab (underside at `wall_height`),
2-5 walls (0.1 m thick, inner faces on the floor edges; sides y_min, x_max, y_max, x_min, each
running 0.1 m past the corners so the corners are closed), then `room.objects` in order, then
padding. Occupancy, components and goal poses come from `grid.compile_scene` (jit + vmap).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from neonav_jax.scenes import categories as C
from neonav_jax.scenes.bank import CELL_SIZE, ROOM_TYPES, SceneBank
from neonav_jax.scenes.grid import GridOptions, compile_scene
from neonav_jax.scenes.schema import Room

__all__ = [
    "compile_bank",
    "room_boxes",
    "room_grid_shape",
    "derive_bank",
    "pad_bank",
    "concat_banks",
    "NUM_STRUCTURAL_BOXES",
    "WALL_THICKNESS",
    "DEFAULT_MAX_TARGETS",
    "DEFAULT_MAX_GOALS",
]

NUM_STRUCTURAL_BOXES = 6
WALL_THICKNESS = 0.1
DEFAULT_MAX_TARGETS = 6
DEFAULT_MAX_GOALS = 8


def room_grid_shape(room: Room) -> tuple[int, int]:
    """(rows, cols): whole 0.25 m cells that fit on the floor (a partial strip is dropped)."""
    w, d = room.extent
    return int(math.floor(d / CELL_SIZE + 1e-6)), int(math.floor(w / CELL_SIZE + 1e-6))


def structural_boxes(floor, wall_height, colors):
    """``(center [6, 3], half [6, 3], category [6], color [6, 3])`` floor, ceiling, 4 walls.

    Works on numpy or jax arrays (`floor` = x0, y0, x1, y1; `colors` = floor, wall, ceiling).
    """
    xp = jnp if isinstance(floor, jax.Array) else np
    x0, y0, x1, y1 = floor[0], floor[1], floor[2], floor[3]
    cx, cy, hx, hy = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2
    t, ht, hz = WALL_THICKNESS, WALL_THICKNESS / 2, wall_height / 2
    z = xp.zeros_like(cx)
    center = xp.stack(
        [
            xp.stack([cx, cy, z - ht]),
            xp.stack([cx, cy, wall_height + ht]),
            xp.stack([cx, y0 - ht, hz]),
            xp.stack([x1 + ht, cy, hz]),
            xp.stack([cx, y1 + ht, hz]),
            xp.stack([x0 - ht, cy, hz]),
        ]
    )
    half = xp.stack(
        [
            xp.stack([hx, hy, z + ht]),
            xp.stack([hx, hy, z + ht]),
            xp.stack([hx + t, z + ht, hz]),
            xp.stack([z + ht, hy + t, hz]),
            xp.stack([hx + t, z + ht, hz]),
            xp.stack([z + ht, hy + t, hz]),
        ]
    )
    category = xp.asarray([C.FLOOR_ID, C.CEILING_ID] + [C.WALL_ID] * 4, dtype=xp.int32)
    fc, wc, cc = colors
    color = xp.stack([fc, cc, wc, wc, wc, wc])
    return center, half, category, color


def room_boxes(room: Room) -> dict[str, np.ndarray]:
    """Unpadded box arrays of `room` (structural boxes first, then objects), float32/int32."""
    colors = [np.asarray(room.colors[k], np.float64) for k in ("floor", "wall", "ceiling")]
    center, half, category, color = structural_boxes(
        np.asarray(room.floor, np.float64), np.float64(room.wall_height), colors
    )
    if room.objects:
        oc = np.array([o.center for o in room.objects], np.float64)
        oh = np.array([o.size for o in room.objects], np.float64) / 2
        ocat = np.array([C.category_id(o.category) for o in room.objects], np.int32)
        center, half = np.concatenate([center, oc]), np.concatenate([half, oh])
        category = np.concatenate([category, ocat])
        color = np.concatenate([color, C.CATEGORY_COLORS[ocat]])
    return {
        "center": center.astype(np.float32),
        "half": half.astype(np.float32),
        "category": category.astype(np.int32),
        "color": color.astype(np.float32),
    }


def compile_bank(
    rooms: Sequence[Room],
    max_boxes: int | None = None,
    max_cells: tuple[int, int] | None = None,
    *,
    max_targets: int = DEFAULT_MAX_TARGETS,
    max_goals: int = DEFAULT_MAX_GOALS,
    options: GridOptions | None = None,
) -> SceneBank:
    """Compile rooms into one padded `SceneBank`.

    Args:
      rooms: `schema.Room`s (e.g. `ithor.load_ithor("all")`).
      max_boxes: K, boxes per scene incl. the 6 structural ones (default: the largest room's).
      max_cells: (H, W) padded grid (default: the largest rows / cols among `rooms`).
      max_targets: T target slots; max_goals: G goal poses per target.
      options: `grid.GridOptions` (agent radius/height, n_headings, goal rules).
    Returns:
      `SceneBank` with N = len(rooms), names = room ids. Raises ValueError if a room does not
      fit `max_boxes` / `max_cells`.
    """
    opts = options or GridOptions()
    if not rooms:
        raise ValueError("compile_bank needs at least one room")
    per_room = [room_boxes(r) for r in rooms]
    shapes = np.array([room_grid_shape(r) for r in rooms], np.int32)
    k = max(len(b["center"]) for b in per_room) if max_boxes is None else int(max_boxes)
    hw = tuple(shapes.max(0)) if max_cells is None else tuple(int(v) for v in max_cells)
    for r, b, s in zip(rooms, per_room, shapes, strict=True):
        if len(b["center"]) > k:
            raise ValueError(f"{r.id}: {len(b['center'])} boxes exceed max_boxes={k}")
        if s[0] > hw[0] or s[1] > hw[1]:
            raise ValueError(f"{r.id}: grid {tuple(s)} exceeds max_cells={hw}")
    n = len(rooms)
    center = np.zeros((n, k, 3), np.float32)
    half = np.zeros((n, k, 3), np.float32)
    color = np.zeros((n, k, 3), np.float32)
    category = np.full((n, k), -1, np.int32)
    valid = np.zeros((n, k), bool)
    for i, b in enumerate(per_room):
        m = len(b["center"])
        center[i, :m], half[i, :m], color[i, :m] = b["center"], b["half"], b["color"]
        category[i, :m], valid[i, :m] = b["category"], True
    origin = np.array([r.floor[:2] for r in rooms], np.float32)
    room_type = np.array([ROOM_TYPES.index(r.room_type) for r in rooms], np.int32)
    wall_height = np.array([r.wall_height for r in rooms], np.float32)
    return derive_bank(
        center,
        half,
        category,
        color,
        valid,
        origin,
        shapes,
        room_type,
        wall_height,
        grid_hw=hw,
        max_targets=max_targets,
        max_goals=max_goals,
        options=opts,
        names=tuple(r.id for r in rooms),
    )


def derive_bank(
    center,
    half,
    category,
    color,
    valid,
    origin,
    shape,
    room_type,
    wall_height,
    *,
    grid_hw,
    max_targets,
    max_goals,
    options,
    names=(),
    batch_size=None,
) -> SceneBank:
    """Assemble a `SceneBank` from padded box arrays ``[N, K, ...]`` via `grid.compile_scene`.

    Traceable (usable inside jit); `compile_bank` and `procedural` share it. `batch_size`
    compiles that many scenes at a time (`lax.map`), bounding memory for large N.
    """
    fn = _scene_compiler(
        tuple(int(x) for x in grid_hw), int(max_targets), int(max_goals), options, batch_size
    )
    out = fn(center, half, category, valid, origin, shape, room_type)
    return SceneBank(
        **out,  # compile_scene's derived arrays: free, box_blocks, the targets and goal poses
        origin=jnp.asarray(origin, jnp.float32),
        shape=jnp.asarray(shape, jnp.int32),
        box_center=jnp.asarray(center, jnp.float32),
        box_half=jnp.asarray(half, jnp.float32),
        box_category=jnp.asarray(category, jnp.int32),
        box_color=jnp.asarray(color, jnp.float32),
        box_valid=jnp.asarray(valid, bool),
        room_type=jnp.asarray(room_type, jnp.int32),
        wall_height=jnp.asarray(wall_height, jnp.float32),
        scene_names=tuple(names),
        n_headings=options.n_headings,
    )


@functools.lru_cache(maxsize=64)
def _scene_compiler(grid_hw, max_targets, max_goals, options, batch_size):
    """The jitted `compile_scene` over N scenes, one per static setting, so that every bank of
    the same shapes reuses one trace (a bank's compile was traced anew at every call)."""

    def one(args):
        return compile_scene(
            *args, grid_hw=grid_hw, max_targets=max_targets, max_goals=max_goals, opts=options
        )

    if batch_size is None:
        return jax.jit(jax.vmap(lambda *a: one(a)))
    return jax.jit(lambda *a: jax.lax.map(one, a, batch_size=batch_size))


def pad_bank(
    bank: SceneBank, grid_hw=None, max_boxes=None, max_targets=None, max_goals=None
) -> SceneBank:
    """`bank` padded (never cropped) to larger H, W, K, T, G, so two banks can be concatenated."""
    h, w = bank.grid_shape if grid_hw is None else grid_hw
    k = bank.max_boxes if max_boxes is None else max_boxes
    t = bank.max_targets if max_targets is None else max_targets
    g = bank.goal_pose.shape[2] if max_goals is None else max_goals
    dh, dw = h - bank.grid_shape[0], w - bank.grid_shape[1]
    dk, dt, dg = k - bank.max_boxes, t - bank.max_targets, g - bank.goal_pose.shape[2]
    if min(dh, dw, dk, dt, dg) < 0:
        raise ValueError("pad_bank only grows shapes; got a smaller target shape")

    def p(a, widths, value=0):
        a = jnp.asarray(a)
        return jnp.pad(
            a, [(0, 0)] + widths + [(0, 0)] * (a.ndim - 1 - len(widths)), constant_values=value
        )

    return bank.replace(
        free=p(bank.free, [(0, dh), (0, dw)], False),
        box_center=p(bank.box_center, [(0, dk)]),
        box_half=p(bank.box_half, [(0, dk)]),
        box_category=p(bank.box_category, [(0, dk)], -1),
        box_color=p(bank.box_color, [(0, dk)]),
        box_valid=p(bank.box_valid, [(0, dk)], False),
        box_blocks=p(bank.box_blocks, [(0, dk)], False),
        target_id=p(bank.target_id, [(0, dt)], -1),
        target_category=p(bank.target_category, [(0, dt)], -1),
        target_box=p(bank.target_box, [(0, dt)], -1),
        goal_pose=p(bank.goal_pose, [(0, dt), (0, dg)]),
        goal_valid=p(bank.goal_valid, [(0, dt), (0, dg)], False),
    )


def concat_banks(*banks: SceneBank) -> SceneBank:
    """Scenes of all `banks` in one bank, each padded to the largest shapes first."""
    if len({b.n_headings for b in banks}) != 1:
        raise ValueError("cannot concatenate banks with different n_headings")
    hw = tuple(max(b.grid_shape[i] for b in banks) for i in range(2))
    k = max(b.max_boxes for b in banks)
    t = max(b.max_targets for b in banks)
    g = max(b.goal_pose.shape[2] for b in banks)
    padded = [pad_bank(b, hw, k, t, g) for b in banks]
    names = sum((b.scene_names or ("",) * b.num_scenes for b in padded), ())
    padded = [b.replace(scene_names=()) for b in padded]
    out = jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs, axis=0), *padded)
    return out.replace(scene_names=tuple(names))
