"""Procedural rooms drawn in JAX (jit + vmap) from statistics measured on the 120 iTHOR rooms.

    bank = sample_rooms(jax.random.key(0), 1000, "kitchen")   # or room_type=[n] int array

The statistics (`ithor.bundled_stats()`, written by `scripts/derive_ithor.py`) give, per room
type: the 30 room extents and wall heights, and per category a presence probability for its
1st, 2nd, ... instance, a placement kind ("floor": stands on the floor; "wall": hangs on or is
fixed to a wall at some height; "on": rests on another object; "in": inside a larger one),
size mean/std/min/max (long side, short side, height), bottom-height mean/std/min/max, the
fraction of instances that stand against a wall, and the categories of its receptacles.

A room of type t:
1. extent: a random iTHOR room of type t, scaled by U(0.9, 1.1) per axis (clipped to the grid);
   origin (0, 0); that room's wall height.
2. one slot per (category, instance number); slot i is present with its presence probability
   (if more than K - 6 are present, the rarest are dropped); sizes and wall-object heights
   ~ N(mean, std) clipped to the observed range.
3. "floor" and "wall" slots are placed one after another (largest first, `lax.scan`): each
   draws `n_candidates` positions (against a random wall with the measured probability, long
   side along it, always for wall-hung categories; else anywhere, either orientation; "wall"
   objects, e.g. counter tops with no parent, keep their measured height) and keeps the one
   overlapping the already placed boxes least (by volume), then leaving the fewest gaps
   narrower than `NARROW_GAP` to the blocking boxes and walls (such gaps cut the free region).
4. "on" / "in" slots pick a present floor/wall box of a parent category (weighted by the
   measured parent counts) and sit at a uniform spot on its top ("on") or inside it at the
   measured height ("in": iTHOR objects with no parent edge whose footprint lies mostly inside
   a larger object's, e.g. drawers in a dresser); with no such parent they are dropped.
5. the boxes go through the same `grid.compile_scene` as the iTHOR rooms (occupancy, largest
   component, targets, goal poses), in the same padded shapes (default: the iTHOR bank's).
6. a room with no free cell, no target, or a target without a valid goal pose is redrawn
   (`lax.while_loop`, new key, at most `MAX_TRIES` draws; `procedural` CLI counts failures).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from neonav_jax.scenes import categories as C
from neonav_jax.scenes.bank import CELL_SIZE, ROOM_TYPES, SceneBank
from neonav_jax.scenes.compile import NUM_STRUCTURAL_BOXES, structural_boxes
from neonav_jax.scenes.grid import GridOptions, compile_scene
from neonav_jax.scenes.ithor import bundled_stats

__all__ = ["sample_rooms", "default_shapes", "slot_tables"]

KINDS = ("floor", "wall", "on", "in")
_HUNG = np.array([c in C.WALL_HUNG for c in C.CATEGORIES], dtype=bool)
MAX_TRIES = 8  # redraws of a room that has no free cell or a target without a goal pose
# m, per room type: gaps the agent's 0.4 m disc can barely pass; candidates avoid them
NARROW_GAP = (0.0, 0.6, 0.6, 0.0)  # calibrated: kitchen, living_room, bedroom, bathroom
WALL_SNAP = 0.06  # m: closer to a wall than this counts as touching it
ROOM_COLOR = {"floor": (0.55, 0.45, 0.35), "wall": (0.84, 0.83, 0.8), "ceiling": (0.95,) * 3}


def default_shapes() -> dict:
    """Padded shapes of the iTHOR bank: rows, cols, boxes, targets, goals."""
    return dict(bundled_stats()["bank_shape"])


@functools.lru_cache(maxsize=1)
def slot_tables() -> dict[str, np.ndarray]:
    """Per room type slot tables ``[4, S, ...]`` (slots sorted: floor/wall by area, then on)."""
    stats = bundled_stats()["per_type"]
    n_cat = len(C.CATEGORIES)
    per = []
    for rtype in ROOM_TYPES:
        st = stats[rtype]
        slots = []
        for cat, cs in st["categories"].items():
            for p in cs["presence"]:
                slots.append((cat, p, cs))
        kind_rank = {"floor": 0, "wall": 0, "on": 1, "in": 1}
        slots.sort(
            key=lambda s: (kind_rank[s[2]["kind"]], -s[2]["size_mean"][0] * s[2]["size_mean"][1])
        )
        per.append((st, slots))
    s_max = max(len(s) for _, s in per)
    t = {
        "cat": np.full((4, s_max), -1, np.int32),
        "p": np.zeros((4, s_max), np.float32),
        "kind": np.zeros((4, s_max), np.int32),
        "size_mean": np.zeros((4, s_max, 3), np.float32),
        "size_std": np.zeros((4, s_max, 3), np.float32),
        "size_min": np.zeros((4, s_max, 3), np.float32),
        "size_max": np.zeros((4, s_max, 3), np.float32),
        "bottom_mean": np.zeros((4, s_max), np.float32),
        "bottom_std": np.zeros((4, s_max), np.float32),
        "bottom_min": np.zeros((4, s_max), np.float32),
        "bottom_max": np.zeros((4, s_max), np.float32),
        "against_wall": np.zeros((4, s_max), np.float32),
        "parent_w": np.zeros((4, n_cat, n_cat), np.float32),
        "extents": np.zeros((4, 30, 2), np.float32),
        "wall_h": np.zeros((4, 30), np.float32),
    }
    for ti, (st, slots) in enumerate(per):
        t["extents"][ti] = st["extents"]
        t["wall_h"][ti] = st["wall_heights"]
        for si, (cat, p, cs) in enumerate(slots):
            ci = C.category_id(cat)
            t["cat"][ti, si], t["p"][ti, si] = ci, p
            t["kind"][ti, si] = KINDS.index(cs["kind"])
            for key in ("size_mean", "size_std", "size_min", "size_max"):
                t[key][ti, si] = cs[key]
            t["bottom_mean"][ti, si] = cs["bottom_mean"]
            t["bottom_std"][ti, si] = cs["bottom_std"]
            t["bottom_min"][ti, si] = cs["bottom_min"]
            t["bottom_max"][ti, si] = cs["bottom_max"]
            t["against_wall"][ti, si] = cs["against_wall"]
            for pc, w in cs["parents"].items():
                t["parent_w"][ti, ci, C.category_id(pc)] = w
    # "p-rank": slot order by presence probability, for truncation to K - 6
    t["p_order"] = np.argsort(-t["p"], axis=1, kind="stable").astype(np.int32)
    return t


def _overlap(lo, hi, los, his, mask):
    """Total overlap volume of box [lo, hi] with boxes [los, his] where `mask`."""
    d = jnp.clip(jnp.minimum(hi, his) - jnp.maximum(lo, los), 0.0)
    return jnp.sum(jnp.prod(d, axis=-1) * mask)


def _narrow(lo, hi, los, his, mask, ext, narrow_gap):
    """Number of gaps narrower than `NARROW_GAP` (but open) between footprint [lo, hi] and the
    placed blocking footprints or the walls: such gaps cut the free region apart."""
    dx = jnp.maximum(jnp.maximum(lo[0] - his[:, 0], los[:, 0] - hi[0]), 0.0)
    dy = jnp.maximum(jnp.maximum(lo[1] - his[:, 1], los[:, 1] - hi[1]), 0.0)
    gap = jnp.hypot(dx, dy)
    n = jnp.sum(((gap > 0.0) & (gap < narrow_gap)) * mask)
    walls = jnp.stack([lo[0], lo[1], ext[0] - hi[0], ext[1] - hi[1]])
    return n + jnp.sum((walls > WALL_SNAP) & (walls < narrow_gap))


def _sample_one(
    key, rtype, tables, *, max_objects, max_rows, max_cols, n_candidates, agent_height, narrow_gap
):
    """Boxes of one room: ``(center [M, 3], half [M, 3], cat [M], valid [M], extent [2], wall_h)``
    with M = `max_objects` (objects only, compacted), plus the room's extent and wall height."""
    T = jax.tree_util.tree_map(lambda a: jnp.asarray(a)[rtype], tables)
    k_room, k_scale, k_on, k_size, k_place, k_par, k_pos, k_bot = jax.random.split(key, 8)
    ri = jax.random.randint(k_room, (), 0, T["extents"].shape[0])
    scale = jax.random.uniform(k_scale, (2,), minval=0.9, maxval=1.1)
    limit = jnp.array([max_cols, max_rows], jnp.float32) * CELL_SIZE
    ext = jnp.minimum(T["extents"][ri] * scale, limit - 1e-3)
    wall_h = T["wall_h"][ri]
    s = T["cat"].shape[0]

    # 2. presence (truncated to the capacity by presence rank) and sizes
    present = (T["cat"] >= 0) & (jax.random.uniform(k_on, (s,)) < T["p"])
    cum = jnp.cumsum(present[T["p_order"]])
    keep_sorted = cum <= max_objects
    present = present & jnp.zeros(s, bool).at[T["p_order"]].set(keep_sorted)
    size = T["size_mean"] + T["size_std"] * jax.random.normal(k_size, (s, 3))
    size = jnp.clip(size, T["size_min"], T["size_max"])
    size = size.at[:, 2].set(jnp.minimum(size[:, 2], wall_h * 0.95))
    size = size.at[:, 0].set(jnp.minimum(size[:, 0], ext.max() * 0.95))
    size = size.at[:, 1].set(jnp.minimum(size[:, 1], ext.min() * 0.95))

    # 3. sequential placement of floor / wall slots
    kind = T["kind"]
    bottom_w = T["bottom_mean"] + T["bottom_std"] * jax.random.normal(k_bot, (s,))
    bottom_w = jnp.clip(bottom_w, T["bottom_min"], T["bottom_max"])
    bottom_w = jnp.clip(bottom_w, 0.0, wall_h - size[:, 2])
    keys = jax.random.split(k_place, s)

    def place(carry, xs):
        los, his = carry
        i, k = xs
        kw, kside, kalong, kx, ky, korient, kgap = jax.random.split(k, 7)
        m = n_candidates
        wall_kind = kind[i] == 1
        hung = jnp.asarray(_HUNG)[jnp.clip(T["cat"][i], 0)]
        at_wall = hung | (jax.random.uniform(kw, (m,)) < T["against_wall"][i])
        side = jax.random.randint(kside, (m,), 0, 4)  # 0 y_min, 1 x_max, 2 y_max, 3 x_min
        long_, short, height = size[i, 0], size[i, 1], size[i, 2]
        along_x = (side % 2) == 0  # walls at y_min / y_max run along x
        flip = jax.random.bernoulli(korient, 0.5, (m,))
        sx = jnp.where(at_wall, jnp.where(along_x, long_, short), jnp.where(flip, short, long_))
        sy = jnp.where(at_wall, jnp.where(along_x, short, long_), jnp.where(flip, long_, short))
        sx, sy = jnp.minimum(sx, ext[0]), jnp.minimum(sy, ext[1])
        ux = jax.random.uniform(kx, (m,))
        uy = jax.random.uniform(ky, (m,))
        gap = jax.random.uniform(kgap, (m,), maxval=0.05)
        x = sx / 2 + ux * (ext[0] - sx)
        y = sy / 2 + uy * (ext[1] - sy)
        x = jnp.where(at_wall & (side == 1), ext[0] - sx / 2 - gap, x)
        x = jnp.where(at_wall & (side == 3), sx / 2 + gap, x)
        y = jnp.where(at_wall & (side == 0), sy / 2 + gap, y)
        y = jnp.where(at_wall & (side == 2), ext[1] - sy / 2 - gap, y)
        z0 = jnp.where(wall_kind, bottom_w[i], 0.0)
        lo = jnp.stack([x - sx / 2, y - sy / 2, jnp.full((m,), z0)], -1)
        hi = jnp.stack([x + sx / 2, y + sy / 2, jnp.full((m,), z0 + height)], -1)
        mask = placed_mask(los)
        low = mask * (los[:, 2] < agent_height)  # placed boxes that block the footprint
        cost = jax.vmap(
            lambda a, b: (
                _overlap(a, b, los, his, mask) * 100.0
                + (kind[i] == 0) * _narrow(a, b, los, his, low, ext, narrow_gap[rtype])
            )
        )(lo, hi)
        best = jnp.argmin(cost)
        on = present[i] & (kind[i] < 2)
        los = los.at[i].set(jnp.where(on, lo[best], los[i]))
        his = his.at[i].set(jnp.where(on, hi[best], his[i]))
        return (los, his), None

    def placed_mask(los):
        return (los[:, 2] > -1.0).astype(jnp.float32)  # unplaced slots hold z = -10

    init = (jnp.full((s, 3), -10.0), jnp.full((s, 3), -10.0))
    (los, his), _ = jax.lax.scan(place, init, (jnp.arange(s), keys))

    # 4. "on" slots sit on a present floor / wall box of a parent category
    cat = jnp.clip(T["cat"], 0)
    base = present & (kind < 2)
    w = T["parent_w"][cat][:, cat] * base[None, :]  # [S child, S parent]
    has_parent = jnp.any(w > 0, axis=1)
    par = jax.random.categorical(k_par, jnp.log(jnp.where(w > 0, w, 1e-30)), axis=1)
    plo, phi = los[par], his[par]
    u = jax.random.uniform(k_pos, (s, 2))
    half_xy = size[:, :2] / 2
    room_lo = jnp.maximum(plo[:, :2] + half_xy, half_xy)
    room_hi = jnp.minimum(phi[:, :2] - half_xy, ext - half_xy)
    cxy = jnp.where(
        room_hi > room_lo, room_lo + u * (room_hi - room_lo), (plo[:, :2] + phi[:, :2]) / 2
    )
    cxy = jnp.clip(cxy, half_xy, jnp.maximum(ext - half_xy, half_xy))  # stay inside the room
    # "on": bottom on the parent's top; "in": measured bottom, kept within the parent's height
    z_in = jnp.clip(T["bottom_mean"], plo[:, 2], jnp.maximum(phi[:, 2] - size[:, 2], plo[:, 2]))
    z0 = jnp.where(kind == 3, z_in, phi[:, 2])[:, None]
    on_lo = jnp.concatenate([cxy - half_xy, z0], -1)
    on_hi = jnp.concatenate([cxy + half_xy, z0 + size[:, 2:3]], -1)
    is_on = kind >= 2
    present = present & (~is_on | has_parent)
    lo = jnp.where(is_on[:, None], on_lo, los)
    hi = jnp.where(is_on[:, None], on_hi, his)

    # compact present slots to the front, M = max_objects
    order = jnp.argsort(~present, stable=True)[:max_objects]
    center = ((lo + hi) / 2)[order]
    half = ((hi - lo) / 2)[order]
    valid = present[order]
    cat_out = jnp.where(valid, T["cat"][order], -1)
    center = jnp.where(valid[:, None], center, 0.0)
    half = jnp.where(valid[:, None], half, 0.0)
    return center, half, cat_out, valid, ext, wall_h


