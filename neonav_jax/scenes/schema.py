"""Scene graphs on disk: `Room` and `SceneObject` dataclasses, JSON load/save, validation.

A room is a rectangle of floor (`floor = (x_min, y_min, x_max, y_max)`, metres) with walls of
`wall_height` standing on its four edges, and objects given as axis-aligned boxes (`center`,
full `size`, metres, z up, z = 0 on the floor's top surface). `parents` are the scene graph's
edges: the ids of the receptacles an object rests on or in (AI2-THOR's `parentReceptacles`);
the reserved id "Floor" stands for the room's floor.

JSON form (``load_room`` / ``save_room``; ``.json`` or ``.json.gz``)::

    {"id": "FloorPlan201", "room_type": "living_room",
     "floor": {"min": [x, y], "max": [x, y]}, "wall_height": 2.5,
     "colors": {"floor": [r, g, b], "wall": [r, g, b], "ceiling": [r, g, b]},   # optional
     "objects": [{"id": "Sofa|1", "category": "Sofa", "center": [x, y, z],
                  "size": [sx, sy, sz], "parents": ["Floor"]}, ...]}

Every problem raises `SceneError` naming the file, the field (``objects[3].size[1]``) and the
reason: missing or unknown field, wrong type, unknown category or room type, NaN/inf, negative
size, an object outside the room, duplicate ids, a dangling or self parent edge.
"""

from __future__ import annotations

import dataclasses
import gzip
import json
import math
from pathlib import Path
from typing import Any

from neonav_jax.scenes.bank import ROOM_TYPES
from neonav_jax.scenes.categories import OBJECT_TYPES

__all__ = [
    "SceneError",
    "SceneObject",
    "Room",
    "FLOOR_PARENT",
    "OUTSIDE_TOLERANCE",
    "DEFAULT_COLORS",
    "room_from_dict",
    "room_to_dict",
    "load_room",
    "save_room",
]

FLOOR_PARENT = "Floor"
# An object is "outside the room" when its centre lies more than this far outside the floor
# rectangle (x, y) or outside [0, wall_height] (z). Windows and mirrors sit inside the walls, so
# a small margin is needed.
OUTSIDE_TOLERANCE = 0.5
DEFAULT_COLORS = {
    "floor": (0.55, 0.45, 0.35),
    "wall": (0.85, 0.83, 0.78),
    "ceiling": (0.95, 0.95, 0.95),
}
_OBJECT_SET = frozenset(OBJECT_TYPES)


class SceneError(ValueError):
    """A malformed scene: ``SceneError(source, field, reason)``; ``str`` reads
    ``"<source>: <field>: <reason>"``."""

    def __init__(self, source: str, field: str, reason: str):
        self.source, self.field, self.reason = str(source), field, reason
        super().__init__(f"{self.source}: {field}: {reason}")


@dataclasses.dataclass(frozen=True)
class SceneObject:
    """One object: an axis-aligned box (metres, z up, z = 0 on the floor) in a room.

    Attributes:
      id: unique within the room (AI2-THOR's objectId for real rooms).
      category: a name in `categories.OBJECT_TYPES`.
      center: ``(x, y, z)`` box centre.
      size: ``(sx, sy, sz)`` full extents, >= 0.
      parents: ids of the receptacles it rests on/in ("Floor" for the floor).
    """

    id: str
    category: str
    center: tuple[float, float, float]
    size: tuple[float, float, float]
    parents: tuple[str, ...] = ()

    @property
    def bottom(self) -> float:
        return self.center[2] - self.size[2] / 2

    @property
    def top(self) -> float:
        return self.center[2] + self.size[2] / 2


