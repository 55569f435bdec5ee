"""The world's state, options and dynamics: actions, transitions on the grid, collisions.

Conventions (docs/interfaces.md): cell (row i, col j), heading h in [0, n_headings) with yaw
h * 2*pi / n_headings counter-clockwise from +x; +x is col + 1 and +y is row + 1. The seven
actions are NeoNav's, in the order of `ACTIONS`. Moves are one cell (0.25 m) relative to the
heading; with 8 headings a diagonal heading moves diagonally, and a diagonal move needs both cells
beside the corner to be free as well (no cutting through a wall's corner). A blocked move leaves
the agent in place and counts as a collision.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

__all__ = [
    "ACTIONS",
    "NUM_ACTIONS",
    "MOVE_AHEAD",
    "MOVE_BACK",
    "MOVE_LEFT",
    "MOVE_RIGHT",
    "ROTATE_LEFT",
    "ROTATE_RIGHT",
    "STOP",
    "GOAL_MODES",
    "EnvConfig",
    "EnvParams",
    "EnvState",
    "Episodes",
    "move_offsets",
    "transition",
    "pose_xy_yaw",
    "convert_heading",
]

ACTIONS = ("MoveAhead", "MoveBack", "MoveLeft", "MoveRight", "RotateLeft", "RotateRight", "Stop")
NUM_ACTIONS = len(ACTIONS)
MOVE_AHEAD, MOVE_BACK, MOVE_LEFT, MOVE_RIGHT, ROTATE_LEFT, ROTATE_RIGHT, STOP = range(NUM_ACTIONS)
GOAL_MODES = ("pose", "object")


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Static options: they change shapes, code paths or the cached expert fields.

    Attributes:
      renderer: "fused" (pure-JAX ray-box kernel, the fast path) or "mjx" (mujoco.mjx.ray).
      image_size: S, the side of the square egocentric images.
      n_headings: 4 (90 degree turns) or 8 (45 degree turns, diagonal moves).
      goal_mode: what the episode's goal is. "pose" (image-goal navigation as Zhu et al. and
        NeoNav define it): the displayed goal pose (`EnvState.goal`, whose view is `goal_rgb`);
        success is within `success_distance` of it with the heading within tolerance of its
        heading, and the expert, `shortest` and the geodesic distance head for it alone.
        "object": the any-pose object-goal reading, the previous behaviour: success near any
        valid goal pose of the target (the view still shows one of them), the expert heads for
        the nearest.
      success_distance: metres between the agent's cell centre and a goal pose's cell centre
        within which stopping succeeds (NeoNav: about 0.5 m).
      heading_tolerance_deg: stopping succeeds when the heading differs from the goal pose's by
        strictly less than this many degrees (NeoNav: "within 90 degrees"; with 4 headings that is
        the goal heading itself, with 8 also its two neighbours).
      success_on_arrival: the no-stop variant: entering the success region ends the episode as a
        success (Stop still ends an episode, as a failure outside the region).
      scene_ids: scenes that reset draws from (None: every scene of the bank).
      distance_dtype: dtype of the cached distance fields ("int16" or "int32").
    """

    renderer: Literal["fused", "mjx"] = "fused"
    image_size: int = 64
    n_headings: int = 4
    goal_mode: Literal["pose", "object"] = "pose"
    success_distance: float = 0.5
    heading_tolerance_deg: float = 90.0
    success_on_arrival: bool = False
    scene_ids: tuple[int, ...] | None = None
    distance_dtype: Literal["int16", "int32"] = "int16"

    def validate(self) -> None:
        if self.renderer not in ("fused", "mjx"):
            raise ValueError(f"EnvConfig.renderer must be 'fused' or 'mjx'; got {self.renderer!r}")
        if not isinstance(self.image_size, int) or self.image_size <= 0:
            raise ValueError(
                f"EnvConfig.image_size must be a positive int; got {self.image_size!r}"
            )
        if self.n_headings not in (4, 8):
            raise ValueError(f"EnvConfig.n_headings must be 4 or 8; got {self.n_headings!r}")
        if self.goal_mode not in GOAL_MODES:
            raise ValueError(
                f"EnvConfig.goal_mode must be one of {', '.join(map(repr, GOAL_MODES))}; "
                f"got {self.goal_mode!r}"
            )
        if not self.success_distance >= 0:
            raise ValueError(
                f"EnvConfig.success_distance must be >= 0 metres; got {self.success_distance!r}"
            )
        if not self.heading_tolerance_deg > 0:
            raise ValueError(
                "EnvConfig.heading_tolerance_deg must be > 0 (the goal heading itself is always "
                f"accepted); got {self.heading_tolerance_deg!r}"
            )
        if self.distance_dtype not in ("int16", "int32"):
            raise ValueError(
                f"EnvConfig.distance_dtype must be 'int16' or 'int32'; got {self.distance_dtype!r}"
            )


