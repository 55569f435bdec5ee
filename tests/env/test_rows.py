"""`map_rows` equals the select over all B rows, bit for bit, whatever the mask, on the
world's start draw (the training step's auto-reset)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from neonav_jax.env.api import NavEnv
from neonav_jax.train.rows import map_rows, where_rows

B = 20  # not a multiple of the blocks below: the last block is partial


@pytest.fixture(scope="module")
def env(toy_bank):
    return NavEnv(toy_bank)


def _draws(env):
    """A real start draw (random scene, target, goal and start) and its expert labels."""
    params = env.default_params.replace(min_start_distance=2, max_start_distance=5)

    def fresh(k):
        state = env.reset_state(k, params)
        return state, env.optimal_actions(state)

    return jax.vmap(fresh)


def _assert_trees_equal(a, b):
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


BLOCKS = (1, 3, 8, 32)  # several passes, one pass, the select itself


@pytest.fixture(scope="module")
def world(env):
    """The draw, the stepped states, the keys, and one compiled program per block (done is
    an argument: every done count below reuses them)."""
    fresh = _draws(env)
    base = jax.jit(fresh)(jax.random.split(jax.random.key(3), B))  # one program, not ~150
    keys = jax.random.split(jax.random.key(4), B)
    ref = jax.jit(lambda d: where_rows(fresh, keys, d, base))
    fns = {b: jax.jit(lambda d, b=b: map_rows(fresh, keys, d, base, b)) for b in BLOCKS}
    return fresh, base, keys, ref, fns


@pytest.mark.parametrize("n_done", [0, 1, 3, 7, 8, 13, B])
def test_map_rows_is_the_select(world, n_done):
    _, base, _, ref_fn, fns = world
    perm = np.random.default_rng(n_done).permutation(B)
    done = jnp.zeros(B, bool).at[perm[:n_done]].set(True)
    ref = ref_fn(done)
    for fn in fns.values():
        _assert_trees_equal(fn(done), ref)
    # the done rows changed and the others did not: the test can tell a no-op from a reset
    changed = np.asarray(jnp.any(ref[0].pos != base[0].pos, -1) | (ref[0].scene != base[0].scene))
    assert not changed[~np.asarray(done)].any()
    assert changed[np.asarray(done)].sum() >= 0.6 * n_done


def test_map_rows_under_vmap(world):
    """Members of a vmapped batch (a sweep's runs) with different done counts."""
    fresh, base, keys, _, _ = world
    done = jnp.stack([jnp.arange(B) % 7 == 0, jnp.arange(B) < 15, jnp.zeros(B, bool)])
    got = jax.jit(jax.vmap(lambda d: map_rows(fresh, keys, d, base, 4)))(done)
    ref = jax.jit(jax.vmap(lambda d: where_rows(fresh, keys, d, base)))(done)
    _assert_trees_equal(got, ref)
