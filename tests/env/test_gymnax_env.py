"""The gymnax adapter keeps gymnax's conventions: an `Environment` subclass with spaces, whose
jitted, vmapped rollouts stay inside the spaces, and whose auto-reset is gymnax's own."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

gymnax = pytest.importorskip("gymnax")

from gymnax.environments import environment, spaces  # noqa: E402

from neonav_jax.env import EnvConfig, NavEnv, core  # noqa: E402
from neonav_jax.env import gymnax_env as gx  # noqa: E402

S = 8


@pytest.fixture(scope="module")
def nav(toy_bank):
    return NavEnv(toy_bank, EnvConfig(image_size=S))


@pytest.fixture(scope="module")
def env(nav):
    return gx.GymnaxNavEnv(nav)


def _unpack(out):
    """``(obs, state, reward, done, info)`` for either gymnax step signature; ``info["terminal"]``
    is what gymnax's discount counts as the end (time-outs too in 0.0.x, not in >= 1.0)."""
    if gx.GYMNAX_SPLIT_DONE:
        obs, state, reward, terminated, truncated, info = out
        return obs, state, reward, terminated | truncated, dict(info, terminal=terminated)
    obs, state, reward, done, info = out
    return obs, state, reward, done, dict(info, terminal=done)


def test_is_a_gymnax_environment_with_spaces(env):
    params = env.default_params
    assert isinstance(env, environment.Environment)
    assert isinstance(params, environment.EnvParams)
    assert params.max_steps_in_episode == core.EnvParams().max_steps
    act, obs = env.action_space(params), env.observation_space(params)
    assert isinstance(act, spaces.Discrete) and act.n == env.num_actions == 7
    assert isinstance(obs, spaces.Box)
    assert obs.shape == (S, S, 6) and obs.dtype == jnp.uint8
    assert (obs.low, obs.high) == (0, 255)
    assert isinstance(env.state_space(params), spaces.Dict)
    assert env.name == "NeoNav-ImageGoal-v0"


# gymnax 0.0.x's Discrete samples with `astype(jnp.int_)` (int64 without x64): its warning.
@pytest.mark.filterwarnings("ignore:Explicitly requested dtype int64")
def test_jitted_vmapped_rollout_stays_in_the_spaces(env, key):
    """Reset and 40 steps of 16 envs with actions sampled from the action space, in one jitted
    scan: `contains` holds on every observation, action and state, and the shapes and dtypes
    are the spaces' (gymnax's Box.contains checks the range only)."""
    params = env.default_params.replace(max_steps_in_episode=12)
    b, t = 16, 40
    obs_space, act_space = env.observation_space(params), env.action_space(params)
    state_space = env.state_space(params)
    step = jax.vmap(env.step, in_axes=(0, 0, 0, None))

    @jax.jit
    def rollout(key):
        k0, k1 = jax.random.split(key)
        obs, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k0, b), params)

        def body(carry, k):
            obs, state = carry
            ka, ks = jax.random.split(k)
            action = jax.vmap(act_space.sample)(jax.random.split(ka, b)).astype(jnp.int32)
            out = step(jax.random.split(ks, b), state, action, params)
            obs2, state2, reward, done, info = _unpack(out)
            ok = (
                jax.vmap(obs_space.contains)(obs2)
                & jax.vmap(act_space.contains)(action)
                & jax.vmap(state_space.contains)(state2)
            )
            ys = (ok, obs2, done, reward, info["discount"], info["terminal"])
            return (obs2, state2), ys

        _, ys = jax.lax.scan(body, (obs, state), jax.random.split(k1, t))
        first_ok = jax.vmap(obs_space.contains)(obs) & jax.vmap(state_space.contains)(state)
        return first_ok, obs, *ys

    first_ok, obs, ok, seen, done, reward, discount, terminal = rollout(key)
    assert bool(first_ok.all()) and bool(ok.all())
    assert obs.shape == (b, *obs_space.shape) and obs.dtype == obs_space.dtype
    assert seen.shape == (t, b, *obs_space.shape) and seen.dtype == obs_space.dtype
    assert done.shape == (t, b) and done.dtype == jnp.bool_
    assert reward.shape == (t, b) and np.isfinite(np.asarray(reward)).all()
    assert bool(done.any()) and bool((~done).any())
    np.testing.assert_array_equal(np.asarray(discount), np.where(np.asarray(terminal), 0.0, 1.0))