@struct.dataclass
class EnvParams:
    """Numeric options, vmappable (randomise one by vmapping over a batch of params).

    Attributes:
      max_steps: episode limit in actions (100; 1000 for the paper's Table 4).
      reward_success, reward_step, reward_collision: RL rewards (+10, -0.01, -0.1).
      camera_height: metres above the floor.
      fov_deg: horizontal (= vertical) field of view in degrees.
      max_depth: depth reported where a ray hits nothing (metres).
      min_start_distance, max_start_distance: bounds (in actions, inclusive) on the geodesic
        distance of a start state drawn by reset; if no state fits, any reachable state that is
        not already a success state is drawn.
    """

    max_steps: int = 100
    reward_success: float = 10.0
    reward_step: float = -0.01
    reward_collision: float = -0.1
    camera_height: float = 1.5
    fov_deg: float = 90.0
    max_depth: float = 10.0
    min_start_distance: int = 1
    max_start_distance: int = 1_000_000


@struct.dataclass
class EnvState:
    """One environment's state (add a leading batch axis by vmapping).

    Attributes:
      scene, target: int32 scene id and target slot.
      goal: int32 index of the goal pose whose view is `goal_rgb` (with goal_mode "pose" the
        episode's goal: success, expert and `shortest` refer to it alone).
      pos: ``[2] int32`` (row, col); heading: int32.
      time: int32 actions taken so far in this episode.
      prev_action: int32, -1 at episode start.
      collisions: int32 blocked moves so far; ret: float32 return so far.
      shortest: int32 geodesic distance (actions, without Stop) of the start state.
      start: ``[3] int32`` start (row, col, heading).
      goal_rgb: ``[S, S, 3] uint8`` the goal view, rendered once at reset.
      done: bool, the episode has ended (terminated or truncated).
    """

    scene: jax.Array
    target: jax.Array
    goal: jax.Array
    pos: jax.Array
    heading: jax.Array
    time: jax.Array
    prev_action: jax.Array
    collisions: jax.Array
    ret: jax.Array
    shortest: jax.Array
    start: jax.Array
    goal_rgb: jax.Array
    done: jax.Array


@struct.dataclass
class Episodes:
    """Given episodes, leading axis E (one episode without it): what a reset draws, fixed
    (`NavEnv.episode_state`, ``reset_to``; `neonav_jax.env.episodes` reads them from a file).

    Attributes:
      scene, target, goal: ``[E] int32`` scene id, target slot and goal slot (the goal pose
        whose view is shown: with goal_mode "pose" the episode's goal).
      start: ``[E, 3] int32`` the start (row, col, heading), heading in the env's headings.
    """

    scene: jax.Array
    target: jax.Array
    goal: jax.Array
    start: jax.Array

    @property
    def size(self) -> int:
        return int(self.scene.shape[0])

    @classmethod
    def of(cls, scene, target, goal, start) -> Episodes:
        i32 = lambda v: jnp.asarray(v, jnp.int32)
        return cls(scene=i32(scene), target=i32(target), goal=i32(goal), start=i32(start))


def move_offsets(n_headings: int) -> np.ndarray:
    """``[n_headings, 4, 2] int32`` (d_row, d_col) of MoveAhead/Back/Left/Right per heading."""
    out = np.zeros((n_headings, 4, 2), np.int32)
    for h in range(n_headings):
        yaw = 2 * np.pi * h / n_headings
        for a, turn in enumerate((0.0, np.pi, np.pi / 2, -np.pi / 2)):
            dx, dy = np.cos(yaw + turn), np.sin(yaw + turn)
            out[h, a] = (int(np.rint(dy)), int(np.rint(dx)))  # +y = row + 1, +x = col + 1
    return out


