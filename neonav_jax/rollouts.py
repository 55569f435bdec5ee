"""Run episodes and tabulate: a policy's episodes in the world, and the paper's table layouts.

    records = run_episodes(env, env.default_params, random_policy, key, 1000, max_steps=100)
    tables = summary_tables(records, env.bank)   # dicts + tables["markdown"]

A policy is ``policy_fn(policy_state, obs, prev_action, key) -> (action, policy_state)`` over a
batch of E environments: obs a dict of ``[E, ...]`` arrays, prev_action ``[E] int32`` (-1 at an
episode's start: a recurrent policy zeroes its carry there), action ``[E] int32``.
`policy_state` is whatever the policy carries (None for a stateless one). All E episodes run
in one jitted loop over vmapped envs, each from its own reset, with no auto-reset: a
finished env is frozen while the others go on, and the loop stops once all are done.

The random-walk row of the paper's tables from the command line: `neonav_jax.evaluate`.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from neonav_jax.env import core, metrics
from neonav_jax.scenes.bank import ROOM_TYPES, SceneBank
from neonav_jax.scenes.categories import TARGETS

__all__ = [
    "PolicyFn",
    "Whole",
    "make_random_policy",
    "random_policy",
    "run_episodes",
    "episodes_fn",
    "draw_episodes",
    "summary_tables",
    "comparison_markdown",
    "records_to_json",
]

PolicyFn = Callable[[Any, dict, jax.Array, jax.Array], tuple[jax.Array, Any]]
TABLE_METRICS = (
    "sr",
    "spl",
    "soft_spl",
    "dist_to_goal",
    "dist_to_goal_m",
    "collision_rate",
    "path_length",
)


def make_random_policy(include_stop: bool = True, seed: int = 0) -> PolicyFn:
    """The random walk: actions uniform over the seven (or the six moves and turns). A nonzero
    `seed` folds into each step's policy key, so walks of several seeds run on the same
    episodes (the episode loop's key draws the episodes); seed 0 uses the key as it is."""
    n = core.NUM_ACTIONS if include_stop else core.STOP

    def policy(policy_state, obs, prev_action, key):
        del obs
        if seed:
            key = jax.random.fold_in(key, seed)
        return jax.random.randint(key, prev_action.shape, 0, n, jnp.int32), policy_state

    return policy


random_policy = make_random_policy(include_stop=True)


#: `run_episodes` with a longer limit than this runs in chunks of this many steps and, between
#: chunks, drops the finished episodes from the batch (a 1000-step Table 4 run otherwise
#: steps all E envs for as long as its longest episode lasts).
COMPACT_EVERY = 100


@struct.dataclass
class Whole:
    """A part of a policy state without the episode axis (a learner's parameters): kept whole
    when `run_episodes` drops finished episodes from the batch."""

    value: Any


def _rows(tree, rows):
    """`tree`'s leaves at batch rows `rows` (`Whole` parts untouched)."""
    whole = lambda x: isinstance(x, Whole)
    return jax.tree_util.tree_map(lambda a: a if whole(a) else a[rows], tree, is_leaf=whole)


def _episode_parts(env, policy_fn: PolicyFn, max_steps: int, episodes=None):
    """The episode loop in three pure pieces over a carry ``(obs, state, prev, pstate, done,
    rec)`` with a leading episode axis: ``start(params, key, pstate, n) -> (carry, first,
    keys)``, ``advance(params, carry, keys, t, t_end) -> (carry, t)`` (steps until `t_end` or
    until every episode is done; step t draws ``keys[t]``) and ``records(first, carry)``.
    With `episodes` (`core.Episodes` of n) ``start`` begins those (``env.reset_to``) instead
    of drawing n from the key; the steps' keys are the same either way."""
    optimal_fn = getattr(env, "optimal_actions", None)
    geodesic_fn = getattr(env, "geodesic_distance", None)
    metres_fn = getattr(env, "geodesic_metres", None)  # moves only, turns are no distance
    unreachable = getattr(env, "unreachable", None)
    stop_counts = not getattr(getattr(env, "config", None), "success_on_arrival", False)

    def distance(state):  # [E] int32 geodesic distance, metrics.UNREACHABLE where none
        d = jax.vmap(geodesic_fn)(state).astype(jnp.int32)
        if unreachable is not None:
            d = jnp.where(d == unreachable, metrics.UNREACHABLE, d)
        return d

    def start(params, key, policy_state, n: int):
        k_reset, k_run = _reset_and_run_keys(key, n)
        if episodes is None:
            obs, state = jax.vmap(env.reset, in_axes=(0, None))(k_reset, params)
        else:
            obs, state = jax.vmap(env.reset_to, in_axes=(0, None))(episodes, params)
        zeros = jnp.zeros(n, jnp.int32)
        rec = {"steps": zeros, "collisions": zeros, "optimal": zeros, "success": zeros > 0}
        if geodesic_fn is not None:  # the distance where the episode stands (at its end: d_T)
            rec["final_geodesic"] = distance(state)
        if metres_fn is not None:
            rec["final_geodesic_m"] = jax.vmap(metres_fn)(state)
        prev = jnp.full(n, -1, jnp.int32)
        carry = (obs, state, prev, policy_state, zeros > 0, rec)
        return carry, state, jax.random.split(k_run, max_steps)

    def body(carry, k, params):
        obs, state, prev, pstate, done, rec = carry
        n = prev.shape[0]
        k_pol, k_env = jax.random.split(k)
        action, pstate = policy_fn(pstate, obs, prev, k_pol)
        action = jnp.asarray(action, jnp.int32)
        if optimal_fn is not None:
            opt = jax.vmap(optimal_fn)(state)
            was_optimal = jnp.take_along_axis(opt, action[:, None], axis=1)[:, 0]
        else:
            was_optimal = jnp.zeros(n, bool)
        step = jax.vmap(env.step, in_axes=(0, 0, 0, None))
        obs2, state2, _, term, trunc, info = step(jax.random.split(k_env, n), state, action, params)
        live = ~done
        new_rec = {
            "steps": rec["steps"] + live,
            "collisions": rec["collisions"] + (live & info["collided"]),
            "optimal": rec["optimal"] + (live & was_optimal),
            "success": rec["success"] | (live & info["success"]),
        }
        if geodesic_fn is not None:
            new_rec["final_geodesic"] = jnp.where(live, distance(state2), rec["final_geodesic"])
        if metres_fn is not None:
            m = jax.vmap(metres_fn)(state2)
            new_rec["final_geodesic_m"] = jnp.where(live, m, rec["final_geodesic_m"])
        rec = new_rec

        def keep(new, old):
            mask = live.reshape(live.shape + (1,) * (new.ndim - 1))
            return jnp.where(mask, new, old)

        obs = jax.tree_util.tree_map(keep, obs2, obs)
        state = jax.tree_util.tree_map(keep, state2, state)
        prev = jnp.where(live, action, prev)
        done = done | (live & (term | trunc))
        return obs, state, prev, pstate, done, rec

    def advance(params, carry, keys, t, t_end):
        # A step once every episode is done changes nothing, so the loop may stop there.
        t, carry = jax.lax.while_loop(
            lambda c: (c[0] < t_end) & ~jnp.all(c[1][4]),
            lambda c: (c[0] + 1, body(c[1], keys[c[0]], params)),
            (jnp.asarray(t, jnp.int32), carry),
        )
        return carry, t

    def records(first, carry):
        *_, done, rec = carry
        bank = env.bank
        goal = bank.goal_pose[first.scene, first.target, first.goal]
        if metres_fn is not None:
            rec = {"geodesic_m": jax.vmap(metres_fn)(first), **rec}
        return {
            "scene": first.scene,
            "target": first.target,
            "room_type": bank.room_type[first.scene],
            "target_id": bank.target_id[first.scene, first.target],
            "start": first.start,
            "goal": goal,
            "geodesic": first.shortest,
            "shortest": first.shortest + (1 if stop_counts else 0),
            "finished": done,
            **rec,
        }

    return start, advance, records


def _reset_and_run_keys(key: jax.Array, n: int):
    """``([n] reset keys, the key of the steps)`` of an episode loop's `key`: the reset keys
    draw the episodes (`draw_episodes` draws the same), the other the steps' actions."""
    k_reset, k_run = jax.random.split(key)
    return jax.random.split(k_reset, n), k_run


def draw_episodes(env, params, key: jax.Array, num_episodes: int) -> core.Episodes:
    """The episodes `run_episodes(env, params, policy, key, num_episodes)` runs, for any
    policy: the same reset keys through ``env.reset_state`` (what every env's ``reset``
    draws by; nothing rendered)."""
    keys, _ = _reset_and_run_keys(key, int(num_episodes))
    state = jax.jit(jax.vmap(env.reset_state, in_axes=(0, None)))(keys, params)
    return core.Episodes.of(state.scene, state.target, state.goal, state.start)


def _check_episodes(episodes, num_episodes: int) -> None:
    if episodes is not None and episodes.size != num_episodes:
        raise ValueError(
            f"num_episodes is {num_episodes} but the given episodes are {episodes.size}"
        )


def episodes_fn(env, policy_fn: PolicyFn, num_episodes: int, max_steps: int, episodes=None):
    """``run(params, key, policy_state) -> records`` (jitted): `num_episodes` episodes in one
    loop of at most `max_steps` steps that ends once every episode has (the records of
    `run_episodes`, as jax arrays). One program, so it can be vmapped (a sweep's learners).
    `episodes`: the `core.Episodes` to run (`run_episodes`)."""
    _check_episodes(episodes, num_episodes)
    start, advance, records = _episode_parts(env, policy_fn, max_steps, episodes)

    def run(params, key, policy_state):
        carry, first, keys = start(params, key, policy_state, num_episodes)
        carry, _ = advance(params, carry, keys, 0, max_steps)
        return records(first, carry)

    return jax.jit(run)


def _compacted_run(
    env, policy_fn, params, key, policy_state, num_episodes, max_steps, episodes=None
):
    """`episodes_fn`'s records, run on the host in chunks of `COMPACT_EVERY` steps; after a
    chunk the live episodes move into a batch of the next power of two (padding rows are
    done copies) whenever that at least halves it. The policy state's leaves must have the
    episode axis first, except inside `Whole` (None for a stateless policy). A greedy
    policy's records equal the one-program run's; a sampling policy draws its actions with
    the same key per step but over a smaller batch, so its draws differ after a compaction.
    Returns (records, seconds of compiled calls)."""
    start, advance, records = _episode_parts(env, policy_fn, max_steps, episodes)
    start = jax.jit(functools.partial(start, n=num_episodes))
    advance = jax.jit(advance)
    take = jax.jit(_rows)
    wall, programs = 0.0, {}

    def timed(fn, size: int, *args):  # compiled once per batch size; only calls are timed
        nonlocal wall
        if (fn, size) not in programs:
            programs[fn, size] = fn.lower(*args).compile()
        compiled = programs[fn, size]
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(*args))
        wall += time.perf_counter() - t0
        return out

    carry, first, keys = timed(start, num_episodes, params, key, policy_state)
    rows = np.arange(num_episodes)  # the episode each row of the batch holds (-1: padding)
    out = {k: np.asarray(v).copy() for k, v in records(first, carry).items()}
    t = 0
    while True:
        t_end = min(t + COMPACT_EVERY, max_steps)
        carry, t_now = timed(advance, rows.size, params, carry, keys, t, t_end)
        t = int(t_now)
        done = np.asarray(carry[4])
        rec = {k: np.asarray(v) for k, v in carry[5].items()} | {"finished": done}
        real = rows >= 0
        for k, v in rec.items():
            out[k][rows[real]] = v[real]
        live = np.flatnonzero(~done & real)
        if t >= max_steps or live.size == 0:
            return out, wall
        size = 1 << int(np.ceil(np.log2(live.size)))
        if size <= rows.size // 2:
            pick = np.concatenate([live, np.full(size - live.size, live[0])])
            carry = take(carry, jnp.asarray(pick))
            pad = np.arange(size) >= live.size
            carry = (*carry[:4], jnp.asarray(pad) | carry[4], carry[5])  # padding: frozen
            rows = np.where(pad, -1, rows[pick])


