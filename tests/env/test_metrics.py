"""Metrics on hand-made episodes whose values are worked out by hand."""

import numpy as np
import pytest

from neonav_jax.env import metrics

# Four episodes: (success, shortest, steps, collisions, optimal)
#   A: success, shortest 4, took 4  -> SPL 1
#   B: success, shortest 3, took 6  -> SPL 0.5
#   C: failure, shortest 5, took 10 -> SPL 0
#   D: success, shortest 8, took 2 (cannot be shorter than shortest; max() guards) -> SPL 1
REC = {
    "success": np.array([True, True, False, True]),
    "shortest": np.array([4, 3, 5, 8]),
    "steps": np.array([4, 6, 10, 2]),
    "collisions": np.array([0, 3, 5, 0]),
    "optimal": np.array([4, 3, 2, 2]),
}


def test_success_rate_and_spl():
    assert metrics.success_rate(REC["success"]) == pytest.approx(0.75)
    assert metrics.spl(REC["success"], REC["shortest"], REC["steps"]) == pytest.approx(
        (1 + 0.5 + 0 + 1) / 4
    )


def test_collisions_path_accuracy():
    # per-episode rates 0, 0.5, 0.5, 0
    assert metrics.collision_rate(REC["collisions"], REC["steps"]) == pytest.approx(0.25)
    assert metrics.collisions_per_episode(REC["collisions"]) == pytest.approx(2.0)
    assert metrics.path_length(REC["steps"]) == pytest.approx(5.5)
    assert metrics.path_length(REC["steps"], REC["success"]) == pytest.approx(4.0)
    assert metrics.action_accuracy(REC["optimal"], REC["steps"]) == pytest.approx(11 / 22)


def test_success_curve_and_auc():
    curve = metrics.success_curve(REC["success"], REC["steps"], 6)
    # successes end at steps 4, 6, 2: SR(b) for b = 1..6
    np.testing.assert_allclose(curve, [0, 0.25, 0.25, 0.5, 0.5, 0.75])
    assert metrics.success_auc(REC["success"], REC["steps"], 6) == pytest.approx(2.25 / 6)


def test_summarize_and_wall_time():
    s = metrics.summarize(REC, max_budget=6)
    assert s["episodes"] == 4 and s["sr"] == pytest.approx(0.75)
    assert s["auc"] == pytest.approx(2.25 / 6)
    assert metrics.wall_time_per_episode(3.0, 4) == pytest.approx(0.75)


def test_empty_is_nan():
    assert np.isnan(metrics.success_rate(np.array([], bool)))
    assert np.isnan(metrics.spl([], [], []))


# ------------------------------------------------------------ SoftSPL and distance to goal
# Hand-worked episodes with Stop counted (success on Stop): the start is d_0 = 4 actions
# (moves and turns) from the success region, so shortest = l = d_0 + 1 = 5 (SPL's length,
# the Stop included) and p = steps (the Stop included). SoftSPL per episode:
# max(0, 1 - d_T / d_0) * l / max(l, p).
#   stop at the start:          p 1,  d_T 4   -> progress 0,    SoftSPL 0,              SPL 0
#   stop one step short:        p 4,  d_T 1   -> progress 0.75, SoftSPL 0.75 * 5/5,     SPL 0
#   one step short, wandering:  p 10, d_T 1   -> progress 0.75, SoftSPL 0.75 * 5/10,    SPL 0
#   success by a detour:        p 8,  d_T 0   -> progress 1,    SoftSPL 5/8 = SPL 5/8
#   walked away (d_T > d_0):    p 6,  d_T 6   -> progress clipped to 0, SoftSPL 0
#   ended unreachable:          p 3,  d_T UNREACHABLE -> no progress, SoftSPL 0
SOFT = {
    "success": np.array([False, False, False, True, False, False]),
    "geodesic": np.array([4, 4, 4, 4, 4, 4]),
    "final_geodesic": np.array([4, 1, 1, 0, 6, metrics.UNREACHABLE]),
    "shortest": np.array([5, 5, 5, 5, 5, 5]),
    "steps": np.array([1, 4, 10, 8, 6, 3]),
    "collisions": np.zeros(6, int),
}
SOFT_PER_EPISODE = [0.0, 0.75, 0.375, 5 / 8, 0.0, 0.0]
# The same ends in metres (moves only, 0.25 m each; a turn is no distance): d_T of 4 actions
# as 3 moves and a turn, 1 as a move, 1 as a turn, 0, 6 as 4 moves and 2 turns, unreachable.
FINAL_M = np.array([0.75, 0.25, 0.0, 0.0, 1.0, float(metrics.UNREACHABLE)])


@pytest.mark.parametrize("i", range(6))
def test_soft_spl_of_each_hand_worked_episode(i):
    one = {k: v[i : i + 1] for k, v in SOFT.items()}
    got = metrics.soft_spl(one["geodesic"], one["final_geodesic"], one["shortest"], one["steps"])
    assert got == pytest.approx(SOFT_PER_EPISODE[i])


def test_soft_spl_averages_like_spl_and_equals_it_on_successes():
    r = SOFT
    got = metrics.soft_spl(r["geodesic"], r["final_geodesic"], r["shortest"], r["steps"])
    assert got == pytest.approx(sum(SOFT_PER_EPISODE) / 6)
    assert metrics.spl(r["success"], r["shortest"], r["steps"]) == pytest.approx(5 / 8 / 6)
    ok = r["success"]  # the detour: SoftSPL == SPL == d_0 + 1 over p
    assert metrics.soft_spl(
        r["geodesic"][ok], r["final_geodesic"][ok], r["shortest"][ok], r["steps"][ok]
    ) == pytest.approx(metrics.spl(r["success"][ok], r["shortest"][ok], r["steps"][ok]))
    assert metrics.success_rate(r["success"][:1]) == 0.0  # the stop at the start fails


