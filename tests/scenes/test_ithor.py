"""All 120 iTHOR rooms load, split correctly, and compile to a sane bank."""

import networkx as nx
import numpy as np
import pytest

from neonav_jax.scenes import ROOM_TYPES, compile_bank, ithor_names, load_ithor
from neonav_jax.scenes import categories as C


@pytest.fixture(scope="module")
def bank():
    return compile_bank(load_ithor("all"))


def test_split_names():
    train, test = ithor_names("train"), ithor_names("test")
    assert len(train) == 80 and len(test) == 40 and not set(train) & set(test)
    assert train[:2] == ["FloorPlan1", "FloorPlan2"] and "FloorPlan20" in train
    assert "FloorPlan21" in test and "FloorPlan430" in test and "FloorPlan420" in train
    assert ithor_names("all", ["bathroom"]) == [f"FloorPlan{401 + i}" for i in range(30)]
    rooms = load_ithor("test", room_types=["bedroom"])
    assert [r.id for r in rooms] == [f"FloorPlan{321 + i}" for i in range(10)]
    assert {r.room_type for r in rooms} == {"bedroom"}
    with pytest.raises(ValueError, match="split"):
        load_ithor("validation")
    with pytest.raises(ValueError, match="room type"):
        load_ithor("all", ["garage"])


def test_validation_split_is_disjoint_from_the_training_and_test_rooms():
    fit, val, test = (set(ithor_names(s)) for s in ("fit", "val", "test"))
    # fit and val partition the training rooms; neither touches a test room
    assert fit | val == set(ithor_names("train")) and not fit & val
    assert not (fit | val) & test
    for t in ROOM_TYPES:  # 16 + 4 of every room type, val the last 4 training rooms
        v = ithor_names("val", [t])
        assert len(ithor_names("fit", [t])) == 16 and len(v) == 4
        assert v == ithor_names("train", [t])[-4:]


def test_all_rooms_compile(bank):
    assert bank.num_scenes == 120
    assert bank.scene_names[0] == "FloorPlan1" and bank.scene_names[-1] == "FloorPlan430"
    np.testing.assert_array_equal(np.asarray(bank.room_type), np.repeat(np.arange(4), 30))
    free = np.asarray(bank.free)
    shape = np.asarray(bank.shape)
    for i in range(bank.num_scenes):
        rows, cols = shape[i]
        assert not free[i, rows:].any() and not free[i, :, cols:].any()
        assert free[i].sum() > 0


def test_one_connected_region(bank):
    free = np.asarray(bank.free)
    for i in range(bank.num_scenes):
        g = nx.grid_2d_graph(*free[i].shape)
        g.remove_nodes_from([tuple(c) for c in np.argwhere(~free[i])])
        assert nx.number_connected_components(g) == 1, bank.scene_names[i]


def test_every_target_has_reachable_goal(bank):
    free = np.asarray(bank.free)
    tid = np.asarray(bank.target_id)
    tbox = np.asarray(bank.target_box)
    cat = np.asarray(bank.box_category)
    pose, valid = np.asarray(bank.goal_pose), np.asarray(bank.goal_valid)
    for i in range(bank.num_scenes):
        rtype = ROOM_TYPES[int(bank.room_type[i])]
        present = set(cat[i][cat[i] >= 0].tolist())
        for name in C.TARGETS_BY_ROOM_TYPE[rtype]:
            if any(C.category_id(c) in present for c in C.TARGET_CATEGORIES[name]):
                assert C.TARGETS.index(name) in tid[i], (bank.scene_names[i], name)
        for t in np.nonzero(tid[i] >= 0)[0]:
            assert valid[i, t].any(), (bank.scene_names[i], C.TARGETS[tid[i, t]])
            assert C.CATEGORIES[cat[i, tbox[i, t]]] in C.TARGET_CATEGORIES[C.TARGETS[tid[i, t]]]
            for r, c, h in pose[i, t][valid[i, t]]:
                assert free[i, r, c] and 0 <= h < bank.n_headings


def test_kitchens_have_their_four_targets(bank):
    tid = np.asarray(bank.target_id)[:30]
    for name in C.TARGETS_BY_ROOM_TYPE["kitchen"]:
        assert (tid == C.TARGETS.index(name)).any(axis=1).all(), name


def test_structural_boxes(bank):
    cat = np.asarray(bank.box_category)
    assert (cat[:, :6] == [C.FLOOR_ID, C.CEILING_ID] + [C.WALL_ID] * 4).all()
    blocks = np.asarray(bank.box_blocks)
    assert blocks[:, 2:6].all() and not blocks[:, :2].any()
    # wall-hung objects never block
    hung = np.isin(cat, [C.category_id(n) for n in C.WALL_HUNG])
    assert hung.any() and not (blocks & hung).any()
