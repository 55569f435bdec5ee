"""Box lists -> occupancy grid, connected free region, target slots and goal poses, in jax.numpy.

Written once and shared: `compile.compile_bank` (the iTHOR rooms) and `procedural.sample_rooms`
(random rooms) both call `compile_scene` under `jax.vmap`, so a real and a procedural room go
through exactly the same rasteriser, component labelling and goal search.

Conventions (docs/interfaces.md): cell (row i, col j) has centre
``(origin[0] + (j + 0.5) * CELL_SIZE, origin[1] + (i + 0.5) * CELL_SIZE)``; heading h has yaw
``h * 2 pi / n_headings`` counter-clockwise from +x.

* Blocking: walls, and objects that are not wall-hung (`categories.WALL_HUNG`) and whose bottom
  is below `agent_height` (so wall cabinets, shelves and TVs above head height do not block).
  Floor and ceiling slabs never block.
* Free cell: inside the room's `shape` and the agent's disc (radius `agent_radius`, centred on
  the cell centre) misses every blocking box's footprint (x, y). Only the largest 4-connected
  free component is kept (ties: the one holding the lowest cell index), so every free cell is
  reachable from every other.
* Target slots: the room type's four NeoNav targets, then the cross-scene ones (Fridge, Table,
  Sofa) not already listed, keeping those with at least one valid box of a matching category.
* Target box: of the boxes matching a target, the one whose footprint is closest to a free cell.
* Goal pose: a free cell and heading whose 90 degree (`fov_deg`) view holds the target box's
  centre, at least `min_goal_dist` from it; ranked by (distance from the cell centre to the
  box footprint + 0.25 m per radian off-axis); the best `max_goals` are kept and marked valid
  when within `max_goal_dist` of the box. If none is that close, the best one is still marked
  valid, so every target present has a reachable goal pose. Occlusion is not checked.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from neonav_jax.scenes import categories as C
from neonav_jax.scenes.bank import CELL_SIZE, ROOM_TYPES

__all__ = [
    "GridOptions",
    "target_order_table",
    "blocking_mask",
    "occupancy",
    "largest_component",
    "select_targets",
    "goal_poses",
    "compile_scene",
]


@dataclasses.dataclass(frozen=True)
class GridOptions:
    """Static options of the grid compilation (hashable: safe as a jit static argument).

    Attributes:
      agent_radius: metres; the agent's footprint disc. 0.2 m gives one connected free region
        per iTHOR room with sensible free areas (docs/scenes.md).
      agent_height: metres; objects whose bottom is at or above this do not block (1.2 m:
        counter tops at 0.9-1.1 m block, wall cabinets from about 1.25 m up do not).
      n_headings: 4 (90 degree turns) or 8 (45 degree turns).
      fov_deg: horizontal field of view used to decide that a pose faces its target.
      max_goal_dist: metres from the cell centre to the target's footprint for a goal pose.
      min_goal_dist: metres; the cell centre must be at least this far from the target centre.
    """

    agent_radius: float = 0.2
    agent_height: float = 1.2
    n_headings: int = 4
    fov_deg: float = 90.0
    max_goal_dist: float = 1.0
    min_goal_dist: float = 0.3

    def __post_init__(self):
        if self.n_headings not in (4, 8):
            raise ValueError(f"n_headings must be 4 or 8, got {self.n_headings}")
        if not 0.0 <= self.agent_radius < 2.0:
            raise ValueError(f"agent_radius must be in [0, 2) m, got {self.agent_radius}")
        if self.agent_height <= 0:
            raise ValueError(f"agent_height must be positive, got {self.agent_height}")


def target_order_table() -> np.ndarray:
    """``[4, 7] int32``: per room type the candidate target ids in slot order, -1 padded."""
    rows = []
    for rtype in ROOM_TYPES:
        names = list(C.TARGETS_BY_ROOM_TYPE[rtype])
        names += [t for t in C.CROSS_SCENE_TARGETS if t not in names]
        rows.append([C.TARGETS.index(n) for n in names])
    width = max(len(r) for r in rows)
    return np.array([r + [-1] * (width - len(r)) for r in rows], dtype=np.int32)


_WALL_HUNG = np.array([c in C.WALL_HUNG for c in C.CATEGORIES], dtype=bool)
_MEMBERSHIP = C.target_membership()
_TARGET_ORDER = target_order_table()


def blocking_mask(box_center, box_half, box_category, box_valid, agent_height: float):
    """``[K] bool``: the boxes that block the agent (walls; low, non-wall-hung objects)."""
    cat = jnp.clip(box_category, 0, len(C.CATEGORIES) - 1)
    bottom = box_center[:, 2] - box_half[:, 2]
    is_object = box_category > C.CEILING_ID
    obj_blocks = is_object & ~jnp.asarray(_WALL_HUNG)[cat] & (bottom < agent_height)
    return box_valid & ((box_category == C.WALL_ID) | obj_blocks)


def _cell_centres(origin, grid_hw):
    h, w = grid_hw
    cx = origin[0] + (jnp.arange(w, dtype=jnp.float32) + 0.5) * CELL_SIZE  # [W]
    cy = origin[1] + (jnp.arange(h, dtype=jnp.float32) + 0.5) * CELL_SIZE  # [H]
    return cx, cy


def _rect_dist2(cx, cy, center, half):
    """``[K, H, W]`` squared distance from each cell centre to each box footprint."""
    dx = jnp.maximum(jnp.abs(cx[None, :] - center[:, None, 0]) - half[:, None, 0], 0.0)  # [K,W]
    dy = jnp.maximum(jnp.abs(cy[None, :] - center[:, None, 1]) - half[:, None, 1], 0.0)  # [K,H]
    return dy[:, :, None] ** 2 + dx[:, None, :] ** 2


def occupancy(box_center, box_half, blocks, origin, shape, *, grid_hw, agent_radius):
    """``[H, W] bool`` cells inside `shape` whose agent disc misses every blocking box.

    Args:
      box_center, box_half: ``[K, 3] float32``. blocks: ``[K] bool``.
      origin: ``[2] float32`` floor min corner. shape: ``[2] int32`` rows, cols in use.
      grid_hw: static padded ``(H, W)``. agent_radius: metres.
    """
    h, w = grid_hw
    cx, cy = _cell_centres(origin, grid_hw)
    d2 = _rect_dist2(cx, cy, box_center, box_half)
    hit = jnp.any((d2 < agent_radius**2) & blocks[:, None, None], axis=0)
    inside = (jnp.arange(h) < shape[0])[:, None] & (jnp.arange(w) < shape[1])[None, :]
    return inside & ~hit


def largest_component(free):
    """``[H, W] bool``: the largest 4-connected component of `free` (all False if none).

    Min-label propagation with pointer jumping in a `lax.while_loop`; vmap-able.
    """
    h, w = free.shape
    big = h * w
    lab0 = jnp.where(free, jnp.arange(big, dtype=jnp.int32).reshape(h, w), big)

    def relax(lab):
        pad = jnp.pad(lab, 1, constant_values=big)
        m = jnp.minimum(
            jnp.minimum(pad[:-2, 1:-1], pad[2:, 1:-1]), jnp.minimum(pad[1:-1, :-2], pad[1:-1, 2:])
        )
        lab = jnp.where(free, jnp.minimum(lab, m), big)
        flat = jnp.concatenate([lab.ravel(), jnp.array([big], jnp.int32)])
        return flat[lab]  # pointer jump: a label is a cell of the same component

    def body(state):
        lab, _ = state
        new = relax(relax(lab))
        return new, jnp.any(new != lab)

    lab, _ = jax.lax.while_loop(lambda s: s[1], body, (lab0, jnp.array(True)))
    counts = jnp.zeros(big + 1, jnp.int32).at[lab.ravel()].add(1).at[big].set(0)
    best = jnp.argmax(counts)
    return free & (lab == best)


def select_targets(box_category, box_valid, room_type, max_targets: int):
    """``[T] int32`` target ids present in the room, in slot order, -1 padded.

    Args:
      box_category: ``[K] int32``; box_valid: ``[K] bool``; room_type: ``[] int32``.
    """
    order = jnp.asarray(_TARGET_ORDER)[room_type]  # [7]
    cat = jnp.clip(box_category, 0, len(C.CATEGORIES) - 1)
    member = jnp.asarray(_MEMBERSHIP)[jnp.clip(order, 0)][:, cat]  # [7, K]
    present = (order >= 0) & jnp.any(member & box_valid[None, :], axis=1)
    rank = jnp.cumsum(present) - 1
    slots = jnp.full((max_targets,), -1, jnp.int32)
    dest = jnp.where(present & (rank < max_targets), rank, max_targets)  # overflow dropped
    return slots.at[dest].set(order, mode="drop")


def goal_poses(
    free,
    origin,
    box_center,
    box_half,
    box_category,
    box_valid,
    target_ids,
    *,
    opts: GridOptions,
    max_goals: int,
):
    """Target boxes and goal poses for one scene (see the module docstring for the rules).

    Returns:
      target_box ``[T] int32`` (-1 padding), goal_pose ``[T, G, 3] int32`` (row, col, heading),
      goal_valid ``[T, G] bool``.
    """
    h, w = free.shape
    cx, cy = _cell_centres(origin, (h, w))
    cat = jnp.clip(box_category, 0, len(C.CATEGORIES) - 1)
    has_t = target_ids >= 0
    cand = jnp.asarray(_MEMBERSHIP)[jnp.clip(target_ids, 0)][:, cat] & box_valid[None, :]
    cand = cand & has_t[:, None]  # [T, K]
    d2 = _rect_dist2(cx, cy, box_center, box_half)  # [K, H, W]
    d_free = jnp.min(jnp.where(free[None], d2, jnp.inf), axis=(1, 2))  # [K]
    tb = jnp.argmin(jnp.where(cand, d_free[None, :], jnp.inf), axis=1)  # [T]
    target_box = jnp.where(has_t & jnp.any(cand, axis=1), tb, -1).astype(jnp.int32)

    c = box_center[tb]  # [T, 3]
    vx = c[:, None, None, 0] - cx[None, None, :]  # [T, 1, W]
    vy = c[:, None, None, 1] - cy[None, :, None]  # [T, H, 1]
    vx, vy = jnp.broadcast_arrays(vx, vy)  # [T, H, W]
    d_center = jnp.hypot(vx, vy)
    d_box = jnp.sqrt(d2[tb])  # [T, H, W]
    yaw = jnp.arange(opts.n_headings) * (2 * math.pi / opts.n_headings)
    off = jnp.arctan2(vy, vx)[..., None] - yaw  # [T, H, W, nh]
    off = jnp.abs((off + math.pi) % (2 * math.pi) - math.pi)
    ok = (
        free[None, :, :, None]
        & (off <= math.radians(opts.fov_deg) / 2 + 1e-6)
        & (d_center >= opts.min_goal_dist)[..., None]
        & (target_box >= 0)[:, None, None, None]
    )
    score = jnp.where(ok, d_box[..., None] + 0.25 * off, jnp.inf).reshape(len(target_ids), -1)
    neg, idx = jax.lax.top_k(-score, max_goals)  # [T, G] best first
    found = jnp.isfinite(neg)
    row = idx // (w * opts.n_headings)
    col = (idx // opts.n_headings) % w
    head = idx % opts.n_headings
    close = jnp.take_along_axis(d_box.reshape(len(target_ids), -1), row * w + col, axis=1)
    valid = found & (close <= opts.max_goal_dist)
    first = jnp.arange(max_goals) == 0
    valid = valid | (found & first[None, :] & ~jnp.any(valid, axis=1, keepdims=True))
    pose = jnp.stack([row, col, head], axis=-1).astype(jnp.int32)
    pose = jnp.where(valid[..., None], pose, 0)
    return target_box, pose, valid


def compile_scene(
    box_center,
    box_half,
    box_category,
    box_valid,
    origin,
    shape,
    room_type,
    *,
    grid_hw: tuple[int, int],
    max_targets: int,
    max_goals: int,
    opts: GridOptions,
):
    """One scene's derived arrays from its padded boxes (vmap over scenes outside).

    Args:
      box_center, box_half: ``[K, 3] float32``; box_category ``[K] int32``; box_valid
      ``[K] bool``; origin ``[2] float32``; shape ``[2] int32``; room_type ``[] int32``.
    Returns:
      dict with free ``[H, W] bool``, box_blocks ``[K] bool``, target_id / target_category /
      target_box ``[T] int32``, goal_pose ``[T, G, 3] int32``, goal_valid ``[T, G] bool``.
    """
    blocks = blocking_mask(box_center, box_half, box_category, box_valid, opts.agent_height)
    free = occupancy(
        box_center, box_half, blocks, origin, shape, grid_hw=grid_hw, agent_radius=opts.agent_radius
    )
    free = largest_component(free)
    tid = select_targets(box_category, box_valid, room_type, max_targets)
    tbox, pose, valid = goal_poses(
        free,
        origin,
        box_center,
        box_half,
        box_category,
        box_valid,
        tid,
        opts=opts,
        max_goals=max_goals,
    )
    tcat = jnp.where(tbox >= 0, box_category[jnp.clip(tbox, 0)], -1)
    tid = jnp.where(tbox >= 0, tid, -1)
    return {
        "free": free,
        "box_blocks": blocks,
        "target_id": tid,
        "target_category": tcat,
        "target_box": tbox,
        "goal_pose": pose,
        "goal_valid": valid,
    }
