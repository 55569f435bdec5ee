"""Small hand-made SceneBanks (walls, floor and ceiling as boxes) for the env tests."""

from __future__ import annotations

import functools
import types

import numpy as np
import pytest

from neonav_jax.scenes.bank import CELL_SIZE, SceneBank

WALL_H = 2.5
T_WALL = 0.1


def room_boxes(rows: int, cols: int, objects):
    """Floor, ceiling, four walls, then `objects` [(cx, cy, cz, hx, hy, hz, category)]."""
    w, d = cols * CELL_SIZE, rows * CELL_SIZE
    boxes = [
        (w / 2, d / 2, -0.05, w / 2 + T_WALL, d / 2 + T_WALL, 0.05, 0),  # floor
        (w / 2, d / 2, WALL_H + 0.05, w / 2 + T_WALL, d / 2 + T_WALL, 0.05, 2),  # ceiling
        (-T_WALL / 2, d / 2, WALL_H / 2, T_WALL / 2, d / 2, WALL_H / 2, 1),
        (w + T_WALL / 2, d / 2, WALL_H / 2, T_WALL / 2, d / 2, WALL_H / 2, 1),
        (w / 2, -T_WALL / 2, WALL_H / 2, w / 2, T_WALL / 2, WALL_H / 2, 1),
        (w / 2, d + T_WALL / 2, WALL_H / 2, w / 2, T_WALL / 2, WALL_H / 2, 1),
    ]
    return boxes + list(objects)


def make_bank(specs, H=None, W=None, K=None, T=None, G=None) -> SceneBank:
    """A bank from specs: dicts with rows, cols, objects (boxes as in `room_boxes`, footprint
    blocks cells whose centre it covers when the box reaches below 1 m), targets: a list of
    (category, box index (into the full box list), [(row, col, heading), ...])."""
    n = len(specs)
    H = H or max(s["rows"] for s in specs) + 1
    W = W or max(s["cols"] for s in specs) + 2
    all_boxes = [room_boxes(s["rows"], s["cols"], s["objects"]) for s in specs]
    K = K or max(len(b) for b in all_boxes) + 1
    T = T or max(len(s["targets"]) for s in specs) + 1
    G = G or max(len(g) for s in specs for _, _, g in s["targets"]) + 1
    free = np.zeros((n, H, W), bool)
    bc = np.zeros((n, K, 3), np.float32)
    bh = np.zeros((n, K, 3), np.float32)
    bcat = np.full((n, K), -1, np.int32)
    bcol = np.zeros((n, K, 3), np.float32)
    bval = np.zeros((n, K), bool)
    bblk = np.zeros((n, K), bool)
    tcat = np.full((n, T), -1, np.int32)
    tbox = np.full((n, T), -1, np.int32)
    gpose = np.zeros((n, T, G, 3), np.int32)
    gval = np.zeros((n, T, G), bool)
    palette = np.random.default_rng(1).uniform(0.2, 1.0, (64, 3)).astype(np.float32)
    for i, (s, boxes) in enumerate(zip(specs, all_boxes, strict=True)):
        r, c = s["rows"], s["cols"]
        free[i, :r, :c] = True
        for k, (cx, cy, cz, hx, hy, hz, cat) in enumerate(boxes):
            bc[i, k] = cx, cy, cz
            bh[i, k] = hx, hy, hz
            bcat[i, k] = cat
            bcol[i, k] = palette[cat]
            bval[i, k] = True
            bblk[i, k] = (2 <= k < 6) or (k >= 6 and cz - hz < 1.0)
            if k >= 6 and cz - hz < 1.0:
                ys = (np.arange(r) + 0.5) * CELL_SIZE
                xs = (np.arange(c) + 0.5) * CELL_SIZE
                inside = (np.abs(ys[:, None] - cy) < hy) & (np.abs(xs[None] - cx) < hx)
                free[i, :r, :c] &= ~inside
        for t, (cat, box, goals) in enumerate(s["targets"]):
            tcat[i, t] = cat
            tbox[i, t] = box
            for g, pose in enumerate(goals):
                gpose[i, t, g] = pose
                gval[i, t, g] = True
    return SceneBank(
        free=free,
        origin=np.zeros((n, 2), np.float32),
        shape=np.array([[s["rows"], s["cols"]] for s in specs], np.int32),
        box_center=bc,
        box_half=bh,
        box_category=bcat,
        box_color=bcol,
        box_valid=bval,
        box_blocks=bblk,
        target_id=np.where(tcat >= 0, np.arange(T)[None], -1).astype(np.int32),
        target_category=tcat,
        target_box=tbox,
        goal_pose=gpose,
        goal_valid=gval,
        room_type=np.arange(n, dtype=np.int32) % 4,
        wall_height=np.full((n,), WALL_H, np.float32),
        scene_names=tuple(f"Toy{i}" for i in range(n)),
    )


