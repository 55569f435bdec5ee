"""Closed-loop evaluation: records of scripted policies agree with what the episodes did."""

import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from neonav_jax import rollouts
from neonav_jax.env import EnvConfig, NavEnv, core


@pytest.fixture(scope="module")
def env(toy_bank):
    return NavEnv(toy_bank, EnvConfig(image_size=4))


def expert_policy(env):
    def policy(policy_state, obs, prev_action, key):
        del obs, prev_action
        opt = jax.vmap(env.optimal_actions)(policy_state)
        return jnp.argmax(opt, axis=1).astype(jnp.int32), policy_state

    return policy


def test_random_walk_records(env, key):
    rec = rollouts.run_episodes(env, env.default_params, rollouts.random_policy, key, 64, 30)
    assert rec["steps"].shape == (64,)
    assert (rec["steps"] >= 1).all() and (rec["steps"] <= 30).all()
    assert (rec["collisions"] <= rec["steps"]).all()
    assert (rec["optimal"] <= rec["steps"]).all()
    assert (rec["shortest"] == rec["geodesic"] + 1).all()
    # a Stop ends the episode: unfinished episodes ran the whole budget
    assert (rec["steps"][~rec["finished"]] == 30).all()
    tables = rollouts.summary_tables(rec, env.bank)
    assert tables["overall"]["episodes"] == 64
    assert "| room type |" in tables["markdown"]
    assert sum(m["episodes"] for m in tables["by_target"].values()) == 64
    assert "| random |" in rollouts.comparison_markdown({"random": tables})
    assert len(rollouts.records_to_json(rec, env.bank)) == 64


def test_random_walk_seeds_walk_differently_on_the_same_episodes(env, key):
    run = lambda policy: rollouts.run_episodes(env, env.default_params, policy, key, 64, 30)
    a, a_again = run(rollouts.random_policy), run(rollouts.make_random_policy(seed=0))
    b = run(rollouts.make_random_policy(seed=1))
    for k in ("scene", "target", "start", "goal"):  # the episodes: the same draws
        np.testing.assert_array_equal(a[k], b[k])
    np.testing.assert_array_equal(a["steps"], a_again["steps"])  # seed 0 is the plain walk
    assert not np.array_equal(a["steps"], b["steps"])  # another seed walks differently


def test_scripted_stop_policy(env, key):
    """Stop at once: every episode lasts one action and fails (starts are never successes)."""

    def stop(ps, obs, prev, k):
        return jnp.full(prev.shape, core.STOP, jnp.int32), ps

    rec = rollouts.run_episodes(env, env.default_params, stop, key, 16, 20)
    assert (rec["steps"] == 1).all() and not rec["success"].any()
    assert rec["finished"].all()


def test_stateful_expert_policy_is_perfect(env, key):
    """A policy whose state is the env state (known here) follows the expert: SR = SPL = 1.

    This also checks that policy_state threads through the scan and that frozen episodes
    stay frozen."""
    n = 32
    params = env.default_params
    k_reset, _ = jax.random.split(key)
    _, states = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(
        jax.random.split(k_reset, n), params
    )

    def policy(ps, obs, prev, k):
        action, _ = expert_policy(env)(ps, obs, prev, k)
        new, *_ = jax.vmap(env.step_state, in_axes=(0, 0, 0, None))(
            jax.random.split(k, n), ps, action, params
        )
        return action, new

    rec = rollouts.run_episodes(env, params, policy, key, n, 100, policy_state=states)
    assert rec["success"].all()
    np.testing.assert_array_equal(rec["steps"], rec["shortest"])
    np.testing.assert_array_equal(rec["optimal"], rec["steps"])
    t = rollouts.summary_tables(rec, env.bank)["overall"]
    assert t["sr"] == 1.0 and t["spl"] == 1.0 and t["action_accuracy"] == 1.0


def test_bad_arguments(env, key):
    with pytest.raises(ValueError, match="num_episodes"):
        rollouts.run_episodes(env, env.default_params, rollouts.random_policy, key, 0)


def test_dropping_finished_episodes_keeps_every_record(env, key, monkeypatch):
    """A limit over `COMPACT_EVERY` runs in chunks that drop finished episodes from the batch
    (here every 3 steps): a policy that acts on what it sees and on a per-episode counter in
    its state (and a `Whole` part without the episode axis) gives the records of the
    one-program run, episode by episode."""
    sizes = set()  # the batch sizes the policy was traced at

    def sighted(pstate, obs, prev, key):  # (steps taken, the episode's number, a constant)
        count, i, w = pstate
        sizes.add(count.shape[0])
        h = jnp.sum(obs["rgb"].astype(jnp.int32) * jnp.arange(3), axis=(1, 2, 3))
        stop = (count >= 4 + i % 9) & ((h % 3 == 0) | (i % 4 != 0))  # a quarter may go on
        action = jnp.where(stop, core.STOP, (h + count + w.value) % core.STOP)
        return action.astype(jnp.int32), (count + 1, i, w)

    params = env.default_params.replace(max_steps=40)
    n = 48
    zeros = (jnp.zeros(n, jnp.int32), jnp.arange(n), rollouts.Whole(jnp.int32(2)))
    one = jax.jit(rollouts.episodes_fn(env, sighted, n, 40))(params, key, zeros)
    monkeypatch.setattr(rollouts, "COMPACT_EVERY", 3)
    rec = rollouts.run_episodes(env, params, sighted, key, n, 40, zeros)
    steps = np.asarray(one["steps"])
    assert steps.min() < 10 and (steps == 40).any()  # short episodes and ones that last
    assert min(sizes) < n // 2  # the batch shrank
    for k, v in one.items():
        np.testing.assert_array_equal(rec[k], np.asarray(v), err_msg=k)


