"""`NavEnv` as a gymnax environment, for trainers written against gymnax (rejax, PureJaxRL).

    pip install 'neonav-jax[gymnax]'     # gymnax is an optional extra; the core needs none

    from neonav_jax.env import gymnax_env
    env, params = gymnax_env.make(room_types=("bathroom",), scenes_per_type=1, image_size=16)
    obs, state = env.reset(key, params)              # obs [16, 16, 6] uint8
    obs, state, reward, done, info = env.step(key, state, action, params)   # gymnax 0.0.x
    obs, state, reward, terminated, truncated, info = env.step(...)        # gymnax >= 1.0

`GymnaxNavEnv` is a `gymnax.environments.environment.Environment` subclass over an existing
`NavEnv`: it writes `reset_env`, `step_env`, `get_obs`, `is_terminal` / `is_terminated` and the
spaces; the base class's `step` does gymnax's auto-reset (both the stepped and a fresh state
are computed and one is picked with `lax.select`). The dynamics, rewards, success test and
episode draw are `NavEnv`'s (`reset_state`, `step_state`).

Observation: one array, ``[S, S, 6] uint8`` (`observation_space`: a `Box(0, 255)`), the
first-person RGB view in channels 0-2 and the goal view (the image goal of the episode) in
channels 3-5. One array rather than a dict because gymnax 0.0.x selects the auto-reset
observation with one `lax.select` and rejax sizes its networks from the space's ``shape``.
Split it with `split_obs`. Actions: `Discrete(7)`, NeoNav's order (`core.ACTIONS`).

State: `NavEnv`'s `EnvState` (its ``time`` is gymnax's step counter). Params:
`GymnaxParams`, gymnax's ``max_steps_in_episode`` (the one episode limit: it replaces
``nav.max_steps``) plus the world's numeric `EnvParams` as ``nav``; vmap over either.

Episode ends: gymnax 0.0.x's ``done`` is NavEnv's ``terminated | truncated`` (time-outs
included, as gymnax 0.0.x environments report them); with gymnax >= 1.0 ``step_env`` returns
``terminated`` alone and the base class adds ``truncated`` from ``max_steps_in_episode`` (and
``info["final_observation"]``). ``info`` carries `NavEnv.step`'s entries for the step that was
taken (``success``, ``collided``, ``episode_success``, ``episode_length``, ... refer to the
episode that just ended when done; ``optimal_actions`` and ``geodesic_distance`` to the pose
before any reset) and ``discount``.

Cost: gymnax's auto-reset renders the reset observation every step, so a step ray-casts two
first-person views; pass ``goal_views=nav.goal_view_table(params.nav)`` (`make` does) so the
goal view of the would-be new episode is looked up, not rendered (a third image otherwise).
The table is only valid for the camera params it was rendered with.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct
from gymnax.environments import environment, spaces

from neonav_jax.env import core
from neonav_jax.env.api import NavEnv, check_goal_views
from neonav_jax.env.core import EnvConfig, EnvParams, EnvState
from neonav_jax.scenes import compile_bank, load_ithor

__all__ = [
    "GYMNAX_SPLIT_DONE",
    "GymnaxParams",
    "GymnaxNavEnv",
    "make",
    "split_obs",
    "stack_obs",
]

#: True when the installed gymnax's `step` returns ``terminated`` and ``truncated`` separately
#: (gymnax >= 1.0, which computes truncation itself through `is_truncated`).
GYMNAX_SPLIT_DONE = hasattr(environment.Environment, "is_truncated")


@struct.dataclass
class GymnaxParams(environment.EnvParams):
    """gymnax params of the world.

    Attributes:
      max_steps_in_episode: the episode limit in actions (replaces ``nav.max_steps``).
      nav: the world's numeric options (rewards, camera, start-distance bounds).
    """

    max_steps_in_episode: int = 100
    nav: EnvParams = struct.field(default_factory=EnvParams)


def stack_obs(rgb: jax.Array, goal_rgb: jax.Array) -> jax.Array:
    """``[..., S, S, 6] uint8`` from the view and goal view (``[..., S, S, 3] uint8`` each)."""
    return jnp.concatenate([rgb, goal_rgb], axis=-1).astype(jnp.uint8)


def split_obs(obs: jax.Array) -> dict[str, jax.Array]:
    """``{"rgb", "goal_rgb"}`` (``[..., S, S, 3] uint8``) from an adapter observation."""
    return {"rgb": obs[..., :3], "goal_rgb": obs[..., 3:]}


class GymnaxNavEnv(environment.Environment):
    """The image-goal navigation world as a gymnax `Environment`.

    Args:
      env: the world (`NavEnv`; its `EnvConfig` fixes image size, headings, goal mode).
      goal_views: optional ``env.goal_view_table(params.nav)`` (``[N, T, G, S, S, 3]
        uint8``): goal views looked up instead of ray cast at every reset.
    """

    def __init__(self, env: NavEnv, goal_views: jax.Array | None = None):
        super().__init__()
        if not isinstance(env, NavEnv):
            raise TypeError(f"GymnaxNavEnv wraps a NavEnv; got {type(env).__name__}")
        check_goal_views(env, goal_views, "GymnaxNavEnv(goal_views=...)")
        self.nav = env
        self.goal_views = goal_views

    # ----------------------------------------------------------------------- params
    @property
    def default_params(self) -> GymnaxParams:
        nav = self.nav.default_params
        return GymnaxParams(max_steps_in_episode=nav.max_steps, nav=nav)

    def nav_params(self, params: GymnaxParams) -> EnvParams:
        """The world's `EnvParams` with gymnax's episode limit."""
        return params.nav.replace(max_steps=params.max_steps_in_episode)

    # -------------------------------------------------------------------- reset/step
    def _goal_view(self, state: EnvState, nav_params: EnvParams) -> jax.Array:
        if self.goal_views is None:
            return self.nav.goal_view(state, nav_params)
        return self.goal_views[state.scene, state.target, state.goal]

    def reset_env(self, key: jax.Array, params: GymnaxParams) -> tuple[jax.Array, EnvState]:
        p = self.nav_params(params)
        state = self.nav.reset_state(key, p)
        state = state.replace(goal_rgb=self._goal_view(state, p))
        return self.get_obs(state, params), state

    def step_env(
        self, key: jax.Array, state: EnvState, action: jax.Array | int, params: GymnaxParams
    ) -> tuple[jax.Array, EnvState, jax.Array, jax.Array, dict[str, Any]]:
        p = self.nav_params(params)
        new, reward, terminated, truncated, info = self.nav.step_state(key, state, action, p)
        done = terminated if GYMNAX_SPLIT_DONE else terminated | truncated
        info = dict(info, discount=self.discount(new, params))
        obs = self.get_obs(new, params)
        return (
            jax.lax.stop_gradient(obs),
            jax.lax.stop_gradient(new),
            reward,
            done,
            info,
        )

    def get_obs(self, state: EnvState, params: GymnaxParams | None = None, key=None) -> jax.Array:
        """``[S, S, 6] uint8``: the first-person view at `state` and its goal view."""
        del key
        params = self.default_params if params is None else params
        p = self.nav_params(params)
        rgb = self.nav.render_pose(state.scene, state.pos, state.heading, p)[0]
        return stack_obs(rgb, state.goal_rgb)

    def is_terminated(self, state: EnvState, params: GymnaxParams) -> jax.Array:
        """The episode ended by itself: a Stop, or (success on arrival) the goal reached."""
        del params
        ended = state.prev_action == core.STOP
        if self.nav.config.success_on_arrival:
            ended = ended | (self.nav.geodesic_distance(state) == 0)
        return ended

    def is_terminal(self, state: EnvState, params: GymnaxParams) -> jax.Array:
        """gymnax's `discount` reads this: gymnax 0.0.x counts time-outs as terminal, gymnax
        >= 1.0 does not (its `is_truncated` does)."""
        if GYMNAX_SPLIT_DONE:
            return self.is_terminated(state, params)
        return self.is_terminated(state, params) | (state.time >= params.max_steps_in_episode)

    # ------------------------------------------------------------------------ spaces
    @property
    def name(self) -> str:
        return "NeoNav-ImageGoal-v0"

    @property
    def num_actions(self) -> int:
        return core.NUM_ACTIONS

    def action_space(self, params: GymnaxParams | None = None) -> spaces.Discrete:
        """`Discrete(7)`: MoveAhead, MoveBack, MoveLeft, MoveRight, RotateLeft, RotateRight,
        Stop."""
        return spaces.Discrete(core.NUM_ACTIONS)

    def observation_space(self, params: GymnaxParams | None = None) -> spaces.Box:
        """``Box(0, 255, (S, S, 6), uint8)``: view (channels 0-2) and goal view (3-5)."""
        s = self.nav.image_size
        return spaces.Box(0, 255, (s, s, 6), jnp.uint8)

    def state_space(self, params: GymnaxParams | None = None) -> spaces.Dict:
        """The pose and counters of `EnvState` (scene ids, cells, heading, time)."""
        params = self.default_params if params is None else params
        h, w = self.nav.bank.free.shape[1:]
        big = jnp.iinfo(jnp.int32).max
        return spaces.Dict(
            {
                "scene": spaces.Discrete(self.nav.bank.num_scenes),
                "pos": spaces.Box(0, max(h, w) - 1, (2,), jnp.int32),
                "heading": spaces.Discrete(self.nav.n_headings),
                "time": spaces.Discrete(big),
                "goal_rgb": spaces.Box(0, 255, (self.nav.image_size,) * 2 + (3,), jnp.uint8),
            }
        )


def make(
    split: str = "train",
    room_types: tuple[str, ...] | None = None,
    scenes_per_type: int = 0,
    image_size: int = 16,
    max_steps: int = 100,
    min_start_distance: int = 1,
    max_start_distance: int = 1_000_000,
    goal_table: bool = True,
    **config: Any,
) -> tuple[GymnaxNavEnv, GymnaxParams]:
    """``(env, params)`` over the bundled iTHOR rooms, like `gymnax.make`.

    Args:
      split: "train", "test" or "all" (the paper's 80 / 40 rooms).
      room_types: e.g. ``("bathroom",)`` (None: all four).
      scenes_per_type: keep the first N rooms of each type (0: all).
      image_size: S, the side of the square views.
      max_steps: ``params.max_steps_in_episode``.
      min_start_distance, max_start_distance: bounds on the start's geodesic distance.
      goal_table: look goal views up in a table rendered once here (see `GymnaxNavEnv`).
      **config: further `EnvConfig` fields (renderer, n_headings, goal_mode, ...).
    """
    rooms = load_ithor(split=split, room_types=tuple(room_types) if room_types else None)
    if scenes_per_type:
        counts: dict[str, int] = {}
        keep = []
        for r in rooms:
            counts[r.room_type] = counts.get(r.room_type, 0) + 1
            if counts[r.room_type] <= scenes_per_type:
                keep.append(r)
        rooms = keep
    nav = NavEnv(compile_bank(rooms), EnvConfig(image_size=image_size, **config))
    nav_params = nav.default_params.replace(
        max_steps=max_steps,
        min_start_distance=min_start_distance,
        max_start_distance=max_start_distance,
    )
    params = GymnaxParams(max_steps_in_episode=max_steps, nav=nav_params)
    views = nav.goal_view_table(nav_params) if goal_table else None
    return GymnaxNavEnv(nav, goal_views=views), params
