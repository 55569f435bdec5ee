"""Derive neonav_jax/scenes/data/ithor_rooms.json.gz from AI2-THOR's object metadata.

    .venv/bin/python scripts/derive_ithor.py [--src ../shared/data/ai2thor-object-metadata.json.gz]

Source: `procthor==0.0.1.dev2` (Apache-2.0), `procthor/databases/ai2thor-object-metadata.json`
(the shared copy is that file gzipped). Its keys `kitchens`, `living_rooms`, `bedrooms`,
`bathrooms` each list 30 scenes, taken to be in FloorPlan order (1-30, 201-230, 301-330,
401-430). Per scene this script:

1. takes the `Floor` object's AABB as the room rectangle and its top as z = 0;
2. maps every other object's AABB from AI2-THOR (x, y up, z) to ours (x, z, y), metres;
3. turns `parentReceptacles` into parent edges (the Floor's id becomes "Floor");
4. drops pickupable objects inside closed containers (a parent that is a Fridge, Drawer,
   Cabinet, Safe or Microwave, or a pickupable object that is itself dropped): invisible from
   outside, they would only inflate the box count (K);
5. drops objects whose centre is more than `schema.OUTSIDE_TOLERANCE` outside the room (one
   Faucet in the whole set) and the edges that pointed at dropped objects;
6. sets the wall height to max(2.5 m, top of the highest object + 5 cm, rounded up to 10 cm).

It also measures, per room type, the statistics the procedural generator draws from (room
extents, per-category counts, sizes, placement kind, heights, parent categories) and the padded
bank shapes, and stores them under "stats". Every room is validated through `schema`.
"""

from __future__ import annotations

import argparse
import collections
import gzip
import hashlib
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from neonav_jax.scenes import categories as C  # noqa: E402
from neonav_jax.scenes import schema  # noqa: E402
from neonav_jax.scenes.bank import CELL_SIZE, ROOM_TYPES  # noqa: E402

KEYS = {
    "kitchen": "kitchens",
    "living_room": "living_rooms",
    "bedroom": "bedrooms",
    "bathroom": "bathrooms",
}
FIRST = {"kitchen": 1, "living_room": 201, "bedroom": 301, "bathroom": 401}
CLOSED_CONTAINERS = {"Fridge", "Drawer", "Cabinet", "Safe", "Microwave"}
ROOM_COLORS = {  # floor, wall, ceiling base colours per room type (jittered per room)
    "kitchen": ((0.62, 0.55, 0.45), (0.88, 0.86, 0.80), (0.95, 0.95, 0.95)),
    "living_room": ((0.50, 0.36, 0.24), (0.80, 0.78, 0.70), (0.95, 0.95, 0.95)),
    "bedroom": ((0.58, 0.44, 0.32), (0.78, 0.82, 0.86), (0.95, 0.95, 0.95)),
    "bathroom": ((0.75, 0.75, 0.78), (0.86, 0.90, 0.92), (0.95, 0.95, 0.95)),
}
DEFAULT_MAX_TARGETS = 5  # 4 per room type + "Table"
DEFAULT_MAX_GOALS = 8
WALL_TOUCH = 0.3  # a floor object within this of a wall counts as "against the wall"
CONTAINED = 0.9  # an object with this share of its footprint inside a larger one is "in" it


def _r(x: float) -> float:
    return round(float(x), 3)


def _colors(name: str, rtype: str) -> dict:
    h = hashlib.md5(name.encode()).digest()
    out = {}
    for i, key in enumerate(("floor", "wall", "ceiling")):
        base = ROOM_COLORS[rtype][i]
        jit = [(h[3 * i + j] / 255.0 - 0.5) * 0.12 for j in range(3)]
        out[key] = [_r(min(1.0, max(0.0, b + d))) for b, d in zip(base, jit, strict=True)]
    return out


