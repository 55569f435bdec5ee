"""The expert: distance fields against an independent scipy BFS, and optimal rollouts."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from neonav_jax.env import EnvConfig, NavEnv, core, expert

MODES = ["pose", "object"]


def _compare(env, bank, cfg, reference):
    d = np.asarray(env.dist).astype(np.float64)
    d[d == env.unreachable] = np.inf
    ref = reference.fields(bank, cfg)
    assert d.shape == ref.shape
    for s in range(bank.num_scenes):
        np.testing.assert_array_equal(d[s], ref[s], err_msg=f"scene {s}")
    assert np.isfinite(ref).sum() > 0


@pytest.mark.parametrize("goal_mode", MODES)
@pytest.mark.parametrize("n_headings", [4, 8])
@pytest.mark.parametrize("success_distance", [0.0, 0.5])
def test_fields_match_scipy_bfs(toy_bank, reference, n_headings, success_distance, goal_mode):
    cfg = EnvConfig(n_headings=n_headings, success_distance=success_distance, goal_mode=goal_mode)
    env = NavEnv(toy_bank, cfg)
    _compare(env, toy_bank, cfg, reference)


@pytest.mark.parametrize("goal_mode", MODES)
def test_field_dtype_and_sentinel(toy_bank, goal_mode):
    env = NavEnv(toy_bank, EnvConfig(distance_dtype="int32", goal_mode=goal_mode))
    n, t, g = toy_bank.goal_valid.shape
    assert env.dist.dtype == jnp.int32
    assert env.dist.shape == (3, t, g if goal_mode == "pose" else 1, 4, *toy_bank.grid_shape)
    d = np.asarray(env.dist)
    unreachable = expert.sentinel("int32")
    # padding target slots and blocked cells are unreachable
    assert (d[np.asarray(toy_bank.target_category) < 0] == unreachable).all()
    free = np.asarray(toy_bank.free)
    for s in range(n):
        assert (d[s][..., ~free[s]] == unreachable).all()
    if goal_mode == "pose":  # so are invalid goal slots, and valid ones are not
        valid = np.asarray(toy_bank.goal_valid)
        assert (d[~valid] == unreachable).all()
        assert (d[valid] == 0).reshape(valid.sum(), -1).any(-1).all()
    # goal_ok: valid poses that a start state reaches; target_ok: any of them
    ok = np.asarray(env.goal_ok)
    assert ok.shape == (n, t, g) and not ok[~np.asarray(toy_bank.goal_valid)].any()
    np.testing.assert_array_equal(np.asarray(env.target_ok), ok.any(-1))


def rollout_expert(env, params, key, n, pick_key):
    """Run n episodes, each step taking a random optimal action; returns (steps, success,
    shortest) per episode."""
    obs_state = jax.vmap(env.reset_state, in_axes=(0, None))(jax.random.split(key, n), params)

    def one(state, k):
        def body(carry, k):
            st, done, steps, success = carry
            opt = env.optimal_actions(st)
            a = jax.random.categorical(k, jnp.where(opt, 0.0, -jnp.inf)).astype(jnp.int32)
            new, _, term, trunc, info = env.step_state(k, st, a, params)
            new = jax.tree_util.tree_map(lambda x, y: jnp.where(done, x, y), st, new)
            steps = steps + (~done).astype(jnp.int32)
            success = success | (~done & info["success"])
            return (new, done | term | trunc, steps, success), None

        init = (state, jnp.array(False), jnp.int32(0), jnp.array(False))
        (st, _, steps, success), _ = jax.lax.scan(body, init, jax.random.split(k, 200))
        return steps, success, state.shortest

    return jax.jit(jax.vmap(one))(obs_state, jax.random.split(pick_key, n))


@pytest.mark.parametrize("goal_mode", MODES)
@pytest.mark.parametrize("n_headings", [4, 8])
@pytest.mark.parametrize("arrival", [False, True])
def test_expert_rollouts_are_shortest(toy_bank, key, n_headings, arrival, goal_mode):
    cfg = EnvConfig(
        n_headings=n_headings, success_on_arrival=arrival, image_size=4, goal_mode=goal_mode
    )
    env = NavEnv(toy_bank, cfg)
    params = env.default_params.replace(max_steps=500)
    k1, k2 = jax.random.split(key)
    steps, success, shortest = map(np.asarray, rollout_expert(env, params, k1, 64, k2))
    assert success.all()
    # With Stop the expert needs the shortest number of moves plus the Stop itself.
    np.testing.assert_array_equal(steps, shortest + (0 if arrival else 1))
    assert shortest.min() >= 1 and shortest.max() > 2


@pytest.mark.parametrize("goal_mode", MODES)
def test_stop_optimal_exactly_in_region(toy_bank, goal_mode):
    env = NavEnv(toy_bank, EnvConfig(image_size=4, goal_mode=goal_mode))
    d = np.asarray(env.dist)[:, :, 0]  # goal pose 0's field (pose mode) or the target's
    s, t = 0, 0
    nh, (hh, ww) = 4, toy_bank.grid_shape
    h, r, c = (a.ravel() for a in np.meshgrid(*map(np.arange, (nh, hh, ww)), indexing="ij"))
    pos = jnp.stack([r, c], axis=1).astype(jnp.int32)
    opt = jax.jit(jax.vmap(expert.optimal_actions_at, in_axes=(None, 0, 0)))(
        env.dist[s, t, 0], pos, jnp.asarray(h, jnp.int32)
    )
    opt = np.asarray(opt)
    here = d[s, t, h, r, c]
    np.testing.assert_array_equal(opt[:, core.STOP], here == 0)
    assert not opt[here == env.unreachable].any()
    assert opt[(here > 0) & (here != env.unreachable), :6].any(axis=1).all()
    assert not opt[here == 0, :6].any()


@pytest.mark.parametrize("n_headings", [4, 8])
def test_windowed_reads_equal_the_whole_field(toy_bank, n_headings):
    """`optimal_actions` and `step_state` read the 3x3 cells around the pose from the fields
    and the free grid; on every state of every scene, target and goal slot (the grid's edges
    included) they give what the whole field and grid give."""
    env = NavEnv(toy_bank, EnvConfig(image_size=4, n_headings=n_headings))
    n, t, g = env.dist.shape[:3]
    hh, ww = toy_bank.grid_shape
    grid = np.meshgrid(*map(np.arange, (n, t, g, n_headings, hh, ww)), indexing="ij")
    s, tg, gl, h, r, c = (jnp.asarray(a.ravel(), jnp.int32) for a in grid)
    # jitted: one program each, not hundreds of eager ones
    reset = jax.jit(jax.vmap(lambda *a: env.reset_state(jax.random.PRNGKey(0), env.default_params)))
    state = reset(s)
    state = state.replace(scene=s, target=tg, goal=gl, heading=h, pos=jnp.stack([r, c], 1))
    whole = jax.jit(
        jax.vmap(
            lambda st: expert.optimal_actions_at(
                expert.goal_field(env.dist, st.scene, st.target, st.goal), st.pos, st.heading
            )
        )
    )(state)
    windowed = jax.jit(jax.vmap(env.optimal_actions))(state)
    step_state = jax.jit(jax.vmap(env.step_state, in_axes=(None, 0, 0, None)))
    transition = jax.jit(jax.vmap(core.transition, in_axes=(0, 0, 0, 0, None)), static_argnums=4)
    np.testing.assert_array_equal(np.asarray(windowed), np.asarray(whole))
    assert np.asarray(whole).any() and not np.asarray(whole).all()
    key = jax.random.PRNGKey(1)
    for a in range(core.STOP + 1):
        action = jnp.full(s.shape, a, jnp.int32)
        got = step_state(key, state, action, env.default_params)[0]
        want = transition(toy_bank.free[s], state.pos, state.heading, action, n_headings)
        np.testing.assert_array_equal(np.asarray(got.pos), np.asarray(want[0]), err_msg=str(a))
        np.testing.assert_array_equal(np.asarray(got.heading), np.asarray(want[1]))
        np.testing.assert_array_equal(np.asarray(got.collisions - state.collisions), want[2])
