"""The scene bank: every compiled room as one pytree of padded arrays, indexed by scene id.

One jit of the world serves every scene with no retrace, because all scenes share the padded
shapes below (N scenes, H x W cells, K boxes, T targets, G goal poses per target).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

__all__ = ["SceneBank", "CELL_SIZE", "ROOM_TYPES"]

CELL_SIZE = 0.25  # metres; AI2-THOR's gridSize
ROOM_TYPES = ("kitchen", "living_room", "bedroom", "bathroom")


@struct.dataclass
class SceneBank:
    """Padded arrays for N scenes (see docs/interfaces.md for the conventions).

    Attributes:
      free: ``[N, H, W] bool`` traversable cells (False outside the room and in padding).
      origin: ``[N, 2] float32`` floor min corner (x, y) in metres.
      shape: ``[N, 2] int32`` rows, cols in use.
      box_center: ``[N, K, 3] float32`` AABB centres (m, z up).
      box_half: ``[N, K, 3] float32`` AABB half sizes (m).
      box_category: ``[N, K] int32`` category ids (`scenes.categories`), -1 padding.
      box_color: ``[N, K, 3] float32`` RGB in [0, 1].
      box_valid: ``[N, K] bool``.
      box_blocks: ``[N, K] bool`` the box blocks the agent's footprint (walls, low objects).
      target_id: ``[N, T] int32`` index into `categories.TARGETS` of each slot, -1 padding.
      target_category: ``[N, T] int32`` category id of each slot's target box, -1 padding.
      target_box: ``[N, T] int32`` index of one box of that category (goal views), -1 padding.
      goal_pose: ``[N, T, G, 3] int32`` (row, col, heading) poses facing the target.
      goal_valid: ``[N, T, G] bool``.
      room_type: ``[N] int32`` index into `ROOM_TYPES`.
      wall_height: ``[N] float32`` metres.
      scene_names: static tuple of N scene ids (not a pytree leaf).
      n_headings: static int, the heading count `goal_pose` uses (4 or 8).

    Box order per scene: 0 floor slab, 1 ceiling, 2-5 walls (y_min, x_max, y_max, x_min
    sides), then the room's objects in their `Room.objects` order, then padding
    (`box_valid` False). `scenes.mjcf.to_mjcf` emits geoms in the same order.
    """

    free: jax.Array
    origin: jax.Array
    shape: jax.Array
    box_center: jax.Array
    box_half: jax.Array
    box_category: jax.Array
    box_color: jax.Array
    box_valid: jax.Array
    box_blocks: jax.Array
    target_id: jax.Array
    target_category: jax.Array
    target_box: jax.Array
    goal_pose: jax.Array
    goal_valid: jax.Array
    room_type: jax.Array
    wall_height: jax.Array
    scene_names: tuple[str, ...] = struct.field(pytree_node=False, default=())
    n_headings: int = struct.field(pytree_node=False, default=4)

    @property
    def num_scenes(self) -> int:
        return int(self.free.shape[0])

    @property
    def grid_shape(self) -> tuple[int, int]:
        return int(self.free.shape[1]), int(self.free.shape[2])

    @property
    def max_boxes(self) -> int:
        return int(self.box_center.shape[1])

    @property
    def max_targets(self) -> int:
        return int(self.target_category.shape[1])

    def scene_arrays(self, index: int) -> dict[str, np.ndarray]:
        """Scene `index`'s arrays as numpy, by field name (every pytree field: the static
        `scene_names` and `n_headings` aside)."""
        return {
            f.name: np.asarray(getattr(self, f.name)[index])
            for f in dataclasses.fields(self)
            if f.metadata.get("pytree_node", True)
        }

    def take(self, ids) -> SceneBank:
        """The sub-bank of scenes `ids` (a sequence of ints), names kept in step."""
        ids = np.asarray(ids, dtype=np.int64)
        if ids.ndim != 1 or (ids.size and (ids.min() < 0 or ids.max() >= self.num_scenes)):
            raise IndexError(f"scene ids must be 1-D in [0, {self.num_scenes}); got {ids.tolist()}")
        arrays = jax.tree_util.tree_map(lambda a: jnp.asarray(a)[ids], self)
        names = tuple(self.scene_names[i] for i in ids) if self.scene_names else ()
        return arrays.replace(scene_names=names)