def run_episodes(
    env,
    params,
    policy_fn: PolicyFn,
    key: jax.Array,
    num_episodes: int,
    max_steps: int | None = None,
    policy_state: Any = None,
    episodes: core.Episodes | None = None,
) -> dict[str, Any]:
    """Run `num_episodes` episodes of `policy_fn` in `env` (a `NavEnv` or a wrapper with its
    reset/step), one per environment, in a jitted loop of at most `max_steps` steps (default:
    ``params.max_steps``; the env also truncates at ``params.max_steps``) that ends when
    every episode has. A limit over `COMPACT_EVERY` runs in chunks that drop the finished
    episodes from the batch (`policy_state` leaves then need the episode axis first, or sit
    in a `Whole`; a sampling policy's draws differ from the one-program run's after a drop).

    `key` draws the episodes (`draw_episodes`) and the steps' keys. With `episodes` (a
    `core.Episodes` of `num_episodes`, e.g. `neonav_jax.env.episodes.load`) those are run
    instead (``env.reset_to``), with the steps' keys of `key`: episodes drawn from `key`
    give the records of the run that draws them.

    Returns:
      Per-episode records (numpy, ``[E]`` unless noted): ``scene``, ``target`` (slot),
      ``room_type``, ``target_id`` (index into `scenes.categories.TARGETS`), ``start [E, 3]``
      and ``goal [E, 3]`` (row, col, heading; the goal pose whose view was shown),
      ``success`` bool, ``geodesic`` (start's distance in moves and turns), ``shortest`` (the
      fewest actions that succeed: geodesic plus the Stop, unless success is on arrival),
      ``steps`` (actions taken, Stop included), ``collisions``, ``optimal`` (actions among the
      expert's optimal ones), ``finished`` bool, ``final_geodesic`` (d_T: the geodesic
      distance in moves and turns from the episode's last state, where it stopped or ran out
      of steps, into the success region: 0 inside it, `metrics.UNREACHABLE` where no path is
      left; only if `env` has ``geodesic_distance``), ``geodesic_m`` and ``final_geodesic_m``
      (the same two distances in metres, moves only: turns are no distance; float, -1 where no
      path is left; only if `env` has ``geodesic_metres``); and the scalars ``max_steps`` and
      ``wall_time_s`` (seconds of the compiled run for all episodes, compilation excluded).
    """
    if num_episodes <= 0:
        raise ValueError(f"num_episodes must be positive; got {num_episodes}")
    max_steps = int(params.max_steps if max_steps is None else max_steps)
    if max_steps <= 0:
        raise ValueError(f"max_steps must be positive; got {max_steps}")
    _check_episodes(episodes, int(num_episodes))
    if max_steps > COMPACT_EVERY:
        records, wall = _compacted_run(
            env, policy_fn, params, key, policy_state, int(num_episodes), max_steps, episodes
        )
    else:
        fn = episodes_fn(env, policy_fn, int(num_episodes), max_steps, episodes)
        compiled = fn.lower(params, key, policy_state).compile()
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(params, key, policy_state))
        wall = time.perf_counter() - t0
        records = {k: np.asarray(v) for k, v in out.items()}
    records["max_steps"] = max_steps
    records["wall_time_s"] = wall
    return records