def derive_room(scene: list, name: str, rtype: str) -> tuple[dict, dict]:
    floors = [o for o in scene if o["objectType"] == "Floor"]
    assert len(floors) == 1, (name, len(floors))
    fb = floors[0]["axisAlignedBoundingBox"]
    fc, fs = fb["center"], fb["size"]
    x0, x1 = fc["x"] - fs["x"] / 2, fc["x"] + fs["x"] / 2
    y0, y1 = fc["z"] - fs["z"] / 2, fc["z"] + fs["z"] / 2
    ztop = fc["y"] + fs["y"] / 2
    floor_id = floors[0]["objectId"]
    by_id = {o["objectId"]: o for o in scene}
    dropped = collections.Counter()

    def in_closed(o, depth=0) -> bool:
        """A pickupable object in a closed container, or on/in one that is (not via Floor)."""
        if not o.get("pickupable") or depth > 10:
            return False
        for p in o.get("parentReceptacles") or ():
            po = by_id.get(p)
            if po is None:
                continue
            if po["objectType"] in CLOSED_CONTAINERS or in_closed(po, depth + 1):
                return True
        return False

    objs = []
    tol = schema.OUTSIDE_TOLERANCE
    for o in scene:
        if o["objectType"] == "Floor":
            continue
        if in_closed(o):
            dropped["in closed container"] += 1
            continue
        a = o["axisAlignedBoundingBox"]
        c, s = a["center"], a["size"]
        center = [c["x"], c["z"], c["y"] - ztop]
        if not (x0 - tol <= center[0] <= x1 + tol and y0 - tol <= center[1] <= y1 + tol):
            dropped["outside the room"] += 1
            continue
        parents = ["Floor" if p == floor_id else p for p in o.get("parentReceptacles") or ()]
        objs.append(
            {
                "id": o["objectId"],
                "category": o["objectType"],
                "center": [_r(v) for v in center],
                "size": [_r(s["x"]), _r(s["z"]), _r(s["y"])],
                "parents": parents,
            }
        )
    kept = {o["id"] for o in objs}
    for o in objs:
        o["parents"] = [p for p in dict.fromkeys(o["parents"]) if p == "Floor" or p in kept]
    top = max(o["center"][2] + o["size"][2] / 2 for o in objs)
    wall_h = max(2.5, math.ceil((top + 0.05) * 10) / 10)
    room = {
        "id": name,
        "room_type": rtype,
        "floor": {"min": [_r(x0), _r(y0)], "max": [_r(x1), _r(y1)]},
        "wall_height": _r(wall_h),
        "colors": _colors(name, rtype),
        "objects": objs,
    }
    return room, dropped


def _container(o: schema.SceneObject, room: schema.Room) -> schema.SceneObject | None:
    """The largest object whose footprint holds `CONTAINED` of `o`'s footprint, if any."""
    area = o.size[0] * o.size[1]
    best = None
    for x in room.objects:
        if x.id == o.id or x.size[0] * x.size[1] <= area or x.category in C.WALL_HUNG:
            continue
        ov = 1.0
        for i in range(2):
            lo = max(o.center[i] - o.size[i] / 2, x.center[i] - x.size[i] / 2)
            hi = min(o.center[i] + o.size[i] / 2, x.center[i] + x.size[i] / 2)
            ov *= max(hi - lo, 0.0)
        if (
            area > 0
            and ov >= CONTAINED * area
            and (best is None or x.size[0] * x.size[1] > best[0])
        ):
            best = (x.size[0] * x.size[1], x)
    return None if best is None else best[1]


def placement(o: schema.SceneObject, room: schema.Room) -> tuple[str, str | None]:
    """(kind, parent category): 'wall' (hung / fixed to a wall), 'floor' (on the floor), 'on'
    (rests on an object, a parent edge) or 'in' (no edge, but inside a larger object's
    footprint, e.g. a Drawer in a Dresser or a Cabinet in a CounterTop)."""
    if o.category in C.WALL_HUNG:
        return "wall", None
    cats = {x.id: x.category for x in room.objects}
    others = [p for p in o.parents if p != schema.FLOOR_PARENT and p in cats]
    if others:
        return "on", cats[others[0]]
    box = _container(o, room)
    if box is not None:
        return "in", box.category
    if schema.FLOOR_PARENT in o.parents or o.bottom < 0.05:
        return "floor", None
    return "wall", None