def sample_rooms(
    key: jax.Array,
    n: int,
    room_type: str | int | jax.Array,
    *,
    max_cells: tuple[int, int] | None = None,
    max_boxes: int | None = None,
    max_targets: int | None = None,
    max_goals: int | None = None,
    options: GridOptions | None = None,
    n_candidates: int = 8,
    narrow_gap: tuple[float, float, float, float] = NARROW_GAP,
    batch_size: int = 8,
) -> SceneBank:
    """Draw `n` procedural rooms as a `SceneBank`, `batch_size` rooms per call of one compiled
    program (the last call padded), so that banks of any size share the program.

    Args:
      key: PRNG key. n: number of rooms (static).
      room_type: a name in `bank.ROOM_TYPES`, its index, or an ``[n] int32`` array of indices.
      max_cells, max_boxes, max_targets, max_goals: padded shapes; default the iTHOR bank's
        (`default_shapes()`), so banks concatenate without padding.
      options: `grid.GridOptions` (same defaults as `compile_bank`).
      n_candidates: positions tried per floor/wall object.
      narrow_gap: per room type, metres; candidates avoid leaving open gaps narrower than this
        next to blocking boxes and walls (0 disables).
      batch_size: rooms drawn per call (bounds memory). Room i is drawn from the i-th key of
        ``jax.random.split(key, n)``, whatever the batch size.
    Returns:
      `SceneBank` with scene names "proc-<type>-<i>".
    """
    shapes = default_shapes()
    hw = tuple(max_cells) if max_cells is not None else (shapes["rows"], shapes["cols"])
    k = int(max_boxes or shapes["boxes"])
    t = int(max_targets or shapes["targets"])
    g = int(max_goals or shapes["goals"])
    opts = options or GridOptions()
    if isinstance(room_type, str):
        if room_type not in ROOM_TYPES:
            raise ValueError(f"unknown room type {room_type!r}; expected one of {ROOM_TYPES}")
        room_type = ROOM_TYPES.index(room_type)
    if n < 1 or batch_size < 1:
        raise ValueError(f"n and batch_size must be positive; got n={n}, batch_size={batch_size}")
    rt = np.broadcast_to(np.asarray(room_type, np.int32), (n,))
    fn = _sampler(batch_size, hw, k, t, g, opts, n_candidates, tuple(narrow_gap))
    keys = jax.random.split(key, n)
    parts = []
    for i in range(0, n, batch_size):  # the last batch padded with copies of the last room
        idx = np.minimum(np.arange(i, i + batch_size), n - 1)
        parts.append(fn(keys[idx], jnp.asarray(rt[idx])))
    # joined on the host: jnp.concatenate would compile a program per leaf and bank size
    bank = jax.tree_util.tree_map(
        lambda *x: jnp.asarray(np.concatenate([np.asarray(a) for a in x])[:n]), *parts
    )
    names = tuple(f"proc-{ROOM_TYPES[int(r)]}-{i}" for i, r in enumerate(rt))
    return bank.replace(scene_names=names)