def test_soft_spl_success_on_arrival():
    """The no-stop variant: l = d_0 = 4 (no Stop to count). One step short after 6 actions:
    0.75 * 4 / max(6, 4) = 0.5; one step short after 3 actions: 0.75 * 4 / 4; arriving by
    the shortest path (p 4, d_T 0): 1."""
    got = [
        metrics.soft_spl([4], [1], [4], [6]),
        metrics.soft_spl([4], [1], [4], [3]),
        metrics.soft_spl([4], [0], [4], [4]),
    ]
    assert got == pytest.approx([0.5, 0.75, 1.0])


def test_distance_to_goal():
    d = SOFT["final_geodesic"]  # 4, 1, 1, 0, 6 and one unreachable (left out)
    assert metrics.distance_to_goal(d) == pytest.approx(12 / 5)
    # metres: (0.75 + 0.25 + 0 + 0 + 1.0) / 5, not 0.25 m per action (12 / 5 * 0.25 = 0.6)
    assert metrics.distance_to_goal(FINAL_M) == pytest.approx(0.4)
    with pytest.raises(TypeError):  # no action count turned into metres any more
        metrics.distance_to_goal(d, metres=True)
    assert np.isnan(metrics.distance_to_goal([metrics.UNREACHABLE]))
    assert np.isnan(metrics.distance_to_goal([float(metrics.UNREACHABLE)]))
    assert np.isnan(metrics.soft_spl([], [], [], []))
    assert np.isnan(metrics.distance_to_goal([]))


def test_summarize_soft_spl_and_distance():
    s = metrics.summarize(SOFT)
    assert s["soft_spl"] == pytest.approx(sum(SOFT_PER_EPISODE) / 6)
    assert s["dist_to_goal"] == pytest.approx(2.4)
    assert "dist_to_goal_m" not in s  # no metres recorded: none made up from the actions
    s = metrics.summarize({**SOFT, "final_geodesic_m": FINAL_M})
    assert s["dist_to_goal"] == pytest.approx(2.4) and s["dist_to_goal_m"] == pytest.approx(0.4)
    # records without the final distance (an env without `geodesic_distance`): left out
    assert not {"soft_spl", "dist_to_goal", "dist_to_goal_m"} & set(metrics.summarize(REC))


def test_tables_carry_soft_spl_and_distance(toy_bank):
    """summary_tables / comparison_markdown / records_to_json on the hand-worked episodes,
    split over two room types (kitchen: episodes 0-2, living room: 3-5)."""
    from neonav_jax import rollouts

    n = 6
    rec = dict(SOFT)
    rec.update(
        final_geodesic_m=FINAL_M,
        geodesic_m=np.full(n, 0.75),
        scene=np.zeros(n, int),
        target=np.zeros(n, int),
        room_type=np.array([0, 0, 0, 1, 1, 1]),
        target_id=np.zeros(n, int),
        start=np.zeros((n, 3), int),
        goal=np.zeros((n, 3), int),
        optimal=np.zeros(n, int),
        max_steps=10,
    )
    t = rollouts.summary_tables(rec, toy_bank)
    kitchen, living = t["by_room_type"]["kitchen"], t["by_room_type"]["living_room"]
    assert kitchen["soft_spl"] == pytest.approx((0 + 0.75 + 0.375) / 3)
    assert kitchen["dist_to_goal"] == pytest.approx(2.0)  # (4 + 1 + 1) / 3
    assert living["soft_spl"] == pytest.approx(5 / 8 / 3)
    assert living["dist_to_goal"] == pytest.approx(3.0)  # (0 + 6) / 2, unreachable left out
    assert kitchen["dist_to_goal_m"] == pytest.approx(1 / 3)  # (0.75 + 0.25 + 0) / 3
    assert living["dist_to_goal_m"] == pytest.approx(0.5)  # (0 + 1.0) / 2
    assert t["by_room_type"]["average"]["dist_to_goal_m"] == pytest.approx((1 / 3 + 0.5) / 2)
    assert t["overall"]["soft_spl"] == pytest.approx(sum(SOFT_PER_EPISODE) / 6)
    md = t["markdown"]
    assert "SoftSPL %" in md and "| to goal (actions) | to goal (m) |" in md
    assert "| kitchen | 3 | 0.0 | 0.0 | 37.5 | 2.00 | 0.33 |" in md
    assert "SoftSPL 29.2 %, distance to goal at the end 2.40 actions (0.40 m)" in md
    cmp = rollouts.comparison_markdown({"hand": t})  # the headline: metres, labelled
    assert "| SoftSPL % | to goal (m) |" in cmp and " | 29.2 | 0.40 | " in cmp
    rows = rollouts.records_to_json(rec, toy_bank)
    assert [r["final_geodesic"] for r in rows] == [4, 1, 1, 0, 6, -1]
    assert [r["final_geodesic_m"] for r in rows] == [0.75, 0.25, 0.0, 0.0, 1.0, -1.0]
    assert all(r["geodesic"] == 4 and r["geodesic_m"] == 0.75 for r in rows)