def measure_stats(rooms: list[schema.Room]) -> dict:
    stats = {"per_type": {}}
    max_rows = max(int(math.floor((r.floor[3] - r.floor[1]) / CELL_SIZE + 1e-6)) for r in rooms)
    max_cols = max(int(math.floor((r.floor[2] - r.floor[0]) / CELL_SIZE + 1e-6)) for r in rooms)
    stats["bank_shape"] = {
        "rows": max_rows,
        "cols": max_cols,
        "boxes": max(len(r.objects) for r in rooms) + 6,
        "targets": DEFAULT_MAX_TARGETS,
        "goals": DEFAULT_MAX_GOALS,
    }
    for rtype in ROOM_TYPES:
        rs = [r for r in rooms if r.room_type == rtype]
        cats = sorted({o.category for r in rs for o in r.objects})
        per_cat = {}
        for cat in cats:
            counts = [sum(o.category == cat for o in r.objects) for r in rs]
            inst = [(r, o) for r in rs for o in r.objects if o.category == cat]
            places = [placement(o, r) for r, o in inst]
            kinds = collections.Counter(k for k, _ in places)
            kind = kinds.most_common(1)[0][0]
            hsz = np.array([[max(o.size[:2]), min(o.size[:2]), o.size[2]] for _, o in inst])
            bottoms = np.array([o.bottom for _, o in inst])
            near = []
            for r, o in inst:
                gap = min(
                    o.center[0] - o.size[0] / 2 - r.floor[0],
                    r.floor[2] - o.center[0] - o.size[0] / 2,
                    o.center[1] - o.size[1] / 2 - r.floor[1],
                    r.floor[3] - o.center[1] - o.size[1] / 2,
                )
                near.append(gap < WALL_TOUCH)
            parent_cats = collections.Counter(p for k, p in places if k == kind and p)
            cmax = max(counts)
            per_cat[cat] = {
                "presence": [_r(np.mean([c >= i for c in counts])) for i in range(1, cmax + 1)],
                "kind": kind,
                "size_mean": [_r(v) for v in hsz.mean(0)],
                "size_std": [_r(v) for v in hsz.std(0)],
                "size_min": [_r(v) for v in hsz.min(0)],
                "size_max": [_r(v) for v in hsz.max(0)],
                "bottom_mean": _r(bottoms.mean()),
                "bottom_std": _r(bottoms.std()),
                "bottom_min": _r(bottoms.min()),
                "bottom_max": _r(bottoms.max()),
                "against_wall": _r(np.mean(near)),
                "parents": dict(parent_cats.most_common()),
            }
        stats["per_type"][rtype] = {
            "extents": [[_r(r.extent[0]), _r(r.extent[1])] for r in rs],
            "wall_heights": [_r(r.wall_height) for r in rs],
            "objects_mean": _r(np.mean([len(r.objects) for r in rs])),
            "categories": per_cat,
        }
    return stats


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    src = ROOT.parent / "shared/data/ai2thor-object-metadata.json.gz"
    ap.add_argument("--src", default=str(src))
    ap.add_argument("--out", default=str(ROOT / "neonav_jax/scenes/data/ithor_rooms.json.gz"))
    args = ap.parse_args(argv)
    with gzip.open(args.src, "rt") as f:
        meta = json.load(f)
    rooms_json, dropped = [], collections.Counter()
    for rtype in ROOM_TYPES:
        scenes = meta[KEYS[rtype]]
        assert len(scenes) == 30, (rtype, len(scenes))
        for i, scene in enumerate(scenes):
            room, d = derive_room(scene, f"FloorPlan{FIRST[rtype] + i}", rtype)
            rooms_json.append(room)
            dropped.update(d)
    rooms = [schema.room_from_dict(r, source=f"derived {r['id']}") for r in rooms_json]
    out = {
        "version": 1,
        "source": "procthor==0.0.1.dev2 procthor/databases/ai2thor-object-metadata.json "
        "(Apache-2.0, Allen Institute for AI), derived by scripts/derive_ithor.py",
        "rooms": rooms_json,
        "stats": measure_stats(rooms),
    }
    data = json.dumps(out, separators=(",", ":"), sort_keys=False).encode()
    with gzip.GzipFile(args.out, "wb", compresslevel=9, mtime=0) as f:
        f.write(data)
    n_obj = sum(len(r.objects) for r in rooms)
    size = Path(args.out).stat().st_size
    print(
        f"wrote {args.out}: {len(rooms)} rooms, {n_obj} objects, {size / 1024:.0f} KiB; "
        f"dropped {dict(dropped)}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
