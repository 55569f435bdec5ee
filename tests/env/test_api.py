"""NavEnv: reset/step semantics, rewards, jit/vmap over keys and params, auto-reset, errors."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from neonav_jax.env import AutoReset, EnvConfig, EnvParams, NavEnv, core

S = 8

# One worker runs this module (`make test`: --dist loadgroup): its module fixtures and their
# compiled programs are built once, not once per xdist worker.
pytestmark = pytest.mark.xdist_group("env_api")


@pytest.fixture(scope="module")
def env(toy_bank):
    return NavEnv(toy_bank, EnvConfig(image_size=S))


@pytest.fixture(scope="module", params=["pose", "object"])
def mode_env(toy_bank, request):
    return NavEnv(toy_bank, EnvConfig(image_size=S, goal_mode=request.param))


def test_reset_draws_valid_episodes(mode_env, toy_bank, key, reference):
    env = mode_env
    params = env.default_params
    obs, st = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(jax.random.split(key, 256), params)
    assert obs["rgb"].shape == (256, S, S, 3) and obs["rgb"].dtype == jnp.uint8
    assert obs["depth"].shape == (256, S, S) and obs["depth"].dtype == jnp.float32
    assert obs["semantic"].dtype == jnp.int32
    assert obs["goal_rgb"].shape == (256, S, S, 3) and obs["goal_rgb"].dtype == jnp.uint8
    scene, target = np.asarray(st.scene), np.asarray(st.target)
    assert set(scene) == {0, 1, 2}  # every scene is drawn
    assert (np.asarray(toy_bank.target_category)[scene, target] >= 0).all()
    free = np.asarray(toy_bank.free)
    pos = np.asarray(st.pos)
    assert free[scene, pos[:, 0], pos[:, 1]].all()
    shortest = np.asarray(st.shortest)
    assert (shortest >= 1).all() and (shortest < env.unreachable).all()
    goal = np.asarray(st.goal)
    assert np.asarray(env.goal_ok)[scene, target, goal].all()
    pose_mode = env.config.goal_mode == "pose"
    field = goal if pose_mode else np.zeros_like(goal)
    heading = np.asarray(st.heading)
    d = np.asarray(env.dist)[scene, target, field, heading, pos[:, 0], pos[:, 1]]
    np.testing.assert_array_equal(d, shortest)
    np.testing.assert_array_equal(
        np.asarray(jax.jit(jax.vmap(env.geodesic_distance))(st)), shortest
    )
    # shortest is the scipy BFS distance to the displayed pose's region (pose mode) or to the
    # region of any of the target's poses (object mode)
    poses, valid = np.asarray(toy_bank.goal_pose), np.asarray(toy_bank.goal_valid)
    cfg = env.config
    for i in range(0, 256, 16):
        s, t, g = scene[i], target[i], goal[i]
        goals = poses[s, t, g][None] if pose_mode else poses[s, t][valid[s, t]]
        ref = reference.distances(
            free[s],
            list(map(tuple, goals)),
            4,
            cfg.success_distance,
            cfg.heading_tolerance_deg,
            toy_bank.n_headings,
        )
        assert ref[heading[i], pos[i, 0], pos[i, 1]] == shortest[i]
    assert (np.asarray(st.time) == 0).all() and (np.asarray(st.prev_action) == -1).all()
    # the goal view is the view from the goal pose
    gp = np.asarray(toy_bank.goal_pose)[scene[0], target[0], int(st.goal[0])]
    rgb, _, _ = env.render_pose(jnp.int32(scene[0]), jnp.asarray(gp[:2]), jnp.int32(gp[2]), params)
    np.testing.assert_array_equal(np.asarray(obs["goal_rgb"][0]), np.asarray(rgb))


def _mask_draw(env, key, params):
    """The start draw as a scan of the whole field (`uniform_cell` over the ``[nh * H, W]``
    mask): what `NavEnv.reset_state` reads from its per-line counts instead."""
    from neonav_jax.env.api import uniform_cell
    from neonav_jax.env.expert import goal_field

    st = env.reset_state(key, params)  # the scene, target and goal draws come first
    k_start = jax.random.split(key, 4)[3]
    d = goal_field(env.dist, st.scene, st.target, st.goal).astype(jnp.int32).reshape(-1)
    base = (d != env.unreachable) & (d >= 1)
    within = base & (d >= params.min_start_distance) & (d <= params.max_start_distance)
    mask = jnp.where(jnp.any(within), within, base)
    s = uniform_cell(k_start, mask.reshape(-1, env.dist.shape[-1]))
    return s, d[s]


@pytest.mark.parametrize("bounds", [(1, 1_000_000), (3, 4), (2, 2), (5, 3), (900, 1000), (-5, 0)])
def test_start_draw_from_line_counts_is_the_field_scan(mode_env, key, bounds):
    """The same keys give the same start state and shortest distance as a scan of the field,
    inside the bounds, on an empty window (the fallback to any reachable state) and past
    the largest distance."""
    env = mode_env
    params = env.default_params.replace(min_start_distance=bounds[0], max_start_distance=bounds[1])
    keys = jax.random.split(key, 512)
    st = jax.jit(jax.vmap(env.reset_state, in_axes=(0, None)))(keys, params)
    s_ref, d_ref = jax.jit(jax.vmap(lambda k: _mask_draw(env, k, params)))(keys)
    h, w = env.dist.shape[-2:]
    s = (np.asarray(st.heading) * h + np.asarray(st.pos[:, 0])) * w + np.asarray(st.pos[:, 1])
    np.testing.assert_array_equal(s, np.asarray(s_ref))
    np.testing.assert_array_equal(np.asarray(st.shortest), np.asarray(d_ref))
    assert len(set(s.tolist())) > 8  # many states drawn, not one


def test_start_distance_bounds(env, key):
    params = env.default_params.replace(min_start_distance=3, max_start_distance=4)
    _, st = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(jax.random.split(key, 128), params)
    s = np.asarray(st.shortest)
    assert ((s >= 3) & (s <= 4)).all()


def _state(env, scene, target, pos, heading, params, goal=0):
    st = env.reset_state(jax.random.key(0), params)
    return st.replace(
        scene=jnp.int32(scene),
        target=jnp.int32(target),
        goal=jnp.int32(goal),
        pos=jnp.array(pos, jnp.int32),
        heading=jnp.int32(heading),
    )


def test_step_rewards_collision_and_success(env):
    params = env.default_params
    step = jax.jit(env.step)
    # scene 0: the table blocks (2, 3); from (2, 2) facing +x MoveAhead collides.
    st = _state(env, 0, 0, (2, 2), 0, params)
    _, st1, r, term, trunc, info = step(jax.random.key(1), st, core.MOVE_AHEAD, params)
    assert bool(info["collided"]) and not bool(term) and not bool(trunc)
    assert tuple(np.asarray(st1.pos)) == (2, 2) and int(st1.collisions) == 1
    np.testing.assert_allclose(float(r), params.reward_step + params.reward_collision)
    # (2, 2, 0) is a goal pose: Stop succeeds there.
    _, st2, r, term, _, info = step(jax.random.key(2), st1, core.STOP, params)
    assert bool(term) and bool(info["success"]) and bool(info["episode_success"])
    np.testing.assert_allclose(float(r), params.reward_step + params.reward_success)
    assert int(info["episode_length"]) == 2 and int(info["episode_collisions"]) == 1
    # Stop facing away fails.
    st = _state(env, 0, 0, (2, 2), 2, params)
    _, _, r, term, _, info = step(jax.random.key(3), st, core.STOP, params)
    assert bool(term) and not bool(info["success"])
    assert bool(info["optimal_actions"][core.ROTATE_LEFT]) or bool(
        info["optimal_actions"][core.ROTATE_RIGHT]
    )


def test_truncation_at_max_steps(env):
    params = env.default_params.replace(max_steps=3)
    st = _state(env, 2, 0, (0, 0), 2, params)
    step = jax.jit(env.step)  # one program, not ~100 eager ones
    for i in range(3):
        _, st, _, term, trunc, _ = step(jax.random.key(i), st, core.ROTATE_LEFT, params)
        assert not bool(term)
        assert bool(trunc) == (i == 2)


def test_arrival_variant(toy_bank):
    env = NavEnv(toy_bank, EnvConfig(image_size=S, success_on_arrival=True))
    params = env.default_params
    st = _state(env, 0, 0, (2, 1), 0, params)  # one cell west of the goal (2, 2, 0): inside
    _, _, _, term, _, info = env.step(jax.random.key(0), st, core.MOVE_BACK, params)
    # (2, 0) is 0.5 m from the goal: still inside the region, so arrival ends the episode
    assert bool(term) and bool(info["success"])


def test_vmap_over_params(env, key):
    params = jax.vmap(lambda h, m: EnvParams(camera_height=h, max_steps=m))(
        jnp.array([0.5, 1.5]), jnp.array([1, 100])
    )
    keys = jax.random.split(key, 2)
    obs, st = jax.jit(jax.vmap(env.reset))(keys, params)
    st = st.replace(
        scene=st.scene[:1].repeat(2), pos=st.pos[:1].repeat(2, 0), heading=st.heading[:1].repeat(2)
    )
    obs, st, _, _, trunc, _ = jax.jit(jax.vmap(env.step))(
        keys, st, jnp.array([4, 4], jnp.int32), params
    )
    np.testing.assert_array_equal(np.asarray(trunc), [True, False])
    assert not np.array_equal(np.asarray(obs["depth"][0]), np.asarray(obs["depth"][1]))


def test_goal_view_table(env, toy_bank):
    params = env.default_params
    table = np.asarray(env.goal_view_table(params, batch_size=7))
    valid = np.asarray(toy_bank.goal_valid)
    assert table.shape == (*valid.shape, S, S, 3) and table.dtype == np.uint8
    assert not table[~valid].any()
    view = jax.jit(env.goal_view)
    for s, t, g in zip(*np.nonzero(valid), strict=True):
        st = env.reset_state(jax.random.key(0), params).replace(
            scene=jnp.int32(s), target=jnp.int32(t), goal=jnp.int32(g)
        )
        np.testing.assert_array_equal(table[s, t, g], np.asarray(view(st, params)))
    with pytest.raises(ValueError, match="goal_view_table"):  # a table of another env
        AutoReset(env, goal_views=jnp.asarray(table[:, :, :1]))
    # another camera gives another table: it is rendered with the params given
    other = np.asarray(env.goal_view_table(params.replace(camera_height=0.3)))
    assert not np.array_equal(other[valid], table[valid])


@pytest.mark.parametrize("table", [False, True], ids=["rendered", "table"])
def test_auto_reset(env, key, table):
    views = env.goal_view_table(env.default_params) if table else None
    wrapped = AutoReset(env, keep_final_obs=True, goal_views=views)
    params = env.default_params.replace(max_steps=5)
    n = 16
    keys = jax.random.split(key, n)
    obs, st = jax.jit(jax.vmap(wrapped.reset, in_axes=(0, None)))(keys, params)
    step = jax.jit(jax.vmap(wrapped.step, in_axes=(0, 0, 0, None)))
    observe = jax.jit(jax.vmap(env.observe, in_axes=(0, None)))
    labels = jax.jit(jax.vmap(env.optimal_actions))
    goal_view = jax.jit(jax.vmap(env.goal_view, in_axes=(0, None)))
    ends = 0
    for t in range(12):
        ks = jax.random.split(jax.random.fold_in(key, t), n)
        act = jnp.full((n,), core.ROTATE_LEFT if t % 3 else core.MOVE_AHEAD, jnp.int32)
        prev = st
        obs, st, _, term, trunc, info = step(ks, st, act, params)
        done = np.asarray(term | trunc)
        ends += done.sum()
        time = np.asarray(st.time)
        assert (time[done] == 0).all() and (time[~done] == np.asarray(prev.time)[~done] + 1).all()
        # the returned observation and expert labels belong to the returned state
        ref = observe(st, params)
        np.testing.assert_array_equal(np.asarray(obs["rgb"]), np.asarray(ref["rgb"]))
        goal = goal_view(st, params)
        np.testing.assert_array_equal(np.asarray(obs["goal_rgb"]), np.asarray(goal))
        np.testing.assert_array_equal(np.asarray(info["optimal_actions"]), np.asarray(labels(st)))
        assert info["final_obs"]["rgb"].shape == (n, S, S, 3)
    assert ends == 2 * n  # every env truncates at steps 5 and 10


def test_construction_errors(toy_bank):
    with pytest.raises(ValueError, match="renderer"):
        NavEnv(toy_bank, EnvConfig(renderer="opengl"))
    with pytest.raises(ValueError, match="image_size"):
        NavEnv(toy_bank, EnvConfig(image_size=0))
    with pytest.raises(ValueError, match="scene_ids"):
        NavEnv(toy_bank, EnvConfig(scene_ids=(0, 3)))
    with pytest.raises(ValueError, match="scene_ids"):
        NavEnv(toy_bank, EnvConfig(scene_ids=(-1,)))
    with pytest.raises(ValueError, match="goal_mode must be one of 'pose', 'object'; got 'any'"):
        NavEnv(toy_bank, EnvConfig(goal_mode="any"))
    pose = np.asarray(toy_bank.goal_pose).copy()
    pose[0, 0, 0] = (2, 3, 0)  # the table's cell
    with pytest.raises(ValueError, match="Toy0 target slot 0 goal 0.*wall or object"):
        NavEnv(toy_bank.replace(goal_pose=pose))
    pose[0, 0, 0] = (2, 2, 5)
    with pytest.raises(ValueError, match="heading"):
        NavEnv(toy_bank.replace(goal_pose=pose))


def test_config_is_hashable_and_frozen():
    cfg = EnvConfig()
    hash(cfg)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.image_size = 3


def test_a_wrong_goal_view_table_is_refused_by_name(env):
    from neonav_jax.env import AutoReset

    bad = jnp.zeros((1, 2, 3, env.image_size, env.image_size, 3), jnp.uint8)
    with pytest.raises(ValueError, match=r"AutoReset\(goal_views=...\) must be .*uint8 of shape"):
        AutoReset(env, goal_views=bad)
    with pytest.raises(ValueError, match="got float32"):
        table = env.goal_view_table(env.default_params)
        AutoReset(env, goal_views=table.astype(jnp.float32))