def _free_at(free: jax.Array, r: jax.Array, c: jax.Array) -> jax.Array:
    h, w = free.shape
    inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
    return inside & free[jnp.clip(r, 0, h - 1), jnp.clip(c, 0, w - 1)]


def can_move(free: jax.Array, r: jax.Array, c: jax.Array, dr: jax.Array, dc: jax.Array):
    """Whether a one-cell move by (dr, dc) from (r, c) is allowed (broadcasts)."""
    ok = _free_at(free, r + dr, c + dc)
    diagonal = (dr != 0) & (dc != 0)
    corners = _free_at(free, r + dr, c) & _free_at(free, r, c + dc)
    return ok & (~diagonal | corners)


def neighbourhood(cells: Callable, shape: tuple[int, int], pos: jax.Array, fill) -> jax.Array:
    """``[..., 3, 3]`` the cells around ``pos [2] int32`` (row, col) of a grid of ``shape =
    (H, W)``, `fill` where they fall outside it. ``cells(rows [3, 1], cols [1, 3])`` reads them
    (in range): a gather of nine cells where indexing the grid first would copy all of it per
    env under `vmap` (XLA materialised a [B, nh, H, W] field every training step).
    A one-cell move from ``pos`` stays inside, so `transition` on the window at (1, 1) is
    `transition` on the grid, shifted."""
    h, w = shape
    rows = pos[0] + jnp.arange(-1, 2, dtype=jnp.int32)[:, None]
    cols = pos[1] + jnp.arange(-1, 2, dtype=jnp.int32)[None, :]
    inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    got = cells(jnp.clip(rows, 0, h - 1), jnp.clip(cols, 0, w - 1))
    return jnp.where(inside, got, jnp.asarray(fill, got.dtype))


#: Where `pos` sits in its `neighbourhood`.
CENTRE = (1, 1)


def transition(
    free: jax.Array, pos: jax.Array, heading: jax.Array, action: jax.Array, n_headings: int
):
    """One action's effect on the pose.

    Args:
      free: ``[H, W] bool`` the scene's free cells.
      pos: ``[2] int32`` (row, col); heading: int32; action: int32 in [0, 7).

    Returns:
      ``(pos [2] int32, heading int32, collided bool)``; Stop and blocked moves keep the pose.
    """
    offsets = jnp.asarray(move_offsets(n_headings))
    is_move = action < 4
    d = offsets[heading, jnp.clip(action, 0, 3)]
    ok = can_move(free, pos[0], pos[1], d[0], d[1])
    moved = is_move & ok
    new_pos = jnp.where(moved, pos + d, pos)
    dh = jnp.where(action == ROTATE_LEFT, 1, jnp.where(action == ROTATE_RIGHT, -1, 0))
    new_heading = jnp.mod(heading + dh, n_headings).astype(jnp.int32)
    return new_pos.astype(jnp.int32), new_heading, is_move & ~ok


def pose_xy_yaw(
    origin: jax.Array, pos: jax.Array, heading: jax.Array, n_headings: int, cell_size: float
):
    """World (x, y) of a cell centre and the yaw of a heading: ``([2] f32, f32)``."""
    x = origin[0] + (pos[1].astype(jnp.float32) + 0.5) * cell_size
    y = origin[1] + (pos[0].astype(jnp.float32) + 0.5) * cell_size
    yaw = heading.astype(jnp.float32) * (2 * jnp.pi / n_headings)
    return jnp.stack([x, y]), yaw


def convert_heading(heading, from_headings: int, to_headings: int):
    """A heading counted in `from_headings` steps per turn, in `to_headings` steps (exact only
    when the yaw is representable; `NavEnv` checks the bank's goal headings at construction)."""
    if to_headings >= from_headings:
        return heading * (to_headings // from_headings)
    return heading // (from_headings // to_headings)