def test_step_is_navenv_step_and_auto_resets(env, nav, key):
    """Where the episode goes on, obs and state are `NavEnv.step`'s; where it ends they are a
    fresh episode drawn with gymnax's reset key (the second half of the step key)."""
    params = env.default_params
    p = env.nav_params(params)
    b = 32
    k0, k1, k2 = jax.random.split(key, 3)
    obs, state = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(jax.random.split(k0, b), params)
    nav_obs, nav_state = jax.jit(jax.vmap(nav.reset, in_axes=(0, None)))(jax.random.split(k0, b), p)
    np.testing.assert_array_equal(obs, gx.stack_obs(nav_obs["rgb"], nav_obs["goal_rgb"]))
    # A mix of Stops (episode over) and moves.
    action = jnp.where(jax.random.bernoulli(k1, 0.5, (b,)), core.STOP, core.MOVE_AHEAD)
    keys = jax.random.split(k2, b)
    obs2, state2, reward, done, info = _unpack(
        jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))(keys, state, action, params)
    )
    ref_obs, ref_state, ref_reward, term, trunc, ref_info = jax.jit(
        jax.vmap(nav.step, in_axes=(0, 0, 0, None))
    )(keys, nav_state, action, p)
    np.testing.assert_array_equal(done, term | trunc)
    np.testing.assert_array_equal(done, action == core.STOP)
    np.testing.assert_allclose(reward, ref_reward)
    np.testing.assert_array_equal(info["episode_success"], ref_info["episode_success"])
    fresh_obs, fresh = jax.jit(jax.vmap(env.reset_env, in_axes=(0, None)))(
        jax.vmap(lambda k: jax.random.split(k)[1])(keys), params
    )
    d = np.asarray(done)
    ref = gx.stack_obs(ref_obs["rgb"], ref_obs["goal_rgb"])
    np.testing.assert_array_equal(np.asarray(obs2)[~d], np.asarray(ref)[~d])
    np.testing.assert_array_equal(np.asarray(obs2)[d], np.asarray(fresh_obs)[d])
    for name in ("pos", "heading", "time", "scene", "target", "goal"):
        got, want, new = (np.asarray(getattr(s, name)) for s in (state2, ref_state, fresh))
        np.testing.assert_array_equal(got[~d], want[~d], err_msg=name)
        np.testing.assert_array_equal(got[d], new[d], err_msg=name)
    assert (np.asarray(state2.time)[d] == 0).all()


def test_time_limit_is_gymnax_max_steps_in_episode(env, key):
    """Turning in place never ends an episode by itself: it ends at max_steps_in_episode
    (``done`` in gymnax 0.0.x, ``truncated`` in gymnax >= 1.0) and restarts at time 0."""
    params = env.default_params.replace(max_steps_in_episode=3)
    _, state = env.reset(key, params)
    dones = []
    for t in range(7):
        out = env.step(jax.random.fold_in(key, t), state, core.ROTATE_LEFT, params)
        if gx.GYMNAX_SPLIT_DONE:
            assert not bool(out[3])  # not terminated
            dones.append(bool(out[4]))
        else:
            dones.append(bool(out[3]))
        state = out[1]
    assert dones == [False, False, True, False, False, True, False]
    assert int(state.time) == 1


def test_goal_table_gives_the_same_observations(nav, key):
    """`goal_views=nav.goal_view_table(...)` looks the goal view up: same observations."""
    params = gx.GymnaxParams(max_steps_in_episode=5, nav=nav.default_params)
    plain = gx.GymnaxNavEnv(nav)
    table = gx.GymnaxNavEnv(nav, goal_views=nav.goal_view_table(params.nav))
    keys = jax.random.split(key, 24)
    for e in (plain, table):
        assert e.observation_space(params).shape == (S, S, 6)
    a = jnp.full((24,), core.STOP, jnp.int32)  # every env resets

    @jax.jit
    def reset_and_stop():
        out = []
        for e in (plain, table):
            o, s = jax.vmap(e.reset, in_axes=(0, None))(keys, params)
            out.append(
                (o, _unpack(jax.vmap(e.step, in_axes=(0, 0, 0, None))(keys, s, a, params))[0])
            )
        return out

    (o1, n1), (o2, n2) = reset_and_stop()
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(n1, n2)
    with pytest.raises(ValueError, match="goal_view_table"):
        gx.GymnaxNavEnv(nav, goal_views=jnp.zeros((2, S, S, 3), jnp.uint8))


def test_expert_succeeds_through_the_adapter(env, key):
    """The expert's actions (read from the state) reach every goal; success and the success
    reward come out of gymnax's step, and split_obs recovers the goal view."""
    params = env.default_params.replace(max_steps_in_episode=60)
    b = 16
    obs, state = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(jax.random.split(key, b), params)
    np.testing.assert_array_equal(gx.split_obs(obs)["goal_rgb"], state.goal_rgb)

    @jax.jit
    def expert_step(k, state):
        action = jnp.argmax(jax.vmap(env.nav.optimal_actions)(state), -1).astype(jnp.int32)
        return _unpack(jax.vmap(env.step, in_axes=(0, 0, 0, None))(k, state, action, params))

    ended, succeeded = np.zeros(b, bool), np.zeros(b, bool)
    for t in range(60):
        _, state, reward, done, info = expert_step(
            jax.random.split(jax.random.fold_in(key, t), b), state
        )
        new = np.asarray(done) & ~ended
        succeeded |= new & np.asarray(info["episode_success"])
        assert (np.asarray(reward)[new] > 5).all()  # the success reward
        ended |= new
        if ended.all():
            break
    assert ended.all() and succeeded.all()


def test_gymnax_purerl_wrappers(env, key):
    """PureJaxRL's wrappers (gymnax.wrappers.purerl) stack on the adapter."""
    from gymnax.wrappers.purerl import FlattenObservationWrapper, LogWrapper

    wrapped = LogWrapper(FlattenObservationWrapper(env))
    params = env.default_params.replace(max_steps_in_episode=4)
    obs, state = wrapped.reset(key, params)
    assert obs.shape == (S * S * 6,)
    for t in range(5):
        obs, state, reward, *_, info = wrapped.step(jax.random.fold_in(key, t), state, 4, params)
    assert int(info["returned_episode_lengths"]) == 4
    assert obs.shape == (S * S * 6,)


def test_make_builds_ithor_rooms():
    env, params = gx.make(room_types=("bathroom",), scenes_per_type=1, image_size=S, max_steps=9)
    assert env.nav.bank.scene_names == ("FloorPlan401",)
    assert params.max_steps_in_episode == 9 and env.nav_params(params).max_steps == 9
    assert env.goal_views is not None
    with pytest.raises(TypeError, match="NavEnv"):
        gx.GymnaxNavEnv(env)
