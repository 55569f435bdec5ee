"""The view table (`neonav_jax.tables.views`): looked-up views equal fresh renders bit for bit in
real iTHOR rooms, a table over its memory limit is refused with the size it needs, and the
render cache (`neonav_jax.env.render_cache`) renders a table once, then loads it."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from neonav_jax.env import EnvConfig, NavEnv
from neonav_jax.tables.views import ViewTableTooLarge, build_view_table, table_bytes

# One worker runs this module (`make test`: --dist loadgroup): its module fixtures and their
# compiled programs are built once, not once per xdist worker.
pytestmark = pytest.mark.xdist_group("views")


@pytest.fixture(scope="module")
def rooms_env():
    from neonav_jax.scenes.compile import compile_bank
    from neonav_jax.scenes.ithor import load_ithor

    names = ("FloorPlan1", "FloorPlan212", "FloorPlan430")  # a kitchen, living room, bathroom
    rooms = [r for r in load_ithor("all") if r.id in names]
    assert len(rooms) == 3
    return NavEnv(compile_bank(rooms), EnvConfig(image_size=16))


def test_table_views_equal_fresh_renders_in_real_rooms(rooms_env):
    env = rooms_env
    params = env.default_params
    table = build_view_table(env, params, verbose=False, cache=False)  # the renderer itself
    assert table.nbytes == table_bytes(env)
    free = np.asarray(env.bank.free)
    rng = np.random.default_rng(0)
    cells = np.argwhere(free)  # (scene, row, col) of every free cell of the three rooms
    pick = cells[rng.choice(len(cells), 96, replace=False)]
    scene = jnp.asarray(pick[:, 0], jnp.int32)
    pos = jnp.asarray(pick[:, 1:], jnp.int32)
    heading = jnp.asarray(rng.integers(0, env.n_headings, 96), jnp.int32)
    # rendered the way a training step renders: vmapped over envs inside one jit
    fresh = jax.jit(jax.vmap(lambda s, p, h: env.render_pose(s, p, h, params)[0]))(
        scene, pos, heading
    )
    looked = jax.jit(jax.vmap(table.lookup))(scene, pos, heading)
    assert np.asarray(fresh).std() > 10  # real views, not blanks
    np.testing.assert_array_equal(np.asarray(looked), np.asarray(fresh))
    # each room's slots are its free cells, nothing else
    slot = np.asarray(table.slot)
    np.testing.assert_array_equal(slot >= 0, free)
    assert sorted(slot[free].tolist()) == list(range(int(free.sum())))


def test_table_over_its_limit_names_the_size(rooms_env):
    need = table_bytes(rooms_env)
    with pytest.raises(ViewTableTooLarge, match=r"would need .* MiB.*view_table_max_mb"):
        build_view_table(rooms_env, rooms_env.default_params, max_bytes=need - 1)


def test_training_step_turns_an_oversized_table_into_a_config_error(rooms_env):
    """The run refuses before training, naming the size and the two config keys."""
    from neonav_jax.config import ConfigError
    from neonav_jax.train import imitation

    with pytest.raises(ConfigError, match=r"config.view_table: .*would need .*view_table_max_mb"):
        imitation.make_one_step(
            rooms_env, rooms_env.default_params, None, None, view_table=True, view_table_max_mb=0.01
        )


def test_wrapped_env_runs_the_same_episodes_and_auto_resets(rooms_env):
    """`ViewTableEnv`: a policy that acts on what it sees has the same episodes as in the
    rendering env, and an `AutoReset` over it returns the rendered observation after a step
    and after a reset; a table over its limit is refused at wrap time."""
    from neonav_jax import rollouts
    from neonav_jax.env.api import AutoReset
    from neonav_jax.env.core import STOP
    from neonav_jax.tables.views import ViewTableEnv

    def sighted(pstate, obs, prev, key):  # the action is a hash of the pixels
        h = jnp.sum(obs["rgb"].astype(jnp.int32) * jnp.arange(3), axis=(1, 2, 3))
        return (h % 7).astype(jnp.int32), pstate

    env, params = rooms_env, rooms_env.default_params.replace(max_steps=60)
    wrapped = ViewTableEnv(env, params)
    key = jax.random.PRNGKey(3)
    plain = rollouts.run_episodes(env, params, sighted, key, 16)
    looked = rollouts.run_episodes(wrapped, params, sighted, key, 16)
    assert plain["steps"].min() < plain["steps"].max()  # episodes of different lengths
    for k in ("steps", "success", "collisions", "optimal", "start", "finished"):
        np.testing.assert_array_equal(looked[k], plain[k], err_msg=k)

    auto = AutoReset(wrapped)
    obs, state = jax.jit(auto.reset)(key, params)
    render = jax.jit(env.render_pose)
    # a move, then Stop: it ends the episode and the observation is the next one's start
    for action in (jnp.int32(0), jnp.int32(STOP)):
        obs, state, *_ = jax.jit(auto.step)(key, state, action, params)
        fresh = render(state.scene, state.pos, state.heading, params)[0]
        np.testing.assert_array_equal(np.asarray(obs["rgb"]), np.asarray(fresh))
    with pytest.raises(ViewTableTooLarge, match="would need"):
        ViewTableEnv(env, params, max_bytes=table_bytes(env) - 1)


def test_a_table_is_rendered_once_then_loaded_and_a_bad_file_rendered_again(
    toy_bank, tmp_path, monkeypatch, capsys
):
    from neonav_jax.env import render_cache

    monkeypatch.setenv("NEONAV_JAX_VIEW_CACHE", str(tmp_path))
    env = NavEnv(toy_bank, EnvConfig(image_size=8))
    params = env.default_params
    first = build_view_table(env, params)
    assert "rendered in" in capsys.readouterr().out
    (stored,) = tmp_path.glob("*.npy")
    render_pose = NavEnv.render_pose
    with monkeypatch.context() as m:  # a second build renders nothing
        m.setattr(NavEnv, "render_pose", lambda *a: pytest.fail("rendered again"))
        again = build_view_table(env, params)
    assert "loaded from" in capsys.readouterr().out
    np.testing.assert_array_equal(np.asarray(again.rgb), np.asarray(first.rgb))
    assert NavEnv.render_pose is render_pose
    # another camera, or another XLA_FLAGS (a few pixels move with the optimisation level),
    # is another table
    low = build_view_table(env, params.replace(camera_height=0.5), verbose=False)
    assert not np.array_equal(np.asarray(low.rgb), np.asarray(first.rgb))
    assert len(list(tmp_path.glob("*.npy"))) == 2
    key = render_cache.render_key("view_table", env, params)
    flags = os.environ.get("XLA_FLAGS", "")
    monkeypatch.setenv("XLA_FLAGS", f"{flags} --xla_force_host_platform_device_count=4")
    assert render_cache.render_key("view_table", env, params) == key  # devices: same pixels
    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_optimization_level=3")
    assert render_cache.render_key("view_table", env, params) != key
    monkeypatch.undo()
    monkeypatch.setenv("NEONAV_JAX_VIEW_CACHE", str(tmp_path))
    # a damaged file: said, rendered again, replaced
    stored.write_bytes(b"not an array")
    redone = build_view_table(env, params)
    assert "unreadable" in capsys.readouterr().err
    np.testing.assert_array_equal(np.asarray(redone.rgb), np.asarray(first.rgb))
    np.testing.assert_array_equal(np.load(stored), np.asarray(first.rgb))
    # goal views go through the same cache, to the same pixels as a fresh render
    goal = env.goal_view_table(params)
    assert len(list(tmp_path.glob("*.npy"))) == 3
    np.testing.assert_array_equal(np.asarray(goal), np.asarray(env.goal_view_table(params)))
    fresh = env.goal_view_table(params, cache=False)
    np.testing.assert_array_equal(np.asarray(goal), np.asarray(fresh))


def test_an_unusable_cache_folder_renders_and_says_so(toy_bank, tmp_path, monkeypatch, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("a file where the folder should be")
    monkeypatch.setenv("NEONAV_JAX_VIEW_CACHE", str(blocker / "views"))
    env = NavEnv(toy_bank, EnvConfig(image_size=8))
    table = build_view_table(env, env.default_params, verbose=False)
    assert "cannot use" in capsys.readouterr().err
    fresh = build_view_table(env, env.default_params, verbose=False, cache=False)
    np.testing.assert_array_equal(np.asarray(table.rgb), np.asarray(fresh.rgb))


def test_the_render_key_reads_the_rendering_code_and_the_feature_key_features_py(
    toy_bank, tmp_path, monkeypatch
):
    """Editing a module no render reads (features.py, metrics, the gymnax adapter) keeps the
    view tables; editing the renderer, or features.py for a feature table, is another key."""
    from neonav_jax.env import render_cache
    from neonav_jax.tables import features

    names = {f.name for f in render_cache.code_files()}
    assert {"render.py", "views.py", "api.py", "core.py", "expert.py"} <= names
    assert not names & {"features.py", "metrics.py", "gymnax_env.py"}
    monkeypatch.setenv("NEONAV_JAX_VIEW_CACHE", str(tmp_path))
    env = NavEnv(toy_bank, EnvConfig(image_size=8))
    params = env.default_params
    real_digest, real_key = render_cache.source_digest, render_cache.render_key
    keys: dict[str, list[str]] = {}

    def key(name, *a, **k):
        keys.setdefault(name, []).append(real_key(name, *a, **k))
        return keys[name][-1]

    def edited(path):  # the digest as if `path` had other bytes
        return lambda files: real_digest(files) + ("x" * any(str(f).endswith(path) for f in files))

    monkeypatch.setattr(render_cache, "render_key", key)
    enc = lambda x: x.reshape(x.shape[0], -1)[:, :4].astype(jnp.float32)  # noqa: E731
    for path in ("tables/features.py", "env/render.py", None):
        monkeypatch.setattr(render_cache, "source_digest", edited(path) if path else real_digest)
        features.build_feature_table(env, params, enc, "enc", dim=4, verbose=False)
    view, feat = keys["view_table"], keys["feature_table"]
    assert len(view) == len(feat) == 3
    assert view[0] == view[2] != view[1]  # features.py edited: the same views; render.py: not
    assert feat[0] != feat[2] and feat[1] != feat[2]  # either edit: other features