@dataclasses.dataclass(frozen=True)
class Room:
    """A room: floor rectangle, walls, colours and objects (see the module docstring).

    Attributes:
      id: scene name, e.g. "FloorPlan201".
      room_type: one of `bank.ROOM_TYPES`.
      floor: ``(x_min, y_min, x_max, y_max)`` metres.
      wall_height: metres (the ceiling's underside).
      objects: the room's objects, in order (this order is the compiled box order).
      colors: RGB in [0, 1] for "floor", "wall", "ceiling".
    """

    id: str
    room_type: str
    floor: tuple[float, float, float, float]
    wall_height: float
    objects: tuple[SceneObject, ...]
    colors: dict[str, tuple[float, float, float]] = dataclasses.field(
        default_factory=lambda: dict(DEFAULT_COLORS)
    )

    @property
    def extent(self) -> tuple[float, float]:
        return self.floor[2] - self.floor[0], self.floor[3] - self.floor[1]


# ---------------------------------------------------------------------------------------------
# Validation helpers: each takes the value, its field path and the source, returns clean data.


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _number(v: Any, field: str, src: str) -> float:
    if not _is_number(v):
        raise SceneError(src, field, f"expected a number, got {type(v).__name__} {v!r}")
    if not math.isfinite(v):
        raise SceneError(src, field, f"must be finite, got {v!r}")
    return float(v)


def _vector(v: Any, n: int, field: str, src: str) -> tuple[float, ...]:
    if not isinstance(v, list | tuple):
        raise SceneError(src, field, f"expected a list of {n} numbers, got {type(v).__name__}")
    if len(v) != n:
        raise SceneError(src, field, f"expected {n} numbers, got {len(v)}")
    return tuple(_number(x, f"{field}[{i}]", src) for i, x in enumerate(v))


def _string(v: Any, field: str, src: str) -> str:
    if not isinstance(v, str):
        raise SceneError(src, field, f"expected a string, got {type(v).__name__} {v!r}")
    if not v:
        raise SceneError(src, field, "must not be empty")
    return v


def _mapping(v: Any, field: str, src: str, required: set, optional: set = frozenset()) -> dict:
    if not isinstance(v, dict):
        raise SceneError(src, field, f"expected an object, got {type(v).__name__}")
    prefix = f"{field}." if field != "<root>" else ""
    for k in sorted(required - set(v)):
        raise SceneError(src, f"{prefix}{k}", "missing field")
    for k in sorted(set(v) - required - set(optional)):
        raise SceneError(src, f"{prefix}{k}", "unknown field")
    return v


_ROOM_KEYS = {"id", "room_type", "floor", "wall_height", "objects"}
_OBJECT_KEYS = {"id", "category", "center", "size", "parents"}


