"""Image-goal navigation: the goal is the displayed goal pose (EnvConfig.goal_mode="pose").

On real iTHOR rooms, the expert's labels along an expert stream must be those of an
independent expert (scipy BFS, tests/env/conftest.py) that heads for the displayed pose alone,
and Stop must succeed only near that pose; the object-goal reading ("object") fails the first
check on the same states, which shows the check can fail.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from neonav_jax.env import EnvConfig, NavEnv, core

# One worker runs this module (`make test`: --dist loadgroup): its module fixtures and their
# compiled programs are built once, not once per xdist worker.
pytestmark = pytest.mark.xdist_group("goal_pose")

ROOMS = (0, 20, 40, 60)  # the first training room of each room type
N_EPISODES = 256
N_STEPS = 12


@pytest.fixture(scope="module")
def bank():
    from neonav_jax.scenes.compile import compile_bank
    from neonav_jax.scenes.ithor import load_ithor

    rooms = load_ithor("train")
    return compile_bank([rooms[i] for i in ROOMS])


@pytest.fixture(scope="module")
def envs(bank):
    return {m: NavEnv(bank, EnvConfig(image_size=4, goal_mode=m)) for m in ("pose", "object")}


class PoseExpert:
    """The independent expert towards one goal pose: scipy BFS fields, cached per pose."""

    def __init__(self, bank, cfg, reference):
        self.free = np.asarray(bank.free)
        self.poses = np.asarray(bank.goal_pose)
        self.bank_headings = bank.n_headings
        self.cfg = cfg
        self.ref = reference
        self.cache = {}

    def field(self, s, t, g):
        if (s, t, g) not in self.cache:
            self.cache[s, t, g] = self.ref.distances(
                self.free[s],
                [tuple(self.poses[s, t, g])],
                self.cfg.n_headings,
                self.cfg.success_distance,
                self.cfg.heading_tolerance_deg,
                self.bank_headings,
            )
        return self.cache[s, t, g]

    def optimal(self, s, t, g, h, r, c):
        return self.ref.optimal(self.free[s], self.field(s, t, g), self.cfg.n_headings, h, r, c)


def expert_stream(env, key):
    """N_EPISODES resets, then N_STEPS random optimal actions each (an episode stops at its
    Stop). Returns the states before each step with their live mask, flattened, and per step
    the action, success and the state after."""
    params = env.default_params
    k_reset, k_run = jax.random.split(key)
    start = jax.jit(jax.vmap(env.reset_state, in_axes=(0, None)))(
        jax.random.split(k_reset, N_EPISODES), params
    )
    step = jax.vmap(env.step_state, in_axes=(0, 0, 0, None))

    def body(carry, k):
        st, done = carry
        k_act, k_step = jax.random.split(k)
        opt = jax.vmap(env.optimal_actions)(st)
        act = jax.random.categorical(k_act, jnp.where(opt, 0.0, -jnp.inf)).astype(jnp.int32)
        new, _, term, trunc, info = step(jax.random.split(k_step, N_EPISODES), st, act, params)
        keep = jax.tree_util.tree_map(
            lambda a, b: jnp.where(done.reshape(done.shape + (1,) * (a.ndim - 1)), a, b), st, new
        )
        out = (st, ~done, act, info["success"], new)
        return (keep, done | term | trunc), out

    init = (start, jnp.zeros(N_EPISODES, bool))
    _, (states, live, act, success, after) = jax.jit(lambda c, ks: jax.lax.scan(body, c, ks))(
        init, jax.random.split(k_run, N_STEPS)
    )
    flat = (
        lambda tree: jax.tree_util.tree_map(  # noqa: E731
            lambda a: np.asarray(a).reshape(-1, *a.shape[2:]), tree
        )
    )
    return flat(states), flat(live), flat(act), flat(success), flat(after)


def test_expert_heads_for_the_displayed_pose(envs, bank, key, reference):
    states, live, act, success, after = expert_stream(envs["pose"], key)
    idx = np.flatnonzero(live)
    assert idx.size > N_EPISODES * N_STEPS // 2
    ref = PoseExpert(bank, envs["pose"].config, reference)
    labels = {m: np.asarray(jax.jit(jax.vmap(e.optimal_actions))(states)) for m, e in envs.items()}
    want = np.stack(
        [
            ref.optimal(
                int(states.scene[i]),
                int(states.target[i]),
                int(states.goal[i]),
                int(states.heading[i]),
                int(states.pos[i, 0]),
                int(states.pos[i, 1]),
            )
            for i in idx
        ]
    )
    assert want.any(axis=1).all()  # every state of the stream reaches the displayed pose
    share = {m: (lab[idx] == want).all(axis=1).mean() for m, lab in labels.items()}
    print(f"optimal actions of the displayed-pose expert, {idx.size} states: {share}")
    assert share["pose"] == 1.0
    assert share["object"] < 1.0  # the any-pose expert often heads for another pose
    # the episode's geodesic distance is the displayed pose's, and each Stop the expert takes
    # succeeds, ending inside that pose's region
    dist = np.asarray(jax.jit(jax.vmap(envs["pose"].geodesic_distance))(states))[idx]
    np.testing.assert_array_equal(
        dist,
        [
            ref.field(states.scene[i], states.target[i], states.goal[i])[
                states.heading[i], states.pos[i, 0], states.pos[i, 1]
            ]
            for i in idx
        ],
    )
    stops = idx[act[idx] == core.STOP]
    assert stops.size > 0 and success[stops].all()
    assert success[idx].sum() == stops.size
    for i in stops:
        field = ref.field(after.scene[i], after.target[i], after.goal[i])
        assert field[after.heading[i], after.pos[i, 0], after.pos[i, 1]] == 0
    # the episode's shortest distance is the displayed pose's too
    first = np.arange(N_EPISODES)
    np.testing.assert_array_equal(
        states.shortest[first],
        [
            ref.field(states.scene[i], states.target[i], states.goal[i])[
                states.heading[i], states.pos[i, 0], states.pos[i, 1]
            ]
            for i in first
        ],
    )


def test_stop_succeeds_only_near_the_displayed_pose(envs, bank, reference):
    ref = PoseExpert(bank, envs["pose"].config, reference)
    valid = np.asarray(bank.goal_valid)
    # per (scene, target, g, other) a state in the region of pose `other` but not of pose g
    cases = []
    for s, t in zip(*np.nonzero(valid.sum(-1) >= 2), strict=True):
        for g in np.flatnonzero(valid[s, t]):
            for other in np.flatnonzero(valid[s, t]):
                inside = (ref.field(s, t, other) == 0) & (ref.field(s, t, g) > 0)
                if other != g and inside.any():
                    h, r, c = np.argwhere(inside)[0]
                    cases.append((s, t, g, other, h, r, c))
    assert len(cases) >= 10
    s, t, g, other, h, r, c = (jnp.asarray(v, jnp.int32) for v in np.array(cases).T)

    def stop(env, goal):
        params = env.default_params
        base = env.reset_state(jax.random.key(0), params)

        def one(s, t, goal, h, r, c):
            st = base.replace(
                scene=s, target=t, goal=goal, heading=h, pos=jnp.stack([r, c]).astype(jnp.int32)
            )
            _, reward, term, _, info = env.step_state(jax.random.key(1), st, core.STOP, params)
            return reward, term, info["success"]

        return jax.jit(jax.vmap(one))(s, t, goal, h, r, c)

    reward, term, success = map(np.asarray, stop(envs["pose"], g))
    assert term.all() and not success.any()  # near another pose of the target: a failure
    np.testing.assert_allclose(reward, envs["pose"].default_params.reward_step)
    _, _, success = stop(envs["pose"], other)  # the same states succeed for that pose's episode
    assert np.asarray(success).all()
    _, _, success = stop(envs["object"], g)  # and in the object-goal reading
    assert np.asarray(success).all()
