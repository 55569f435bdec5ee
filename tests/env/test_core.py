"""Dynamics: the action table, moves relative to heading, blocked moves, turns, Stop."""

import jax.numpy as jnp
import numpy as np
import pytest

from neonav_jax.env import core


def test_move_offsets_follow_conventions():
    off = core.move_offsets(4)
    # heading 0 = +x = col + 1; heading 1 = +y = row + 1
    np.testing.assert_array_equal(off[0], [[0, 1], [0, -1], [1, 0], [-1, 0]])
    np.testing.assert_array_equal(off[1], [[1, 0], [-1, 0], [0, -1], [0, 1]])
    off8 = core.move_offsets(8)
    np.testing.assert_array_equal(off8[1, 0], [1, 1])  # 45 degrees: diagonal
    np.testing.assert_array_equal(off8[::2], off)


def _grid():
    free = np.ones((4, 5), bool)
    free[1, 2] = False  # an obstacle
    return jnp.asarray(free)


@pytest.mark.parametrize(
    "pos,heading,action,exp_pos,exp_heading,collided",
    [
        ((1, 1), 0, core.MOVE_AHEAD, (1, 1), 0, True),  # obstacle ahead
        ((1, 1), 0, core.MOVE_BACK, (1, 0), 0, False),
        ((1, 1), 0, core.MOVE_LEFT, (2, 1), 0, False),  # left of +x is +y
        ((1, 1), 0, core.MOVE_RIGHT, (0, 1), 0, False),
        ((0, 1), 0, core.MOVE_RIGHT, (0, 1), 0, True),  # off the grid
        ((1, 1), 0, core.ROTATE_LEFT, (1, 1), 1, False),
        ((1, 1), 0, core.ROTATE_RIGHT, (1, 1), 3, False),
        ((1, 1), 3, core.ROTATE_LEFT, (1, 1), 0, False),
        ((1, 1), 2, core.STOP, (1, 1), 2, False),
        ((2, 2), 3, core.MOVE_AHEAD, (2, 2), 3, True),  # -y into the obstacle
        ((2, 2), 1, core.MOVE_AHEAD, (3, 2), 1, False),
    ],
)
def test_transition(pos, heading, action, exp_pos, exp_heading, collided):
    p, h, c = core.transition(
        _grid(), jnp.array(pos, jnp.int32), jnp.int32(heading), jnp.int32(action), 4
    )
    assert tuple(np.asarray(p)) == exp_pos
    assert int(h) == exp_heading
    assert bool(c) == collided


def test_diagonal_needs_corner_cells():
    free = jnp.asarray(np.array([[1, 0], [1, 1]], bool))
    # heading 1 of 8 = 45 degrees: (row + 1, col + 1); from (0, 0) the corner (0, 1) is blocked
    p, _, c = core.transition(free, jnp.array([0, 0]), jnp.int32(1), jnp.int32(0), 8)
    assert bool(c) and tuple(np.asarray(p)) == (0, 0)
    free = jnp.ones((2, 2), bool)
    p, _, c = core.transition(free, jnp.array([0, 0]), jnp.int32(1), jnp.int32(0), 8)
    assert not bool(c) and tuple(np.asarray(p)) == (1, 1)


def test_config_errors():
    for bad in (
        dict(renderer="opengl"),
        dict(image_size=0),
        dict(n_headings=6),
        dict(success_distance=-1.0),
        dict(heading_tolerance_deg=0.0),
    ):
        with pytest.raises(ValueError, match=next(iter(bad))):
            core.EnvConfig(**bad).validate()
