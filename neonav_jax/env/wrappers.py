"""Envs around a `NavEnv`: `Wrapper` (whatever it does not define is the env's) and
`AutoReset` (a new episode where one ends, by select). `env` is a `NavEnv` or a wrapper of
one (not imported: `api` imports this module)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from neonav_jax.env.core import EnvParams, EnvState

__all__ = ["AutoReset", "Wrapper", "check_goal_views"]


def check_goal_views(env, goal_views, where: str) -> None:
    """Raise ValueError unless `goal_views` is None or `env.goal_view_table(...)`'s shape."""
    if goal_views is None:
        return
    want = (*env.bank.goal_valid.shape, env.image_size, env.image_size, 3)
    if tuple(goal_views.shape) != want or goal_views.dtype != jnp.uint8:
        raise ValueError(
            f"{where} must be env.goal_view_table(params): uint8 of shape {want}, got "
            f"{goal_views.dtype} {tuple(goal_views.shape)}"
        )


class Wrapper:
    """An env around `env`: whatever the wrapper does not define is `env`'s."""

    def __init__(self, env):
        self.env = env

    def __getattr__(self, name):
        if name == "env":  # not set yet (a copy being made): no endless lookup
            raise AttributeError(name)
        return getattr(self.env, name)


class AutoReset(Wrapper):
    """`env` whose `step` starts a new episode (drawn from `key`) when one ends, by select.

    The dynamics and the reset state are both computed, the state picked with `jnp.where`, and
    only the selected state is rendered, so a step renders two images (observation and goal
    view) whatever happens. ``info["optimal_actions"]`` and ``info["geodesic_distance"]`` refer
    to the returned state (a new episode's start when one ended); the ``episode_*`` entries
    and ``success`` / ``collided`` to the step that was taken, as does
    ``info["stepped_geodesic_distance"]`` (the distance where the step landed, before any
    reset: a reward shaped by progress needs it). With ``keep_final_obs=True``
    the observation of the pose where the episode ended is rendered too and returned as
    ``info["final_obs"]`` (for bootstrapping, or the last next-observation of an episode).
    With ``goal_views=env.goal_view_table(params)`` the goal view is looked up instead of
    rendered, one image per step. An env with ``renders_goal = False`` (a feature env, whose
    observation looks the goal's feature up by the state's target) gets no goal image.
    """

    def __init__(self, env, keep_final_obs: bool = False, goal_views=None):
        self.env = env
        self.keep_final_obs = keep_final_obs
        check_goal_views(env, goal_views, "AutoReset(goal_views=...)")
        self.goal_views = goal_views

    def reset(self, key: jax.Array, params: EnvParams):
        return self.env.reset(key, params)

    def step(self, key: jax.Array, state: EnvState, action: jax.Array, params: EnvParams):
        env = self.env
        k_step, k_reset = jax.random.split(key)
        stepped, reward, terminated, truncated, info = env.step_state(k_step, state, action, params)
        fresh = env.reset_state(k_reset, params)
        done = terminated | truncated
        new = jax.tree_util.tree_map(lambda a, b: jnp.where(done, a, b), fresh, stepped)
        if getattr(env, "renders_goal", True):  # a feature env looks its goal up instead
            if self.goal_views is None:
                view = env.goal_view(new, params)
            else:
                view = self.goal_views[new.scene, new.target, new.goal]
            new = new.replace(goal_rgb=jnp.where(done, view, stepped.goal_rgb))
        # The expert's view refers to the returned state (the new episode's start when done).
        info = dict(
            info,
            stepped_geodesic_distance=info["geodesic_distance"],
            optimal_actions=jnp.where(done, env.optimal_actions(new), info["optimal_actions"]),
            geodesic_distance=jnp.where(
                done, env.geodesic_distance(new), info["geodesic_distance"]
            ),
        )
        if self.keep_final_obs:
            info = dict(info, final_obs=env.observe(stepped, params))
        return env.observe(new, params), new, reward, terminated, truncated, info