# ------------------------------------------------------------------------------- tables
def _target_names(records, bank: SceneBank) -> np.ndarray:
    ids = np.asarray(records["target_id"])
    return np.array([TARGETS[i] if 0 <= i < len(TARGETS) else f"target {i}" for i in ids])


def _subset(records, mask) -> dict:
    return {k: v[mask] for k, v in records.items() if isinstance(v, np.ndarray) and v.ndim}


def _fmt(v: float, pct: bool) -> str:
    if v != v:  # nan
        return "-"
    return f"{100 * v:.1f}" if pct else f"{v:.2f}"


def _get(m: dict, k: str) -> float:
    """A metric of a table row; nan (printed "-") where it was not measured."""
    return m.get(k, float("nan"))


def _markdown_table(title: str, rows: dict[str, dict[str, float]]) -> str:
    head = (
        f"| {title} | episodes | SR % | SPL % | SoftSPL % | to goal (actions) | to goal (m) | "
        "collision % | path length (actions) |"
    )
    lines = [head, "|---|" + "---:|" * 8]
    for name, m in rows.items():
        lines.append(
            f"| {name} | {m['episodes']} | {_fmt(m['sr'], True)} | {_fmt(m['spl'], True)} | "
            f"{_fmt(_get(m, 'soft_spl'), True)} | {_fmt(_get(m, 'dist_to_goal'), False)} | "
            f"{_fmt(_get(m, 'dist_to_goal_m'), False)} | "
            f"{_fmt(m['collision_rate'], True)} | {_fmt(m['path_length'], False)} |"
        )
    return "\n".join(lines)