@functools.lru_cache(maxsize=32)
def _sampler(n, hw, k, t, g, opts, n_candidates, narrow_gap):
    tables = {key: jnp.asarray(v) for key, v in slot_tables().items()}
    m = k - NUM_STRUCTURAL_BOXES
    colors = [jnp.asarray(ROOM_COLOR[c], jnp.float32) for c in ("floor", "wall", "ceiling")]
    cat_colors = jnp.asarray(C.CATEGORY_COLORS)

    sample = functools.partial(
        _sample_one,
        tables=tables,
        max_objects=m,
        max_rows=hw[0],
        max_cols=hw[1],
        n_candidates=n_candidates,
        agent_height=opts.agent_height,
        narrow_gap=jnp.asarray(narrow_gap, jnp.float32),
    )

    def boxes(key, rt):
        oc, oh, ocat, ovalid, ext, wall_h = sample(key, rt)
        floor = jnp.stack([0.0, 0.0, ext[0], ext[1]]).astype(jnp.float32)
        sc, sh, scat, scol = structural_boxes(floor, wall_h, colors)
        return {
            "center": jnp.concatenate([sc, oc]),
            "half": jnp.concatenate([sh, oh]),
            "category": jnp.concatenate([scat, ocat]),
            "color": jnp.concatenate([scol, cat_colors[jnp.clip(ocat, 0)]]),
            "valid": jnp.concatenate([jnp.ones(NUM_STRUCTURAL_BOXES, bool), ovalid]),
            "shape": jnp.floor(ext[::-1] / CELL_SIZE + 1e-6).astype(jnp.int32),
            "wall_h": wall_h,
        }

    def compiled(b, rt):
        return compile_scene(
            b["center"],
            b["half"],
            b["category"],
            b["valid"],
            jnp.zeros(2, jnp.float32),
            b["shape"],
            rt,
            grid_hw=hw,
            max_targets=t,
            max_goals=g,
            opts=opts,
        )

    def ok(out):
        has_t = out["target_id"] >= 0
        goal = jnp.any(out["goal_valid"], axis=-1)
        return jnp.any(out["free"]) & jnp.any(has_t) & jnp.all(goal | ~has_t)

    def one(args):
        key, rt = args
        b = boxes(key, rt)
        out = compiled(b, rt)

        def retry(state):
            i, _, _ = state
            b2 = boxes(jax.random.fold_in(key, i), rt)
            return i + 1, b2, compiled(b2, rt)

        _, b, out = jax.lax.while_loop(
            lambda st: (st[0] < MAX_TRIES) & ~ok(st[2]), retry, (jnp.int32(1), b, out)
        )
        return b, out

    @jax.jit
    def run(keys, rt):  # n rooms, one per key
        b, out = jax.vmap(lambda key, r: one((key, r)))(keys, rt)
        return SceneBank(
            **out,  # compile_scene's derived arrays, as in compile.derive_bank
            origin=jnp.zeros((n, 2), jnp.float32),
            shape=b["shape"],
            box_center=b["center"],
            box_half=b["half"],
            box_category=b["category"],
            box_color=b["color"],
            box_valid=b["valid"],
            room_type=rt,
            wall_height=b["wall_h"],
            n_headings=opts.n_headings,
        )

    return run
