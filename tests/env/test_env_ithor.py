"""The world on all 120 iTHOR rooms: expert vs scipy BFS, expert rollouts, renderer agreement."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from neonav_jax.env import EnvConfig, NavEnv, core, render
from neonav_jax.scenes.bank import CELL_SIZE

# One worker runs this module (`make test`: --dist loadgroup), so its module fixtures are
# built once, not once per xdist worker.
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ithor")]


@pytest.fixture(scope="module")
def ithor_bank():
    from neonav_jax.scenes.compile import compile_bank
    from neonav_jax.scenes.ithor import load_ithor

    bank = compile_bank(load_ithor("all"))
    assert bank.num_scenes == 120
    return bank


@pytest.fixture(scope="module", params=["pose", "object"])
def ithor_env(ithor_bank, request):
    return NavEnv(ithor_bank, EnvConfig(image_size=4, goal_mode=request.param))


def test_expert_matches_scipy_on_all_rooms(ithor_env, ithor_bank, reference):
    d = np.asarray(ithor_env.dist).astype(np.float64)
    d[d == ithor_env.unreachable] = np.inf
    ref = reference.fields(ithor_bank, ithor_env.config)
    assert d.shape == ref.shape
    for s in range(120):
        np.testing.assert_array_equal(d[s], ref[s], err_msg=ithor_bank.scene_names[s])
    # every room has targets with fields; in pose mode one per valid goal pose
    fields = np.isfinite(ref).reshape(*ref.shape[:3], -1).any(-1)
    assert fields.any(axis=(1, 2)).all() and fields.sum() >= 120 * 3
    if ithor_env.config.goal_mode == "pose":
        np.testing.assert_array_equal(fields, np.asarray(ithor_bank.goal_valid))


def test_expert_rollouts_on_all_rooms(ithor_env, key):
    from test_expert import rollout_expert  # noqa: PLC0415 (sibling test module)

    params = ithor_env.default_params.replace(max_steps=400)
    k1, k2 = jax.random.split(key)
    steps, success, shortest = map(np.asarray, rollout_expert(ithor_env, params, k1, 512, k2))
    assert success.all()
    np.testing.assert_array_equal(steps, shortest + 1)


def _random_poses(bank, rng, per_room):
    """Per room `per_room` camera poses on random free cells, jittered within the cell, with a
    uniformly random yaw (harder than the env's grid poses)."""
    free = np.asarray(bank.free)
    origin = np.asarray(bank.origin)
    scenes, xyz, yaw = [], [], []
    for s in range(bank.num_scenes):
        cells = np.argwhere(free[s])
        pick = cells[rng.integers(len(cells), size=per_room)]
        jitter = rng.uniform(-0.4, 0.4, (per_room, 2)) * CELL_SIZE
        x = origin[s, 0] + (pick[:, 1] + 0.5) * CELL_SIZE + jitter[:, 0]
        y = origin[s, 1] + (pick[:, 0] + 0.5) * CELL_SIZE + jitter[:, 1]
        z = rng.uniform(0.3, 1.8, per_room)
        scenes += [s] * per_room
        xyz.append(np.stack([x, y, z], 1))
        yaw.append(rng.uniform(0, 2 * np.pi, per_room))
    return np.array(scenes), np.concatenate(xyz).astype(np.float32), np.concatenate(yaw)


def _agreement(bank, scenes, xyz, yaw, size):
    def both(s, o, y):
        dirs = render.camera_dirs(y, size, 90.0)
        c, h, col, v = bank.box_center[s], bank.box_half[s], bank.box_color[s], bank.box_valid[s]
        _, a = render.cast_fused(c, h, v, o, dirs)
        _, b = render.cast_mjx(c, h, col, v, o, dirs)
        return a, b

    bank = jax.tree_util.tree_map(jnp.asarray, bank)
    fn = jax.jit(jax.vmap(both))
    a, b = fn(jnp.asarray(scenes), jnp.asarray(xyz), jnp.asarray(yaw, jnp.float32))
    return np.asarray(a), np.asarray(b)


def test_renderers_agree_on_all_rooms(ithor_bank, rng):
    scenes, xyz, yaw = _random_poses(ithor_bank, rng, 4)
    a, b = _agreement(ithor_bank, scenes, xyz, yaw, 24)
    agree = (a == b).mean()
    print(f"fused vs mjx hit ids, 120 rooms x 4 poses, 24x24: {100 * agree:.3f} % agree")
    assert agree >= 0.999
    assert (a >= 0).mean() > 0.99  # rooms are closed: almost every ray hits a box
    assert len(np.unique(a)) > 20


def test_renderers_agree_full_size_subset(ithor_bank, rng):
    sub = ithor_bank.take(np.arange(0, 120, 12))
    scenes, xyz, yaw = _random_poses(sub, rng, 2)
    a, b = _agreement(sub, scenes, xyz, yaw, 64)
    agree = (a == b).mean()
    print(f"fused vs mjx hit ids, 10 rooms x 2 poses, 64x64: {100 * agree:.3f} % agree")
    assert agree >= 0.999


def test_env_observations_on_ithor(ithor_bank, key):
    env = NavEnv(ithor_bank, EnvConfig(image_size=16, scene_ids=tuple(range(0, 120, 7))))
    obs, st = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(
        jax.random.split(key, 8), env.default_params
    )
    assert set(np.asarray(st.scene)) <= set(range(0, 120, 7))
    depth = np.asarray(obs["depth"])
    assert (depth > 0).all() and (depth < 20).all()
    assert (np.asarray(obs["semantic"]) >= 0).mean() > 0.99
    assert np.asarray(obs["rgb"]).std() > 5
    assert np.asarray(obs["goal_rgb"]).std() > 5
    # a forward move changes the view or collides
    o2, _, _, _, _, info = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))(
        jax.random.split(key, 8), st, jnp.full(8, core.MOVE_AHEAD, jnp.int32), env.default_params
    )
    changed = (np.asarray(o2["depth"]) != depth).any(axis=(1, 2))
    assert (changed | np.asarray(info["collided"])).all()
