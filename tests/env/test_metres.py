"""The geodesic distance in metres counts moves only (`expert.geodesic_metres`): hand-worked
rooms where the moves and the actions can be counted, the 4-heading reading of the action
fields against the metre fields, an independent scipy Dijkstra with diagonal moves, and the
episode records and tables that carry it.

The rooms (rows x cols; `#` a blocked cell, `G` the goal pose's cell):

    corridor (1 x 6)       detour (3 x 5)        open (4 x 4)     corner (2 x 2)
    . . . . G .            . . # . G             . . . .          . #
                           . . # . .             . . . .          . G
                           . . . . .             . . . .
                                                 . . . G
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from neonav_jax import rollouts
from neonav_jax.env import EnvConfig, NavEnv, core, expert
from neonav_jax.scenes.bank import CELL_SIZE

SHELF = (0.1, 0.1, 1.8, 0.05, 0.05, 0.05, 10)  # a target box up high: blocks no cell


def _blocker(row: int, col: int, rows: int = 1):
    """A floor box over cells (row .. row + rows - 1, col)."""
    cx, cy = (col + 0.5) * CELL_SIZE, (row + rows / 2) * CELL_SIZE
    return (cx, cy, 0.5, CELL_SIZE / 2, rows * CELL_SIZE / 2, 0.5, 11)


CORRIDOR = {"rows": 1, "cols": 6, "objects": [SHELF], "targets": [(10, 6, [(0, 4, 0)])]}
DETOUR = {
    "rows": 3,
    "cols": 5,
    "objects": [SHELF, _blocker(0, 2, rows=2)],
    "targets": [(10, 6, [(0, 4, 0)])],
}
OPEN = {"rows": 4, "cols": 4, "objects": [SHELF], "targets": [(10, 6, [(3, 3, 1)])]}
CORNER = {
    "rows": 2,
    "cols": 2,
    "objects": [SHELF, _blocker(0, 1)],
    "targets": [(10, 6, [(1, 1, 0)])],
}
# Object mode: two poses of one target, (0, 0) facing -x and (0, 4) facing +x.
TWO_POSES = {"rows": 1, "cols": 6, "objects": [SHELF], "targets": [(10, 6, [(0, 0, 2), (0, 4, 0)])]}


def _distances(bank_of, spec, poses, **cfg):
    """(actions, metres) from each (row, col, heading) of `poses` to the room's goal pose 0."""
    env = NavEnv(bank_of.make_bank([spec]), EnvConfig(image_size=4, **cfg))
    state = env.reset_state(jax.random.key(0), env.default_params)
    out = []
    for r, c, h in poses:
        s = state.replace(
            scene=jnp.int32(0),
            target=jnp.int32(0),
            goal=jnp.int32(0),
            pos=jnp.array([r, c], jnp.int32),
            heading=jnp.int32(h),
        )
        out.append((int(env.geodesic_distance(s)), float(env.geodesic_metres(s))))
    return out


def test_blocked_cells_are_where_the_pictures_say(bank_of):
    detour = np.asarray(bank_of.make_bank([DETOUR]).free)[0, :3, :5]
    corner = np.asarray(bank_of.make_bank([CORNER]).free)[0, :2, :2]
    assert (~detour).sum() == 2 and not detour[0, 2] and not detour[1, 2]
    assert (~corner).sum() == 1 and not corner[0, 1]


def test_straight_ahead_behind_and_beside_are_the_same_metres(bank_of):
    """Corridor, goal (0, 4) facing +x (heading 0), success on its cell only. From (0, 1):
    facing it, 3 MoveAhead (3 actions); facing away, 3 MoveBack and 2 turns (5); facing +y,
    3 MoveRight and 1 turn (4). Three moves each: 0.75 m. On the goal's cell facing -x: 2
    actions (turns), 0 m."""
    got = _distances(
        bank_of, CORRIDOR, [(0, 1, 0), (0, 1, 2), (0, 1, 1), (0, 4, 2)], success_distance=0.0
    )
    assert got == [(3, 0.75), (5, 0.75), (4, 0.75), (2, 0.0)]


def test_the_success_radius_is_reached_at_its_edge(bank_of):
    """Corridor with success within 0.5 m of (0, 4): cols 2-5. From (0, 0): 2 moves, 0.5 m;
    facing away 2 more actions (turns), the same metres."""
    got = _distances(bank_of, CORRIDOR, [(0, 0, 0), (0, 0, 2)], success_distance=0.5)
    assert got == [(2, 0.5), (4, 0.5)]


def test_a_wall_makes_a_detour(bank_of):
    """Detour: (0, 0) to (0, 4) is 1.0 m in a straight line, but the wall at column 2 (rows
    0-1) sends the path down 2 rows, across 4 columns and up 2: 8 moves, 2.0 m (8 actions
    facing +x, 9 facing +y: one turn). From (2, 2), below the wall: 2 right and 2 up, 1.0 m
    (facing -y: 4 moves and 1 turn)."""
    got = _distances(bank_of, DETOUR, [(0, 0, 0), (0, 0, 1), (2, 2, 3)], success_distance=0.0)
    assert got == [(8, 2.0), (9, 2.0), (5, 1.0)]


