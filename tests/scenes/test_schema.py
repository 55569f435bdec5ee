"""Scene JSON: round trips, the malformed-file corpus, and hypothesis-made mutations."""

import copy
import json
import math
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from neonav_jax.scenes import get_room
from neonav_jax.scenes.schema import SceneError, load_room, room_from_dict, room_to_dict, save_room

CORPUS = Path(__file__).resolve().parents[1] / "data" / "scenes"
EXPECTED = json.loads((CORPUS / "expected_fields.json").read_text())
VALID = json.loads((CORPUS / "valid_tiny.json").read_text())


def test_valid_tiny_loads():
    room = load_room(CORPUS / "valid_tiny.json")
    assert room.id == "Tiny" and len(room.objects) == 3 and room.objects[1].parents == ("Bed|1",)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_corpus_raises_with_field(name):
    path = CORPUS / f"{name}.json"
    with pytest.raises(SceneError) as info:
        load_room(path)
    err = info.value
    assert err.field == EXPECTED[name], str(err)
    assert str(path) in str(err) and err.reason


@pytest.mark.parametrize("name", ["FloorPlan1", "FloorPlan227", "FloorPlan330", "FloorPlan415"])
def test_round_trip(tmp_path, name):
    room = get_room(name)
    for suffix in (".json", ".json.gz"):
        path = tmp_path / f"{name}{suffix}"
        save_room(room, path)
        again = load_room(path)
        assert room_to_dict(again) == room_to_dict(room)
        assert again.objects == room.objects and again.floor == room.floor


def _paths(d, prefix=""):
    """(path, container, key) for every value in the JSON tree."""
    items = d.items() if isinstance(d, dict) else enumerate(d)
    for k, v in items:
        p = (f"{prefix}.{k}" if prefix else k) if isinstance(d, dict) else f"{prefix}[{k}]"
        yield p, d, k
        if isinstance(v, dict | list):
            yield from _paths(v, p)


NUMERIC = [p for p, c, k in _paths(VALID) if isinstance(c[k], float | int)]
REQUIRED = [p for p, c, k in _paths(VALID) if isinstance(c, dict) and k != "parents"]


def _get(d, path):
    for p, c, k in _paths(d):
        if p == path:
            return c, k
    raise KeyError(path)


@st.composite
def mutations(draw):
    d = copy.deepcopy(VALID)
    kind = draw(
        st.sampled_from(
            [
                "delete",
                "nan",
                "type",
                "negative",
                "outside",
                "category",
                "duplicate",
                "dangling",
                "extra",
            ]
        )
    )
    obj = draw(st.integers(0, len(d["objects"]) - 1))
    if kind == "delete":
        path = draw(st.sampled_from(REQUIRED))
        c, k = _get(d, path)
        del c[k]
    elif kind == "nan":
        path = draw(st.sampled_from(NUMERIC))
        c, k = _get(d, path)
        c[k] = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
    elif kind == "type":
        path = draw(st.sampled_from(NUMERIC + ["id", "room_type", f"objects[{obj}].category"]))
        c, k = _get(d, path)
        bad = [None, [1.0], {"x": 1}, True] + (["1.5"] if isinstance(c[k], float | int) else [3])
        c[k] = draw(st.sampled_from(bad))
    elif kind == "negative":
        i = draw(st.integers(0, 2))
        path = f"objects[{obj}].size[{i}]"
        d["objects"][obj]["size"][i] = -draw(st.floats(1e-3, 100))
    elif kind == "outside":
        i = draw(st.integers(0, 2))
        path = f"objects[{obj}].center[{i}]"
        d["objects"][obj]["center"][i] = draw(st.sampled_from([-1, 1])) * draw(st.floats(5, 1e6))
    elif kind == "category":
        path = f"objects[{obj}].category"
        d["objects"][obj]["category"] = draw(st.sampled_from(["bed", "Wall", "Floor", "Robot", ""]))
    elif kind == "duplicate":
        other = (obj + 1) % len(d["objects"])
        d["objects"][other]["id"] = d["objects"][obj]["id"]
        path = f"objects[{max(obj, other)}].id"
    elif kind == "dangling":
        path = f"objects[{obj}].parents[0]"
        d["objects"][obj]["parents"] = [draw(st.sampled_from(["Nope|1", "floor", "Bed"]))]
    else:
        path = f"objects[{obj}].{draw(st.sampled_from(['colour', 'Size', 'mass']))}"
        d["objects"][obj][path.rsplit(".", 1)[1]] = 1.0
    return d, path


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutations())
def test_mutations_raise_scene_error_naming_the_field(case):
    d, path = case
    with pytest.raises(SceneError) as info:
        room_from_dict(d, source="mutant.json")
    f = info.value.field
    assert f == path or f.startswith((path + "[", path + ".")), (path, str(info.value))
    assert "mutant.json" in str(info.value)
