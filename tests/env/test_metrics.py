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