def test_diagonal_moves_with_8_headings(bank_of):
    """Open 4 x 4 room, goal (3, 3) facing +y (bank heading 1 = heading 2 of 8; headings 1-3
    are within the 90 degree tolerance). From (0, 0) facing the diagonal (heading 1 of 8): 3
    diagonal MoveAhead, 3 actions; 3 * 0.25 * sqrt(2) = 1.0607 m. Facing +x (heading 0): one
    RotateLeft first, 4 actions, the same metres. Corner room: the diagonal from (0, 0) to
    (1, 1) would cut the blocked cell's corner, so two axis moves: 0.5 m."""
    (a, m), (a2, m2) = _distances(
        bank_of, OPEN, [(0, 0, 1), (0, 0, 0)], n_headings=8, success_distance=0.0
    )
    assert a == 3 and m == pytest.approx(3 * CELL_SIZE * np.sqrt(2), abs=1e-6)
    assert m2 == m and a2 == 4
    ((a, m),) = _distances(bank_of, CORNER, [(0, 0, 0)], n_headings=8, success_distance=0.0)
    assert (a, m) == (2, 0.5)  # MoveLeft (+y) then MoveAhead (+x): facing the goal's +x


def test_object_mode_measures_to_the_nearest_goal_cell(bank_of):
    """Two poses, (0, 0) facing -x and (0, 4) facing +x; from (0, 1) facing +x either takes 3
    actions (1 move and 2 turns, or 3 moves); the metres are those of the nearest cell: 0.25."""
    got = _distances(
        bank_of, TWO_POSES, [(0, 1, 0), (0, 2, 0)], success_distance=0.0, goal_mode="object"
    )
    assert got == [(3, 0.25), (2, 0.5)]


@pytest.mark.parametrize("goal_mode", ["pose", "object"])
@pytest.mark.parametrize("success_distance", [0.0, 0.5])
def test_4_headings_read_metres_off_the_action_fields(toy_bank, goal_mode, success_distance):
    """With 4 headings every move is one cell from any heading, so the metre fields (their own
    relaxation) equal 0.25 m times the least action distance over each cell's headings."""
    cfg = EnvConfig(image_size=4, goal_mode=goal_mode, success_distance=success_distance)
    env = NavEnv(toy_bank, cfg)
    assert env.metres is None
    fields = np.asarray(
        expert.metre_fields(toy_bank, 4, success_distance, cfg.heading_tolerance_deg, goal_mode)
    )
    d = np.asarray(env.dist).astype(np.int64).min(axis=3)  # [N, T, G', H, W]
    want = np.where(d == env.unreachable, expert.UNREACHABLE_METRES, d * CELL_SIZE)
    np.testing.assert_array_equal(fields, want)
    assert (fields > 0).sum() > 100


def _reference_metres(free, goal, success_distance):
    """scipy Dijkstra over the cells with the 8-heading moves (axis 0.25 m, diagonal 0.25 *
    sqrt(2) m with both side cells free) from the cells within `success_distance` of `goal`."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import dijkstra

    h, w = free.shape
    ok = lambda r, c: 0 <= r < h and 0 <= c < w and free[r, c]
    src, dst, length = [], [], []
    for r in range(h):
        for c in range(w):
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    if (dr or dc) and ok(r, c) and ok(r + dr, c + dc):
                        if dr and dc and not (ok(r + dr, c) and ok(r, c + dc)):
                            continue
                        src.append(r * w + c)
                        dst.append((r + dr) * w + c + dc)
                        length.append(CELL_SIZE * np.hypot(dr, dc))
    g = sp.csr_matrix((length, (src, dst)), shape=(h * w, h * w))
    rr, cc = np.mgrid[:h, :w]
    near = CELL_SIZE * np.hypot(rr - goal[0], cc - goal[1]) <= success_distance + 1e-6
    region = np.flatnonzero(near & free)
    return dijkstra(g, directed=True, indices=region, min_only=True).reshape(h, w)


def test_8_heading_metres_match_scipy(toy_bank):
    env = NavEnv(toy_bank, EnvConfig(image_size=4, n_headings=8))
    got = np.asarray(env.metres)
    free, poses = np.asarray(toy_bank.free), np.asarray(toy_bank.goal_pose)
    valid = np.asarray(toy_bank.goal_valid)
    for s, t, g in zip(*np.nonzero(valid), strict=True):
        ref = _reference_metres(free[s], poses[s, t, g], 0.5)
        ref = np.where(np.isfinite(ref), ref, expert.UNREACHABLE_METRES)
        np.testing.assert_allclose(got[s, t, g], ref, atol=1e-5, err_msg=f"{s} {t} {g}")
    assert (got[~valid] == expert.UNREACHABLE_METRES).all()


def test_records_carry_metres_without_the_turns(toy_bank, key):
    """Stop at once: d_T = d_0 in both units, and in pose mode with 4 headings the action
    distance is the moves (metres / 0.25) plus the turns from the start heading to the goal
    pose's heading; the table's metres are the records' mean."""
    env = NavEnv(toy_bank, EnvConfig(image_size=4, success_distance=0.0))

    def stop(ps, obs, prev, k):
        return jnp.full(prev.shape, core.STOP, jnp.int32), ps

    rec = rollouts.run_episodes(env, env.default_params, stop, key, 64, 5)
    np.testing.assert_array_equal(rec["final_geodesic_m"], rec["geodesic_m"])
    moves = rec["geodesic_m"] / CELL_SIZE
    np.testing.assert_array_equal(moves, np.round(moves))
    dh = np.abs(rec["start"][:, 2] - rec["goal"][:, 2]) % 4
    turns = np.minimum(dh, 4 - dh)
    np.testing.assert_array_equal(rec["geodesic"], moves + turns)
    assert (turns > 0).any()  # some starts need turns: their metres are less than 0.25 x actions
    t = rollouts.summary_tables(rec, env.bank)
    assert t["overall"]["dist_to_goal_m"] == pytest.approx(rec["geodesic_m"].mean())
    assert t["overall"]["dist_to_goal"] == pytest.approx(rec["geodesic"].mean())
    rows = rollouts.records_to_json(rec, env.bank)
    assert [r["geodesic_m"] for r in rows] == [float(v) for v in rec["geodesic_m"]]
    assert "to goal (m)" in rollouts.comparison_markdown({"stop": t})