# Scene 0: 6 x 8 cells; a table (cat 10) in the middle blocks cells rows 2-3, cols 3-4; a
# shelf (cat 11) hanging high (does not block). Target slot 0: the table, goal facing it
# from the west (row 2, col 2, heading 0 = +x). Slot 1: a box (cat 12) in the corner.
SCENE0 = {
    "rows": 6,
    "cols": 8,
    "objects": [
        (1.0, 0.75, 0.4, 0.25, 0.25, 0.4, 10),  # table: x 0.75-1.25 (cols 3,4), y 0.5-1.0
        (1.9, 1.4, 1.8, 0.1, 0.1, 0.1, 11),  # high shelf
        (0.125, 1.375, 0.3, 0.1, 0.1, 0.3, 12),  # small box at row 5, col 0
    ],
    "targets": [
        (10, 6, [(2, 2, 0), (1, 5, 2)]),
        (12, 8, [(4, 0, 1)]),
    ],
}
# Scene 1: a corridor 3 x 9 with a wall stub (cat 1) blocking col 4 in rows 0-1.
SCENE1 = {
    "rows": 3,
    "cols": 9,
    "objects": [(1.125, 0.25, 1.0, 0.125, 0.25, 1.0, 1), (2.0, 0.6, 0.2, 0.1, 0.1, 0.2, 13)],
    "targets": [(13, 7, [(2, 8, 3), (2, 7, 0)])],
}
# Scene 2: 7 x 7 open room with two objects.
SCENE2 = {
    "rows": 7,
    "cols": 7,
    "objects": [
        (0.875, 0.875, 0.5, 0.125, 0.125, 0.5, 14),
        (1.5, 0.3, 0.8, 0.2, 0.2, 0.2, 15),
    ],
    "targets": [(14, 6, [(3, 2, 0), (2, 3, 1)]), (15, 7, [(3, 6, 3)])],
}


@pytest.fixture(scope="package")  # built once for tests/env
def toy_bank() -> SceneBank:
    return make_bank([SCENE0, SCENE1, SCENE2])


@pytest.fixture(scope="package")
def bank_of():
    """`make_bank` (and `room_boxes`), for tests that draw rooms of their own."""
    return types.SimpleNamespace(make_bank=make_bank, room_boxes=room_boxes)


# ------------------------------------------------------------------ an independent expert
_MOVE_4 = {  # heading -> (d_row, d_col) of MoveAhead, written out by hand (interfaces.md)
    0: (0, 1),
    1: (1, 0),
    2: (0, -1),
    3: (-1, 0),
}


