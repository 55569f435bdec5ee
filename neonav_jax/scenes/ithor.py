"""The 120 real iTHOR rooms, from the bundled `data/ithor_rooms.json.gz` (no network, no procthor).

Names: kitchens FloorPlan1-30, living rooms FloorPlan201-230, bedrooms FloorPlan301-330,
bathrooms FloorPlan401-430. The paper's split: within each room type the first 20 scenes train
and the last 10 test. Choices are made on a validation split inside the training rooms: "fit"
(the first 16 per type) trains and "val" (the next 4) scores, so that "test" is read once per
chosen recipe (habitat's train / val / test); the final recipes train on all of "train". The
bundled file is derived by `scripts/derive_ithor.py` (see its
docstring for every simplification: floor AABB as the room, objects in closed containers
dropped). Non-rectangular iTHOR rooms are approximated by their floor's bounding rectangle.
"""

from __future__ import annotations

import functools
import gzip
import json
from collections.abc import Sequence
from importlib import resources
from typing import Literal

from neonav_jax.scenes.bank import ROOM_TYPES
from neonav_jax.scenes.schema import Room, room_from_dict

__all__ = ["load_ithor", "get_room", "ithor_names", "bundled_stats", "SPLITS", "FIRST_SCENE"]

FIRST_SCENE = {"kitchen": 1, "living_room": 201, "bedroom": 301, "bathroom": 401}
SCENES_PER_TYPE = 30
TRAIN_PER_TYPE = 20
VAL_PER_TYPE = 4  # the last 4 training rooms of each type: "val"; the first 16: "fit"
SPLITS = ("train", "test", "all", "fit", "val")
Split = Literal["train", "test", "all", "fit", "val"]
DATA_FILE = "ithor_rooms.json.gz"


@functools.lru_cache(maxsize=1)
def _bundle() -> dict:
    ref = resources.files("neonav_jax.scenes") / "data" / DATA_FILE
    with ref.open("rb") as fb, gzip.open(fb, "rt") as f:
        return json.load(f)


@functools.lru_cache(maxsize=1)
def _rooms() -> dict[str, Room]:
    data = _bundle()
    return {r["id"]: room_from_dict(r, source=f"{DATA_FILE}:{r['id']}") for r in data["rooms"]}


def bundled_stats() -> dict:
    """The statistics measured on the iTHOR rooms by the derive script (procedural generator)."""
    return _bundle()["stats"]


def ithor_names(
    split: Split = "all",
    room_types: Sequence[str] | None = None,
) -> list[str]:
    """Scene names of `split` for `room_types` (default all four), in room-type then number
    order."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    types = ROOM_TYPES if room_types is None else tuple(room_types)
    if isinstance(room_types, str):
        types = (room_types,)
    for t in types:
        if t not in ROOM_TYPES:
            raise ValueError(f"unknown room type {t!r}; expected some of {ROOM_TYPES}")
    idx = {
        "train": range(TRAIN_PER_TYPE),
        "test": range(TRAIN_PER_TYPE, SCENES_PER_TYPE),
        "all": range(SCENES_PER_TYPE),
        "fit": range(TRAIN_PER_TYPE - VAL_PER_TYPE),
        "val": range(TRAIN_PER_TYPE - VAL_PER_TYPE, TRAIN_PER_TYPE),
    }[split]
    return [f"FloorPlan{FIRST_SCENE[t] + i}" for t in ROOM_TYPES if t in types for i in idx]


def load_ithor(
    split: Split = "train",
    room_types: Sequence[str] | None = None,
) -> list[Room]:
    """The iTHOR rooms of `split` ("train": first 20 per type, "test": last 10, "all": 30;
    inside "train", "fit": first 16 and "val": the 4 after them).

    Args:
      split: which part of the paper's split.
      room_types: subset of `bank.ROOM_TYPES` (a str or a sequence); None means all four.
    Returns:
      `Room`s in room-type order (kitchen, living_room, bedroom, bathroom), then by number.
    """
    rooms = _rooms()
    return [rooms[n] for n in ithor_names(split, room_types)]


def get_room(name: str) -> Room:
    """One iTHOR room by name, e.g. "FloorPlan201"."""
    rooms = _rooms()
    if name not in rooms:
        raise KeyError(f"no iTHOR room {name!r}; names: FloorPlan1-30, 201-230, 301-330, 401-430")
    return rooms[name]
