"""Procedural rooms: padded shapes, connectivity, goals, and statistics close to iTHOR's."""

import jax
import networkx as nx
import numpy as np
import pytest

from neonav_jax.scenes import ROOM_TYPES, compile_bank, concat_banks, load_ithor
from neonav_jax.scenes.procedural import default_shapes, sample_rooms
from neonav_jax.scenes.stats import per_scene, per_type

N_PER_TYPE = 48

# One worker runs this module (`make test`: --dist loadgroup): its 192 sampled rooms and the
# iTHOR bank are module fixtures, built once instead of once per xdist worker (~20 s each).
pytestmark = pytest.mark.xdist_group("procedural")


@pytest.fixture(scope="module")
def proc():
    types = np.repeat(np.arange(4), N_PER_TYPE)
    return sample_rooms(jax.random.key(0), len(types), types)


@pytest.fixture(scope="module")
def ithor():
    return compile_bank(load_ithor("all"))


def test_shapes_match_ithor_bank(proc, ithor):
    assert proc.grid_shape == ithor.grid_shape
    assert proc.max_boxes == ithor.max_boxes == default_shapes()["boxes"]
    assert proc.goal_pose.shape[2:] == ithor.goal_pose.shape[2:]
    both = concat_banks(ithor, proc)
    assert both.num_scenes == 120 + proc.num_scenes and len(both.scene_names) == both.num_scenes


def test_connected_free_region_and_goals(proc):
    s = per_scene(proc)
    assert (s["free_cells"] > 0).all()
    assert (s["targets_with_goal"] == s["targets"]).all() and (s["targets"] > 0).all()
    free = np.asarray(proc.free)
    for i in range(0, proc.num_scenes, 8):
        g = nx.grid_2d_graph(*free[i].shape)
        g.remove_nodes_from([tuple(c) for c in np.argwhere(~free[i])])
        assert nx.number_connected_components(g) == 1
    pose, valid = np.asarray(proc.goal_pose), np.asarray(proc.goal_valid)
    n, t, gg, _ = pose.shape
    idx = np.nonzero(valid)
    assert free[idx[0], pose[idx][:, 0], pose[idx][:, 1]].all()


def test_boxes_inside_room(proc):
    c, h = np.asarray(proc.box_center), np.asarray(proc.box_half)
    v = np.array(proc.box_valid)
    v[:, :6] = False
    ext = np.asarray(proc.shape)[:, ::-1] * 0.25 + 0.25  # room extent is < (shape + 1) cells
    lo, hi = (c - h)[..., :2], (c + h)[..., :2]
    assert (lo[v] >= -1e-4).all() and (hi[v] <= np.repeat(ext[:, None], c.shape[1], 1)[v]).all()
    assert (h[v] >= 0).all()


def test_statistics_within_20_percent_of_ithor(proc, ithor):
    ref, got = per_type(ithor), per_type(proc)
    for name in ROOM_TYPES:
        for key in ("objects", "free_fraction"):
            rel = got[name][key] / ref[name][key] - 1
            assert abs(rel) < 0.2, (name, key, ref[name][key], got[name][key])


def test_deterministic_and_key_dependent():
    a = sample_rooms(jax.random.key(1), 4, "bathroom")
    b = sample_rooms(jax.random.key(1), 4, "bathroom")
    c = sample_rooms(jax.random.key(2), 4, "bathroom")
    np.testing.assert_array_equal(np.asarray(a.box_center), np.asarray(b.box_center))
    assert not np.array_equal(np.asarray(a.box_center), np.asarray(c.box_center))
    assert set(np.asarray(a.room_type).tolist()) == {3}
    with pytest.raises(ValueError, match="room type"):
        sample_rooms(jax.random.key(0), 2, "garage")
    with pytest.raises(ValueError, match="batch_size=0"):
        sample_rooms(jax.random.key(0), 2, "kitchen", batch_size=0)


def test_eight_headings():
    from neonav_jax.scenes.grid import GridOptions

    b = sample_rooms(jax.random.key(3), 4, "kitchen", options=GridOptions(n_headings=8))
    pose, valid = np.asarray(b.goal_pose), np.asarray(b.goal_valid)
    assert b.n_headings == 8 and valid.any() and pose[..., 2].max() < 8


def test_a_room_is_the_same_in_a_bank_of_any_size():
    """Room i comes from the i-th key of the bank's split, drawn 8 rooms per call of one
    program: a bank of 3 is the first 3 rooms of a bank of 10 (two calls, the last padded)."""
    a = sample_rooms(jax.random.key(5), 3, "kitchen")
    b = sample_rooms(jax.random.key(5), 10, "kitchen")
    assert b.num_scenes == 10 and len(b.scene_names) == 10 and b.scene_names[:3] == a.scene_names
    for name in ("free", "goal_pose", "goal_valid", "box_center", "box_valid", "shape"):
        first = np.asarray(getattr(b, name))[:3]
        np.testing.assert_array_equal(np.asarray(getattr(a, name)), first)
    # the padded tail holds real rooms of their own keys, not copies of the last one
    assert not np.array_equal(np.asarray(b.box_center[8]), np.asarray(b.box_center[9]))