def summary_tables(records: dict, bank: SceneBank) -> dict[str, Any]:
    """Metrics overall, per room type and per target, as dicts and Markdown.

    Returns:
      ``{"overall": {metric: float}, "by_room_type": {name: {...}}, "by_target": {name:
      {...}}, "markdown": str}``; metrics: episodes, sr, spl, soft_spl, dist_to_goal
      (actions, moves and turns), dist_to_goal_m (metres, moves only), collision_rate,
      path_length, path_length_success, action_accuracy, auc (success over budgets
      1..max_steps), wall_time_per_episode (`metrics.summarize`; soft_spl and dist_to_goal
      only where ``final_geodesic`` is recorded, dist_to_goal_m where ``final_geodesic_m``
      is).
    """
    budget = int(records.get("max_steps", int(np.max(records["steps"]))))
    overall = metrics.summarize(records, max_budget=budget)
    if "wall_time_s" in records:
        overall["wall_time_per_episode"] = metrics.wall_time_per_episode(
            records["wall_time_s"], overall["episodes"]
        )
    rt = np.asarray(records["room_type"])
    by_room = {
        ROOM_TYPES[r]: metrics.summarize(_subset(records, rt == r), max_budget=budget)
        for r in range(len(ROOM_TYPES))
        if (rt == r).any()
    }
    if by_room:
        by_room["average"] = {
            k: float(np.mean([m[k] for m in by_room.values()]))
            for k in overall
            if k in next(iter(by_room.values()))
        }
        by_room["average"]["episodes"] = overall["episodes"]
    names = _target_names(records, bank)
    by_target = {
        n: metrics.summarize(_subset(records, names == n), max_budget=budget)
        for n in sorted(set(names.tolist()))
    }
    md = "\n\n".join(
        [
            _markdown_table("room type", by_room),
            _markdown_table("target", by_target),
            f"Overall: SR {_fmt(overall['sr'], True)} %, SPL {_fmt(overall['spl'], True)} %, "
            f"SoftSPL {_fmt(_get(overall, 'soft_spl'), True)} %, distance to goal at the end "
            f"{_fmt(_get(overall, 'dist_to_goal'), False)} actions "
            f"({_fmt(_get(overall, 'dist_to_goal_m'), False)} m), "
            f"collisions {_fmt(overall['collision_rate'], True)} %, path length "
            f"{_fmt(overall['path_length'], False)} actions, action accuracy "
            f"{_fmt(overall['action_accuracy'], True)} %, AUC {_fmt(overall['auc'], True)} % "
            f"(budget {budget}), {overall['episodes']} episodes.",
        ]
    )
    return {"overall": overall, "by_room_type": by_room, "by_target": by_target, "markdown": md}


