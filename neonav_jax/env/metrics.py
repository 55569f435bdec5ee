"""Episode metrics: pure functions over per-episode records (numpy or jax arrays, ``[E]``).

Records (as produced by `neonav_jax.rollouts.run_episodes`): ``success`` bool, ``steps`` int
(actions taken, the final Stop included), ``shortest`` int (the fewest actions that succeed from
the start: geodesic distance plus one for the Stop, or without it in the no-stop variant),
``collisions`` int, and optionally ``optimal`` int (actions that were among the expert's optimal
ones), ``geodesic`` int (the start's geodesic distance into the success region, Stop excluded:
the env state's ``shortest``) and ``final_geodesic`` int (the same at the episode's end;
`UNREACHABLE` where no path is left), and ``geodesic_m`` / ``final_geodesic_m`` float (the
geodesic distance in metres at the start and at the end: moves only, turns are no distance;
`UNREACHABLE` where no path is left). Lengths are counted in actions, as NeoNav counts them,
distances in actions or in metres as their names say.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "UNREACHABLE",
    "success_rate",
    "spl",
    "soft_spl",
    "distance_to_goal",
    "collision_rate",
    "collisions_per_episode",
    "path_length",
    "action_accuracy",
    "success_curve",
    "success_auc",
    "wall_time_per_episode",
    "summarize",
]


#: ``final_geodesic`` of an episode that ended where the success region cannot be reached (the
#: env's moves are reversible, so a walk from a reachable start never gets there).
UNREACHABLE = -1


def _f(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def success_rate(success) -> float:
    """Fraction of successful episodes."""
    return float(np.mean(_f(success))) if np.size(success) else float("nan")


def spl(success, shortest, steps) -> float:
    """Success weighted by path length (Anderson et al. 2018):
    mean of ``success * shortest / max(shortest, steps)``."""
    s, l_, p = _f(success), _f(shortest), _f(steps)
    if not s.size:
        return float("nan")
    return float(np.mean(s * l_ / np.maximum(np.maximum(l_, p), 1e-12)))


def soft_spl(geodesic, final_geodesic, shortest, steps) -> float:
    """SoftSPL (habitat-lab): SPL with the success weight replaced by the progress made,
    ``max(0, 1 - d_T / d_0)``: mean of ``max(0, 1 - d_T / d_0) * l / max(l, p)``.

    d_0 = `geodesic` and d_T = `final_geodesic` are geodesic distances into the success region
    at the start and at the end (actions, Stop excluded; d_T = `UNREACHABLE` (negative) counts
    as no progress); l = `shortest` and p = `steps` are SPL's (`spl`: the Stop counts in both
    unless success is on arrival), so SoftSPL equals SPL on every successful episode (d_T = 0)
    and is 0 on an episode that ends where it started."""
    d0, dt, l_, p = _f(geodesic), _f(final_geodesic), _f(shortest), _f(steps)
    if not d0.size:
        return float("nan")
    progress = np.clip(1.0 - dt / np.maximum(d0, 1e-12), 0.0, 1.0)
    progress = np.where(dt < 0, 0.0, progress)
    return float(np.mean(progress * l_ / np.maximum(np.maximum(l_, p), 1e-12)))


def distance_to_goal(final_distance) -> float:
    """Mean distance into the success region at the episodes' end, in the unit of
    `final_distance`: ``final_geodesic`` (actions, moves and turns, Stop excluded) or
    ``final_geodesic_m`` (metres, moves only; an action count times `CELL_SIZE` would count
    turns as 0.25 m). 0 where the episode ended inside the region. Episodes that ended
    unreachable (`UNREACHABLE`) are left out; nan if none is left."""
    d = _f(final_distance)
    d = d[d >= 0]
    if not d.size:
        return float("nan")
    return float(np.mean(d))


def collision_rate(collisions, steps) -> float:
    """Mean over episodes of the fraction of actions that collided."""
    c, p = _f(collisions), _f(steps)
    return float(np.mean(c / np.maximum(p, 1))) if c.size else float("nan")


def collisions_per_episode(collisions) -> float:
    """Mean number of collided actions per episode (with `path_length` and the SR, the mean
    episode return follows, the env's reward being linear in the three)."""
    c = _f(collisions)
    return float(np.mean(c)) if c.size else float("nan")


def path_length(steps, success=None) -> float:
    """Mean episode length in actions (over successful episodes only if `success` is given)."""
    p = _f(steps)
    if success is not None:
        p = p[np.asarray(success, bool)]
    return float(np.mean(p)) if p.size else float("nan")


def action_accuracy(optimal, steps) -> float:
    """Fraction of all actions taken that were among the expert's optimal actions."""
    total = float(np.sum(_f(steps)))
    return float(np.sum(_f(optimal)) / total) if total else float("nan")


def success_curve(success, steps, max_budget: int) -> np.ndarray:
    """``[max_budget] float``: SR(b) = fraction of episodes that succeeded within b actions,
    for b = 1 .. max_budget."""
    s, p = np.asarray(success, bool), _f(steps)
    budgets = np.arange(1, max_budget + 1)
    if not s.size:
        return np.full(max_budget, np.nan)
    return np.mean(s[None] & (p[None] <= budgets[:, None]), axis=1)


def success_auc(success, steps, max_budget: int) -> float:
    """Area under the success-over-step-budget curve, normalised to [0, 1]: the mean of
    `success_curve` over budgets 1 .. max_budget."""
    return float(np.mean(success_curve(success, steps, max_budget)))


def wall_time_per_episode(total_seconds: float, num_episodes: int) -> float:
    """Seconds of wall time per episode of a batched evaluation."""
    return float(total_seconds) / max(int(num_episodes), 1)


def summarize(records: dict, max_budget: int | None = None) -> dict[str, float]:
    """The standard metrics of one set of episodes: SR, SPL, collision rate, collisions per
    episode, path length
    (all episodes and successful ones), action accuracy (if ``optimal`` is recorded), SoftSPL
    and the distance to goal at the end in actions (``soft_spl``, ``dist_to_goal``; if
    ``geodesic`` and ``final_geodesic`` are recorded) and in metres (``dist_to_goal_m``, if
    ``final_geodesic_m`` is recorded), AUC (if `max_budget` is given) and the episode count."""
    out = {
        "episodes": int(np.size(records["success"])),
        "sr": success_rate(records["success"]),
        "spl": spl(records["success"], records["shortest"], records["steps"]),
        "collision_rate": collision_rate(records["collisions"], records["steps"]),
        "collisions": collisions_per_episode(records["collisions"]),
        "path_length": path_length(records["steps"]),
        "path_length_success": path_length(records["steps"], records["success"]),
    }
    if "optimal" in records:
        out["action_accuracy"] = action_accuracy(records["optimal"], records["steps"])
    if "geodesic" in records and "final_geodesic" in records:
        g, g_t = records["geodesic"], records["final_geodesic"]
        out["soft_spl"] = soft_spl(g, g_t, records["shortest"], records["steps"])
        out["dist_to_goal"] = distance_to_goal(g_t)
    if "final_geodesic_m" in records:
        out["dist_to_goal_m"] = distance_to_goal(records["final_geodesic_m"])
    if max_budget is not None:
        out["auc"] = success_auc(records["success"], records["steps"], max_budget)
    return out