def room_from_dict(data: Any, source: str = "<dict>") -> Room:
    """Validate a JSON-like dict and build a `Room`; raises `SceneError` on any problem."""
    src = str(source)
    _mapping(data, "<root>", src, _ROOM_KEYS, {"colors", "schema_version"})
    rid = _string(data["id"], "id", src)
    rtype = _string(data["room_type"], "room_type", src)
    if rtype not in ROOM_TYPES:
        raise SceneError(src, "room_type", f"unknown room type {rtype!r}; expected {ROOM_TYPES}")
    fl = _mapping(data["floor"], "floor", src, {"min", "max"})
    lo = _vector(fl["min"], 2, "floor.min", src)
    hi = _vector(fl["max"], 2, "floor.max", src)
    for i in range(2):
        if hi[i] <= lo[i]:
            raise SceneError(src, f"floor.max[{i}]", f"must exceed floor.min[{i}] = {lo[i]}")
    wall_h = _number(data["wall_height"], "wall_height", src)
    if wall_h <= 0:
        raise SceneError(src, "wall_height", f"must be positive, got {wall_h}")
    colors = dict(DEFAULT_COLORS)
    if "colors" in data:
        cs = _mapping(data["colors"], "colors", src, set(), set(DEFAULT_COLORS))
        for k, v in cs.items():
            rgb = _vector(v, 3, f"colors.{k}", src)
            for i, x in enumerate(rgb):
                if not 0.0 <= x <= 1.0:
                    raise SceneError(src, f"colors.{k}[{i}]", f"must lie in [0, 1], got {x}")
            colors[k] = rgb
    objs_raw = data["objects"]
    if not isinstance(objs_raw, list):
        raise SceneError(src, "objects", f"expected a list, got {type(objs_raw).__name__}")
    objects, seen = [], {}
    tol = OUTSIDE_TOLERANCE
    for n, o in enumerate(objs_raw):
        f = f"objects[{n}]"
        _mapping(o, f, src, _OBJECT_KEYS - {"parents"}, {"parents"})
        oid = _string(o["id"], f"{f}.id", src)
        if oid == FLOOR_PARENT:
            raise SceneError(src, f"{f}.id", f"{FLOOR_PARENT!r} is reserved for the floor")
        if oid in seen:
            raise SceneError(src, f"{f}.id", f"duplicate id {oid!r} (also objects[{seen[oid]}])")
        seen[oid] = n
        cat = _string(o["category"], f"{f}.category", src)
        if cat not in _OBJECT_SET:
            import difflib

            close = difflib.get_close_matches(cat, OBJECT_TYPES, n=3)
            raise SceneError(src, f"{f}.category", f"unknown category {cat!r}; close: {close}")
        center = _vector(o["center"], 3, f"{f}.center", src)
        size = _vector(o["size"], 3, f"{f}.size", src)
        for i, s in enumerate(size):
            if s < 0:
                raise SceneError(src, f"{f}.size[{i}]", f"negative size {s}")
        for i, (a, b) in enumerate(((lo[0], hi[0]), (lo[1], hi[1]), (0.0, wall_h))):
            if not a - tol <= center[i] <= b + tol:
                raise SceneError(
                    src,
                    f"{f}.center[{i}]",
                    f"object outside the room: {center[i]:.3f} not in [{a:.3f}, {b:.3f}] "
                    f"(+- {tol} m)",
                )
        parents = o.get("parents", [])
        if not isinstance(parents, list):
            raise SceneError(src, f"{f}.parents", f"expected a list, got {type(parents).__name__}")
        parents = tuple(_string(p, f"{f}.parents[{i}]", src) for i, p in enumerate(parents))
        objects.append(SceneObject(oid, cat, center, size, parents))
    for n, obj in enumerate(objects):
        for i, p in enumerate(obj.parents):
            if p == obj.id:
                raise SceneError(src, f"objects[{n}].parents[{i}]", "self edge")
            if p != FLOOR_PARENT and p not in seen:
                raise SceneError(src, f"objects[{n}].parents[{i}]", f"dangling edge to {p!r}")
    return Room(rid, rtype, (lo[0], lo[1], hi[0], hi[1]), wall_h, tuple(objects), colors)


def _r(x: float) -> float:
    return round(float(x), 4)


def room_to_dict(room: Room) -> dict:
    """The JSON-ready dict of `room` (inverse of `room_from_dict`, numbers rounded to 0.1 mm)."""
    return {
        "id": room.id,
        "room_type": room.room_type,
        "floor": {
            "min": [_r(room.floor[0]), _r(room.floor[1])],
            "max": [_r(room.floor[2]), _r(room.floor[3])],
        },
        "wall_height": _r(room.wall_height),
        "colors": {k: [_r(c) for c in v] for k, v in room.colors.items()},
        "objects": [
            {
                "id": o.id,
                "category": o.category,
                "center": [_r(c) for c in o.center],
                "size": [_r(s) for s in o.size],
                "parents": list(o.parents),
            }
            for o in room.objects
        ],
    }


def _open(path: Path, mode: str):
    return gzip.open(path, mode + "t") if path.suffix == ".gz" else open(path, mode)


def load_room(path: str | Path) -> Room:
    """Read and validate one room from JSON (``.json`` or ``.json.gz``)."""
    path = Path(path)
    try:
        with _open(path, "r") as f:
            data = json.load(f)
    except FileNotFoundError:
        raise SceneError(path, "<file>", "no such file") from None
    except (json.JSONDecodeError, UnicodeDecodeError, OSError) as e:
        raise SceneError(path, "<file>", f"not valid JSON: {e}") from None
    return room_from_dict(data, source=str(path))


def save_room(room: Room, path: str | Path) -> None:
    """Write `room` as JSON (gzipped when `path` ends in ``.gz``)."""
    path = Path(path)
    with _open(path, "w") as f:
        json.dump(room_to_dict(room), f, indent=1)