def comparison_markdown(tables: dict[str, dict]) -> str:
    """One row per method (``{name: summary_tables(...)}``): SR / SPL per room type and the
    average, SoftSPL, distance to goal at the end (metres, moves only), collision rate and path
    length (actions) overall."""
    rooms = [
        r for r in (*ROOM_TYPES, "average") if any(r in t["by_room_type"] for t in tables.values())
    ]
    head = (
        "| method | "
        + " | ".join(f"{r} SR / SPL" for r in rooms)
        + " | SoftSPL % | to goal (m) | collision % | path (actions) |"
    )
    lines = [head, "|---|" + "---:|" * (len(rooms) + 4)]
    for name, t in tables.items():
        cells = []
        for r in rooms:
            m = t["by_room_type"].get(r)
            cells.append(f"{_fmt(m['sr'], True)} / {_fmt(m['spl'], True)}" if m else "-")
        o = t["overall"]
        lines.append(
            f"| {name} | "
            + " | ".join(cells)
            + f" | {_fmt(_get(o, 'soft_spl'), True)} | {_fmt(_get(o, 'dist_to_goal_m'), False)}"
            + f" | {_fmt(o['collision_rate'], True)} | {_fmt(o['path_length'], False)} |"
        )
    return "\n".join(lines)


def records_to_json(records: dict, bank: SceneBank) -> list[dict]:
    """One JSON-ready dict per episode (scene and target named; ``geodesic`` and
    ``final_geodesic``, d_0 and d_T in actions, and ``geodesic_m`` and ``final_geodesic_m``,
    the same in metres (moves only, to 1e-4 m), where recorded)."""
    names = _target_names(records, bank)
    extra = [k for k in ("geodesic", "final_geodesic") if k in records]
    extra_m = [k for k in ("geodesic_m", "final_geodesic_m") if k in records]
    out = []
    for i in range(int(np.size(records["success"]))):
        s = int(records["scene"][i])
        out.append(
            {
                "scene": bank.scene_names[s] if bank.scene_names else s,
                "target": str(names[i]),
                "room_type": ROOM_TYPES[int(records["room_type"][i])],
                "start": [int(v) for v in records["start"][i]],
                "goal": [int(v) for v in records["goal"][i]],
                "success": bool(records["success"][i]),
                "shortest": int(records["shortest"][i]),
                "steps": int(records["steps"][i]),
                "collisions": int(records["collisions"][i]),
                "optimal": int(records["optimal"][i]),
                **{k: int(records[k][i]) for k in extra},
                **{k: round(float(records[k][i]), 4) for k in extra_m},
            }
        )
    return out