def _dirs(n_headings):
    """(d_row, d_col) of MoveAhead per heading; for 8 headings the diagonals in between."""
    if n_headings == 4:
        return dict(_MOVE_4)
    out = {}
    for h in range(8):
        a = _MOVE_4[h // 2]
        b = _MOVE_4[(h // 2 + 1) % 4]
        out[h] = a if h % 2 == 0 else (a[0] + b[0], a[1] + b[1])
    return out


def reference_moves(n_headings):
    """Per heading, the (d_row, d_col) of MoveAhead, MoveBack, MoveLeft, MoveRight."""
    fwd = _dirs(n_headings)
    return {
        h: [
            fwd[h],
            (-fwd[h][0], -fwd[h][1]),
            fwd[(h + n_headings // 4) % n_headings],
            fwd[(h - n_headings // 4) % n_headings],
        ]
        for h in range(n_headings)
    }


def reference_step(free, n_headings, h, r, c, a):
    """(h, r, c) after action a in [0, 6) (the six moves and turns); blocked moves stay."""
    h_cells, w_cells = free.shape

    def ok(r, c):
        return 0 <= r < h_cells and 0 <= c < w_cells and bool(free[r, c])

    if a == 4:
        return (h + 1) % n_headings, r, c
    if a == 5:
        return (h - 1) % n_headings, r, c
    dr, dc = reference_moves(n_headings)[h][a]
    if not ok(r + dr, c + dc) or (dr and dc and not (ok(r + dr, c) and ok(r, c + dc))):
        return h, r, c
    return h, r + dr, c + dc


@functools.lru_cache(maxsize=256)
def _reference_graph(free_bytes, shape, n_headings):
    """The reversed (heading, row, col) state graph of one scene, as a sparse matrix."""
    import scipy.sparse as sp

    free = np.frombuffer(free_bytes, bool).reshape(shape)
    h_cells, w_cells = shape

    def idx(h, r, c):
        return (h * h_cells + r) * w_cells + c

    src, dst = [], []
    for h in range(n_headings):
        for r in range(h_cells):
            for c in range(w_cells):
                if not free[r, c]:
                    continue
                for a in range(6):
                    h2, r2, c2 = reference_step(free, n_headings, h, r, c, a)
                    if (h2, r2, c2) != (h, r, c):
                        src.append(idx(h, r, c))
                        dst.append(idx(h2, r2, c2))
    n = n_headings * h_cells * w_cells
    # Reverse edges: distance *to* the region = distance from it on the reversed graph.
    return sp.csr_matrix((np.ones(len(src)), (dst, src)), shape=(n, n))


def reference_distances(free, goals, n_headings, success_distance, tol_deg, bank_headings=4):
    """scipy BFS on the (heading, row, col) state graph, independent of neonav_jax.env.

    free: [H, W] bool; goals: list of (row, col, heading in bank units). Returns [nh, H, W]
    float (inf: unreachable) distances to the set of states where stopping succeeds (near one
    of `goals`: pass one pose for the region of that pose alone).
    """
    from scipy.sparse.csgraph import dijkstra

    free = np.ascontiguousarray(free, bool)
    h_cells, w_cells = free.shape
    g = _reference_graph(free.tobytes(), free.shape, n_headings)
    hh, rr, cc = np.meshgrid(
        np.arange(n_headings), np.arange(h_cells), np.arange(w_cells), indexing="ij"
    )
    inside = np.zeros(hh.shape, bool)
    for gr, gc, gh in goals:
        gh = gh * n_headings // bank_headings
        near = CELL_SIZE * np.hypot(rr - gr, cc - gc) <= success_distance + 1e-6
        dh = np.minimum((hh - gh) % n_headings, (gh - hh) % n_headings) * 360 / n_headings
        inside |= near & (dh < tol_deg - 1e-6)
    inside &= free[None]
    region = np.flatnonzero(inside)
    if not region.size:
        return np.full((n_headings, h_cells, w_cells), np.inf)
    d = dijkstra(g, directed=True, unweighted=True, indices=region, min_only=True)
    return d.reshape(n_headings, h_cells, w_cells)


def reference_optimal(free, ref, n_headings, h, r, c):
    """[7] bool optimal actions at (h, r, c) from a `reference_distances` field: Stop inside
    the region, else the actions whose successor is one closer; none if unreachable."""
    here = ref[h, r, c]
    out = np.zeros(7, bool)
    if not np.isfinite(here):
        return out
    out[6] = here == 0
    if here > 0:
        for a in range(6):
            if ref[reference_step(free, n_headings, h, r, c, a)] == here - 1:
                out[a] = True
    return out


def reference_fields(bank, cfg):
    """Reference fields shaped like `NavEnv.dist` for `cfg` (float, inf: unreachable):
    [N, T, G, nh, H, W] per goal pose (pose mode), [N, T, 1, nh, H, W] per target (object)."""
    free = np.asarray(bank.free)
    poses, valid = np.asarray(bank.goal_pose), np.asarray(bank.goal_valid)
    n, t, g = valid.shape
    g2 = g if cfg.goal_mode == "pose" else 1
    out = np.full((n, t, g2, cfg.n_headings, *free.shape[1:]), np.inf)
    for s in range(n):
        for k in range(t):
            sets = (
                [[tuple(poses[s, k, j])] if valid[s, k, j] else [] for j in range(g)]
                if cfg.goal_mode == "pose"
                else [[tuple(p) for p, v in zip(poses[s, k], valid[s, k], strict=True) if v]]
            )
            for j, goals in enumerate(sets):
                if goals:
                    out[s, k, j] = reference_distances(
                        free[s],
                        goals,
                        cfg.n_headings,
                        cfg.success_distance,
                        cfg.heading_tolerance_deg,
                        bank.n_headings,
                    )
    return out


@pytest.fixture(scope="package")  # built once for tests/env
def reference_bfs():
    return reference_distances


@pytest.fixture(scope="package")  # built once for tests/env
def reference():
    """The independent expert: `distances`, `fields` (shaped like `NavEnv.dist`), `optimal`
    (optimal actions from a reference field) and `step` (the transition)."""
    return types.SimpleNamespace(
        distances=reference_distances,
        fields=reference_fields,
        optimal=reference_optimal,
        step=reference_step,
    )