def test_final_geodesic_of_stops_at_the_start(env, key):
    """Stop at once: the episode ends where it began, so d_T = d_0 and SoftSPL = SR = 0."""

    def stop(ps, obs, prev, k):
        return jnp.full(prev.shape, core.STOP, jnp.int32), ps

    rec = rollouts.run_episodes(env, env.default_params, stop, key, 16, 20)
    np.testing.assert_array_equal(rec["final_geodesic"], rec["geodesic"])
    assert (rec["geodesic"] >= 1).all()
    o = rollouts.summary_tables(rec, env.bank)["overall"]
    assert o["sr"] == 0.0 and o["soft_spl"] == 0.0
    assert o["dist_to_goal"] == pytest.approx(rec["geodesic"].mean())
    np.testing.assert_array_equal(rec["final_geodesic_m"], rec["geodesic_m"])
    assert o["dist_to_goal_m"] == pytest.approx(rec["geodesic_m"].mean())
    # metres count moves only: at most 0.25 m per action, less where the start needs turns
    assert (rec["geodesic_m"] <= 0.25 * rec["geodesic"]).all()
    assert (rec["geodesic_m"] < 0.25 * rec["geodesic"]).any()


def test_final_geodesic_of_expert_steps_then_stop(env, key):
    """The expert for k = 2 actions, then Stop; the policy carries the env state, so d_T is
    checked against the final state's distance. Starts farther than k end k closer
    (d_T = d_0 - k, SoftSPL = k / d_0 * (d_0 + 1) / max(d_0 + 1, k + 1) = k / d_0); nearer
    ones arrive, stop there and succeed (d_T = 0, SoftSPL = SPL = 1)."""
    n, k_moves = 32, 2
    params = env.default_params
    k_reset, _ = jax.random.split(key)
    _, states = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(
        jax.random.split(k_reset, n), params
    )

    def policy(ps, obs, prev, k):
        states, count = ps
        opt = jax.vmap(env.optimal_actions)(states)
        action = jnp.where(count < k_moves, jnp.argmax(opt, axis=1), core.STOP)
        action = action.astype(jnp.int32)
        new, *_ = jax.vmap(env.step_state, in_axes=(0, 0, 0, None))(
            jax.random.split(k, n), states, action, params
        )
        return action, (new, count + 1)

    ps = (states, jnp.zeros(n, jnp.int32))
    rec = rollouts.run_episodes(env, params, policy, key, n, 20, policy_state=ps)
    d0 = rec["geodesic"]
    np.testing.assert_array_equal(d0, np.asarray(states.shortest))
    far = d0 > k_moves
    assert far.any() and (~far).any()
    np.testing.assert_array_equal(rec["final_geodesic"], np.maximum(d0 - k_moves, 0))
    np.testing.assert_array_equal(rec["success"], ~far)
    np.testing.assert_array_equal(rec["steps"], np.where(far, k_moves + 1, d0 + 1))
    want = np.where(far, k_moves / d0, 1.0).mean()
    o = rollouts.summary_tables(rec, env.bank)["overall"]
    assert o["soft_spl"] == pytest.approx(want)
    assert o["dist_to_goal"] == pytest.approx(np.maximum(d0 - k_moves, 0).mean())


def test_final_geodesic_of_a_random_walk_matches_its_outcome(env, key):
    """A Stop ends a walk: inside the success region (d_T = 0) exactly when it succeeds."""
    rec = rollouts.run_episodes(env, env.default_params, rollouts.random_policy, key, 64, 30)
    d_t = rec["final_geodesic"]
    assert (d_t >= 0).all()  # moves are reversible: a reachable start never ends unreachable
    assert (d_t[rec["success"]] == 0).all()
    assert (d_t[rec["finished"] & ~rec["success"] & (rec["steps"] < 30)] > 0).all()
    assert not np.array_equal(d_t, rec["geodesic"])  # the walks moved


def test_env_without_geodesic_distance(env, key):
    """A wrapper without ``geodesic_distance``: no d_T recorded, the tables print "-"."""
    bare = types.SimpleNamespace(reset=env.reset, step=env.step, bank=env.bank)
    rec = rollouts.run_episodes(bare, env.default_params, rollouts.random_policy, key, 8, 5)
    assert "final_geodesic" not in rec and "final_geodesic_m" not in rec
    t = rollouts.summary_tables(rec, env.bank)
    assert "soft_spl" not in t["overall"] and "dist_to_goal_m" not in t["overall"]
    assert "| - | - | - |" in t["markdown"]
    assert not {"final_geodesic", "final_geodesic_m"} & set(
        rollouts.records_to_json(rec, env.bank)[0]
    )
