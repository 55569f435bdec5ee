"""The environment: `NavEnv` (gymnax-style reset/step, pure); its wrappers (`AutoReset`) are
in `wrappers` and re-exported here.

    env = NavEnv(bank, EnvConfig(renderer="fused"))
    params = env.default_params
    obs, state = env.reset(key, params)
    obs, state, reward, terminated, truncated, info = env.step(key, state, action, params)

Both functions are pure; jit and vmap them over keys (and params). Everything that costs more
than a lookup (validation, the expert's distance fields) happens once, in the constructor.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from neonav_jax.env import core, expert, render, render_cache
from neonav_jax.env.core import EnvConfig, EnvParams, EnvState, Episodes
from neonav_jax.env.wrappers import AutoReset, Wrapper, check_goal_views
from neonav_jax.scenes.bank import CELL_SIZE, SceneBank

__all__ = [
    "NavEnv",
    "AutoReset",
    "Wrapper",
    "check_goal_views",
    "EnvConfig",
    "EnvParams",
    "EnvState",
    "Episodes",
    "start_line_counts",
    "uniform_cell",
    "uniform_cell_of",
]


def _scene_name(bank: SceneBank, n: int) -> str:
    return bank.scene_names[n] if bank.scene_names else f"scene {n}"


def validate_bank(bank: SceneBank, n_headings: int) -> None:
    """Raise ValueError for goals the world cannot use (in a wall, off the grid, bad heading)."""
    free = np.asarray(bank.free)
    pose = np.asarray(bank.goal_pose)
    valid = np.asarray(bank.goal_valid)
    cat = np.asarray(bank.target_category)
    n, h, w = free.shape
    for s, t, g in zip(*np.nonzero(valid), strict=True):
        r, c, hd = (int(v) for v in pose[s, t, g])
        where = f"{_scene_name(bank, s)} target slot {t} goal {g} at (row {r}, col {c})"
        if cat[s, t] < 0:
            raise ValueError(f"{where}: a valid goal pose on a padding target slot")
        if not (0 <= r < h and 0 <= c < w):
            raise ValueError(f"{where}: the goal pose lies outside the {h}x{w} grid")
        if not (0 <= hd < bank.n_headings):
            raise ValueError(f"{where}: goal heading {hd} not in [0, {bank.n_headings})")
        if (hd * n_headings) % bank.n_headings:
            raise ValueError(
                f"{where}: goal heading {hd} of {bank.n_headings} has no equivalent among "
                f"EnvConfig.n_headings={n_headings} headings"
            )
        if not free[s, r, c]:
            raise ValueError(f"{where}: the goal pose lies in a wall or object (cell not free)")


def uniform_cell(key: jax.Array, mask: jax.Array) -> jax.Array:
    """A uniform draw among the True entries of ``mask [L, W] bool`` (at least one), as the
    flat index ``line * W + column`` (int32).

    Two levels: a line weighted by its count of True entries, then a column among that
    line's, so ``P(line, col) = (n_line / n) * (1 / n_line) = 1 / n``, the distribution of
    one categorical over all ``L * W`` entries from ``L + W`` random numbers instead of
    ``L * W`` (a start draw over 4 headings x a room's cells took 7,396 a reset).
    """
    return uniform_cell_of(key, mask.sum(-1), lambda line: mask[line])


def uniform_cell_of(key: jax.Array, counts: jax.Array, line_mask) -> jax.Array:
    """`uniform_cell` from the per-line counts ``[L] int32`` and ``line_mask(line) -> [W]
    bool`` (one line of the mask), for callers that know the counts without the mask: the
    same random numbers, so the same draw."""
    k_line, k_col = jax.random.split(key)
    line = jax.random.categorical(k_line, jnp.where(counts > 0, jnp.log(counts), -jnp.inf))
    row = line_mask(line)
    col = jax.random.categorical(k_col, jnp.where(row, 0.0, -jnp.inf))
    return (line * row.shape[0] + col).astype(jnp.int32)


def start_line_counts(dist: np.ndarray, unreachable: int) -> np.ndarray:
    """``[N, T, G', nh * H, D + 2]`` uint8/int16 where entry ``[..., line, k]`` counts the
    cells of `line` (a heading and row of an episode's field) whose finite distance is below
    k, D the largest finite distance: a start draw then reads the count of cells in a
    distance window from two entries a line instead of scanning the ``nh * H * W`` field."""
    *lead, nh, h, w = dist.shape
    d = dist.reshape(-1, nh * h, w)
    top = int(d[d != unreachable].max(initial=0))
    dtype = np.uint8 if w <= np.iinfo(np.uint8).max else np.int16
    out = np.zeros((d.shape[0], nh * h, top + 2), dtype)
    for i in range(d.shape[0]):  # one field at a time: a bincount per line, then cumulative
        f = d[i].astype(np.int64)
        lines = np.broadcast_to(np.arange(nh * h)[:, None], f.shape)
        ok = f != unreachable
        hist = np.zeros((nh * h, top + 1), np.int64)
        np.add.at(hist, (lines[ok], f[ok]), 1)
        out[i, :, 1:] = np.cumsum(hist, -1)
    return out.reshape(*lead, nh * h, top + 2)


class NavEnv:
    """The batched navigation world over a `SceneBank`.

    Args:
      bank: the scenes (see docs/interfaces.md).
      config: static options (`EnvConfig`), validated here.

    Attributes:
      dist: ``[N, T, G', n_headings, H, W]`` int16/int32 expert distance fields
        (`expert.sentinel(dtype)` where unreachable): G' = G with goal_mode "pose" (one field
        per goal pose, invalid slots all unreachable), 1 with "object" (one per target). Read
        an episode's field with `field(state)` (`expert.goal_field`).
      goal_ok: ``[N, T, G] bool`` goal poses that reset may draw (valid, and at least one
        state outside their success region reaches it; in object mode: outside the target's).
      target_ok: ``[N, T] bool`` target slots that reset may draw (any goal pose ok).
      metres: None with 4 headings (`geodesic_metres` reads `dist`), else ``[N, T, G', H, W]
        float32`` geodesic metres (`expert.metre_fields`).
      scene_pool: ``[P] int32`` the scenes reset draws from.
    """

    def __init__(self, bank: SceneBank, config: EnvConfig | None = None):
        config = EnvConfig() if config is None else config
        config.validate()
        validate_bank(bank, config.n_headings)
        bank = jax.tree_util.tree_map(jnp.asarray, bank)
        self.bank = bank
        self.config = config
        self.n_headings = config.n_headings
        self.image_size = config.image_size
        ids = range(bank.num_scenes) if config.scene_ids is None else config.scene_ids
        ids = np.asarray(list(ids), dtype=np.int64)
        if ids.size == 0 or ids.ndim != 1 or ids.min() < 0 or ids.max() >= bank.num_scenes:
            raise ValueError(
                f"EnvConfig.scene_ids must be a non-empty list of ids in [0, {bank.num_scenes});"
                f" got {config.scene_ids!r}"
            )
        self.dist = expert.distance_fields(
            bank,
            config.n_headings,
            float(config.success_distance),
            float(config.heading_tolerance_deg),
            config.distance_dtype,
            config.goal_mode,
        )
        self.unreachable = expert.sentinel(config.distance_dtype)
        # Metres read off `dist` with 4 headings; with 8 (diagonal moves) fields of their own.
        self.metres = (
            None
            if config.n_headings == 4
            else expert.metre_fields(
                bank,
                config.n_headings,
                float(config.success_distance),
                float(config.heading_tolerance_deg),
                config.goal_mode,
            )
        )
        d = np.asarray(self.dist)
        finite = d != self.unreachable
        if int(d[finite].max(initial=0)) >= self.unreachable - 1:
            raise ValueError("distances overflow int16: use EnvConfig(distance_dtype='int32')")
        startable = (finite & (d > 0)).reshape(*d.shape[:3], -1).any(-1)  # [N, T, G']
        real = np.asarray(bank.target_category) >= 0
        goal_ok = np.asarray(bank.goal_valid) & startable & real[..., None]
        target_ok = goal_ok.any(-1)
        pool = ids[target_ok[ids].any(-1)]
        if pool.size == 0:
            raise ValueError("no scene in EnvConfig.scene_ids has a target that reset can draw")
        # The start draw's per-line counts by distance: about `dist`'s bytes again (56 MiB for
        # the 80 training rooms); the frozen training step at 256 envs 17.6 -> 15.0 ms.
        self.line_counts = jnp.asarray(start_line_counts(d, self.unreachable))
        self.goal_ok = jnp.asarray(goal_ok)
        self.target_ok = jnp.asarray(target_ok)
        self.scene_pool = jnp.asarray(pool, dtype=jnp.int32)
        if config.renderer == "mjx":
            render.mjx_template(bank.max_boxes)  # fail here, not inside jit, if MJX cannot

    # ----------------------------------------------------------------------------- params
    @property
    def default_params(self) -> EnvParams:
        return EnvParams()

    @property
    def num_actions(self) -> int:
        return core.NUM_ACTIONS

    # ---------------------------------------------------------------------------- render
    def render_pose(self, scene: jax.Array, pos: jax.Array, heading: jax.Array, params: EnvParams):
        """``(rgb [S,S,3] uint8, depth [S,S] f32, semantic [S,S] int32)`` at a pose."""
        b = self.bank
        center, half = b.box_center[scene], b.box_half[scene]
        color, valid = b.box_color[scene], b.box_valid[scene]
        xy, yaw = core.pose_xy_yaw(b.origin[scene], pos, heading, self.n_headings, CELL_SIZE)
        origin = jnp.concatenate([xy, jnp.asarray(params.camera_height, jnp.float32)[None]])
        dirs = render.camera_dirs(yaw, self.image_size, params.fov_deg)
        if self.config.renderer == "fused":
            t, ids = render.cast_fused(center, half, valid, origin, dirs)
        else:
            t, ids = render.cast_mjx(center, half, color, valid, origin, dirs)
        return render.shade(
            center,
            half,
            color,
            b.box_category[scene],
            origin,
            dirs,
            t,
            ids,
            self.image_size,
            params.max_depth,
        )

    def hit_ids(
        self,
        scene: jax.Array,
        pos: jax.Array,
        heading: jax.Array,
        params: EnvParams,
        renderer: str | None = None,
    ) -> jax.Array:
        """``[S*S] int32`` box index hit by each pixel's ray (-1: none), for either renderer."""
        b = self.bank
        xy, yaw = core.pose_xy_yaw(b.origin[scene], pos, heading, self.n_headings, CELL_SIZE)
        origin = jnp.concatenate([xy, jnp.asarray(params.camera_height, jnp.float32)[None]])
        dirs = render.camera_dirs(yaw, self.image_size, params.fov_deg)
        renderer = renderer or self.config.renderer
        if renderer == "fused":
            return render.cast_fused(
                b.box_center[scene], b.box_half[scene], b.box_valid[scene], origin, dirs
            )[1]
        return render.cast_mjx(
            b.box_center[scene],
            b.box_half[scene],
            b.box_color[scene],
            b.box_valid[scene],
            origin,
            dirs,
        )[1]

    def observe(self, state: EnvState, params: EnvParams) -> dict[str, jax.Array]:
        """obs dict: ``rgb [S,S,3] uint8``, ``depth [S,S] f32``, ``semantic [S,S] int32``,
        ``goal_rgb [S,S,3] uint8``."""
        rgb, depth, semantic = self.render_pose(state.scene, state.pos, state.heading, params)
        return {"rgb": rgb, "depth": depth, "semantic": semantic, "goal_rgb": state.goal_rgb}

    # ----------------------------------------------------------------------------- expert
    def field(self, state: EnvState) -> jax.Array:
        """``[nh, H, W]`` the expert's distance field of `state`'s episode: towards its goal
        pose (goal_mode "pose") or any goal pose of its target ("object")."""
        return expert.goal_field(self.dist, state.scene, state.target, state.goal)

    def optimal_actions(self, state: EnvState) -> jax.Array:
        """``[7] bool`` the expert's optimal actions at `state`."""
        return expert.optimal_actions(self.dist, state)

    def geodesic_distance(self, state: EnvState) -> jax.Array:
        """int32 actions (Stop excluded) into the success region; `self.unreachable` if none."""
        return expert.geodesic_distance(self.dist, state)

    def geodesic_metres(self, state: EnvState) -> jax.Array:
        """float32 geodesic distance in metres into the success region, moves only (turns are
        no distance; `expert.geodesic_metres`); `expert.UNREACHABLE_METRES` (-1) if none."""
        return expert.geodesic_metres(self.dist, state, self.metres)

    # ------------------------------------------------------------------------------ reset
    def reset_state(
        self, key: jax.Array, params: EnvParams, goal_rgb: jax.Array | None = None
    ) -> EnvState:
        """A fresh episode's state. Its `goal_rgb` is `goal_rgb` if given, else zeros (use
        `reset`, which renders it; `AutoReset` renders it for the selected state only)."""
        k_scene, k_target, k_goal, k_start = jax.random.split(key, 4)
        pool = self.scene_pool
        scene = pool[jax.random.randint(k_scene, (), 0, pool.shape[0])]
        neg = jnp.float32(-jnp.inf)
        target = jax.random.categorical(k_target, jnp.where(self.target_ok[scene], 0.0, neg))
        goal = jax.random.categorical(k_goal, jnp.where(self.goal_ok[scene, target], 0.0, neg))
        # A uniform draw over the states within the start-distance bounds (or, if none is,
        # over every reachable state outside the success region), as `uniform_cell` over the
        # field's [nh * H, W] mask, but read from `line_counts` and one line of the field.
        index = goal if self.dist.shape[2] > 1 else 0
        top = self.line_counts.shape[-1] - 1
        lo = jnp.clip(jnp.maximum(params.min_start_distance, 1), 0, top)
        hi = jnp.clip(params.max_start_distance + 1, 0, top)
        cum = lambda k: self.line_counts[scene, target, index, :, k].astype(jnp.int32)  # [nh*H]
        within = jnp.maximum(cum(hi) - cum(lo), 0)
        any_within = jnp.any(within > 0)
        counts = jnp.where(any_within, within, cum(top) - cum(1))
        h_cells, w_cells = self.dist.shape[-2:]
        # One line (heading, row) of the field, read from `dist` itself: a gather of W cells,
        # where slicing the field first copies all nh * H * W of it per env under vmap.
        field = lambda h, r, c: self.dist[scene, target, index, h, r, c]

        def line_mask(line):
            h, r = jnp.divmod(line, h_cells)
            d = field(h, r, jnp.arange(w_cells)).astype(jnp.int32)
            base = (d != self.unreachable) & (d >= 1)
            inside = (d >= params.min_start_distance) & (d <= params.max_start_distance)
            return jnp.where(any_within, base & inside, base)

        s = uniform_cell_of(k_start, counts, line_mask)
        heading, rc = jnp.divmod(s, h_cells * w_cells)
        row, col = jnp.divmod(rc, w_cells)
        return self._fresh(scene, target, goal, row, col, heading, goal_rgb)

    def _fresh(self, scene, target, goal, row, col, heading, goal_rgb=None) -> EnvState:
        """A new episode's state at the start (row, col, heading)."""
        index = goal if self.dist.shape[2] > 1 else 0
        shortest = self.dist[scene, target, index, heading, row, col].astype(jnp.int32)
        size = self.image_size
        if goal_rgb is None:
            goal_rgb = jnp.zeros((size, size, 3), jnp.uint8)
        i32 = lambda v: jnp.asarray(v, jnp.int32)
        return EnvState(
            scene=i32(scene),
            target=i32(target),
            goal=i32(goal),
            pos=jnp.stack([row, col]).astype(jnp.int32),
            heading=i32(heading),
            time=i32(0),
            prev_action=i32(-1),
            collisions=i32(0),
            ret=jnp.float32(0.0),
            shortest=shortest,
            start=jnp.stack([row, col, heading]).astype(jnp.int32),
            goal_rgb=goal_rgb,
            done=jnp.array(False),
        )

    def episode_state(self, episode: Episodes, goal_rgb: jax.Array | None = None) -> EnvState:
        """The state `reset_state` returns when it draws `episode` (one `Episodes`, no
        episode axis; vmap for a batch): the same fields, `goal_rgb` zeros unless given.
        Nothing is checked here (`neonav_jax.env.episodes` checks a file's episodes)."""
        start = jnp.asarray(episode.start, jnp.int32)
        return self._fresh(
            episode.scene, episode.target, episode.goal, start[0], start[1], start[2], goal_rgb
        )

    def goal_view(self, state: EnvState, params: EnvParams) -> jax.Array:
        """``[S,S,3] uint8`` the view from the state's goal pose."""
        gp = self.bank.goal_pose[state.scene, state.target, state.goal]
        heading = core.convert_heading(gp[2], self.bank.n_headings, self.n_headings)
        return self.render_pose(state.scene, gp[:2], heading, params)[0]

    def goal_view_table(
        self, params: EnvParams, batch_size: int = 256, cache: bool = True
    ) -> jax.Array:
        """``[N, T, G, S, S, 3] uint8`` the view from every goal slot of every scene (zeros
        where ``bank.goal_valid`` is False), rendered once with `params` (or loaded from the
        render cache, `render_cache`; ``cache=False`` always renders).

        Goal poses are fixed per (scene, target, goal), so a loop that resets often can look
        the goal view up (``table[state.scene, state.target, state.goal]``) instead of ray
        casting one per env step: `AutoReset(goal_views=...)` and the imitation chunk do. The
        table is only valid for the camera params it was rendered with."""
        b = self.bank
        n, t, g = b.goal_valid.shape
        idx = jnp.stack(jnp.meshgrid(jnp.arange(n), jnp.arange(t), jnp.arange(g), indexing="ij"))
        idx = idx.reshape(3, -1).T.astype(jnp.int32)

        def one(i):
            gp = b.goal_pose[i[0], i[1], i[2]]
            heading = core.convert_heading(gp[2], b.n_headings, self.n_headings)
            rgb = self.render_pose(i[0], gp[:2], heading, params)[0]
            return jnp.where(b.goal_valid[i[0], i[1], i[2]], rgb, jnp.zeros_like(rgb))

        render = lambda: jax.jit(lambda ix: jax.lax.map(one, ix, batch_size=batch_size))(idx)
        key = render_cache.render_key("goal_view_table", self, params) if cache else None
        views = render_cache.cached_render(key, render) if cache else render()
        return views.reshape(n, t, g, *views.shape[1:])

    def reset(self, key: jax.Array, params: EnvParams):
        """``(obs, state)`` of a new episode: scene, target slot, goal pose (`goal_ok`) and
        start state drawn from `key` (start: reaches the goal's success region, not yet in
        it, geodesic distance within params' bounds when possible), goal view rendered into
        the state."""
        return self._begin(self.reset_state(key, params), params)

    def reset_to(self, episode: Episodes, params: EnvParams):
        """`reset` of a given episode (`episode_state`) instead of a drawn one."""
        return self._begin(self.episode_state(episode), params)

    def _begin(self, state: EnvState, params: EnvParams):
        state = state.replace(goal_rgb=self.goal_view(state, params))
        return self.observe(state, params), state

    # ------------------------------------------------------------------------------- step
    def step_state(self, key: jax.Array, state: EnvState, action: jax.Array, params: EnvParams):
        """The dynamics without rendering: ``(state, reward, terminated, truncated, info)``."""
        del key  # the world is deterministic; kept for the gymnax signature
        action = jnp.asarray(action, jnp.int32)
        # The move on the 3x3 cells around the pose (`core.neighbourhood`), not the room's grid.
        free = core.neighbourhood(
            lambda r, c: self.bank.free[state.scene, r, c],
            self.bank.free.shape[-2:],
            state.pos,
            False,
        )
        centre = jnp.asarray(core.CENTRE, jnp.int32)
        local, heading, collided = core.transition(
            free, centre, state.heading, action, self.n_headings
        )
        pos = state.pos + (local - centre)
        new = state.replace(pos=pos, heading=heading)
        d_new = self.geodesic_distance(new)
        at_goal = d_new == 0
        stop = action == core.STOP
        if self.config.success_on_arrival:
            success = at_goal
            terminated = stop | at_goal
        else:
            success = stop & at_goal
            terminated = stop
        time = state.time + 1
        truncated = ~terminated & (time >= params.max_steps)
        reward = (
            params.reward_step
            + params.reward_collision * collided.astype(jnp.float32)
            + params.reward_success * success.astype(jnp.float32)
        ).astype(jnp.float32)
        done = terminated | truncated
        new = new.replace(
            time=time,
            prev_action=action,
            collisions=state.collisions + collided,
            ret=state.ret + reward,
            done=done,
        )
        info = {
            "optimal_actions": self.optimal_actions(new),
            "geodesic_distance": d_new,
            "collided": collided,
            "success": success,
            "done": done,
            "episode_length": new.time,
            "episode_collisions": new.collisions,
            "episode_return": new.ret,
            "episode_shortest": new.shortest,
            "episode_success": success & done,
        }
        return new, reward, terminated, truncated, info

    def step(self, key: jax.Array, state: EnvState, action: jax.Array, params: EnvParams):
        """``(obs, state, reward, terminated, truncated, info)`` after `action` (int32 in [0,7)).

        info: ``optimal_actions [7] bool`` and ``geodesic_distance`` int32 at the new state,
        ``collided``, ``success``, ``done`` bool, and the episode's running statistics
        ``episode_length``, ``episode_collisions``, ``episode_return``, ``episode_shortest``,
        ``episode_success`` (final when ``done``).
        """
        state, reward, terminated, truncated, info = self.step_state(key, state, action, params)
        return self.observe(state, params), state, reward, terminated, truncated, info
