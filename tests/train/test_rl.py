"""The actor-critic trainer: GAE against NumPy, the A2C/PPO loss on known answers, a two-state
problem whose value is solved by hand, one jitted update per baseline, exact resume, and the
baseline configs end to end on the iTHOR rooms.

Most of the world here is a corridor stand-in with NavEnv's interface (reset_state / step_state /
observe / goal_view, wrapped by the real `AutoReset`), so these tests do not wait on renders.
"""

from __future__ import annotations

from pathlib import Path

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from neonav_jax.config import ConfigError, apply_overrides, load_config, validate
from neonav_jax.env import AutoReset
from neonav_jax.env.api import Wrapper
from neonav_jax.models.baselines import ACOutput, build_baseline
from neonav_jax.options import RL, Optimizer
from neonav_jax.train import actor_critic
from neonav_jax.train.actor_critic import baselines, rl
from neonav_jax.train.actor_critic import rollout as rl_rollout
from neonav_jax.train.checkpoint import Checkpointer

ROOT = Path(__file__).resolve().parents[2]

S = 8  # image side of the fake world
MOVE_AHEAD, MOVE_BACK, STOP = 0, 1, 6


# ----------------------------------------------------------------------------- fake world
@struct.dataclass
class CorridorState:
    scene: jax.Array
    pos: jax.Array
    goal: jax.Array
    time: jax.Array
    ret: jax.Array
    goal_rgb: jax.Array
    start: jax.Array  # the episode's first cell


@struct.dataclass
class CorridorParams:
    max_steps: int = 100
    # An episode starts this many cells before the goal (at cell 0 if farther), as NavEnv's
    # bound of the same name; the curriculum lowers it.
    max_start_distance: int = 1000
    reward_success: float = 10.0
    reward_step: float = -0.01
    reward_collision: float = -0.1


@struct.dataclass
class _Bank:
    room_type: jax.Array


class Corridor:
    """Cells 0..length-1 on a line; MoveAhead +1, MoveBack -1 (blocked at the ends: collision),
    Stop ends the episode (success at the goal cell); the other actions wait. Start 0, goal
    length-1. The image is the cell index * 30 in every pixel (goal view: the goal's)."""

    def __init__(self, length: int = 2, max_steps: int = 100, num_scenes: int = 2):
        self.length = length
        self._params = CorridorParams(max_steps=max_steps)
        self.bank = _Bank(room_type=jnp.arange(num_scenes, dtype=jnp.int32) % 4)
        self.num_scenes = num_scenes

    @property
    def default_params(self):
        return self._params

    def _image(self, cell):
        return jnp.full((S, S, 3), cell * 30, jnp.uint8)

    def reset_state(self, key, params):
        scene = jax.random.randint(key, (), 0, self.num_scenes)
        i32 = lambda v: jnp.asarray(v, jnp.int32)
        start = jnp.maximum(self.length - 1 - params.max_start_distance, 0)
        return CorridorState(
            scene=i32(scene),
            pos=i32(start),
            goal=i32(self.length - 1),
            time=i32(0),
            ret=jnp.float32(0),
            goal_rgb=jnp.zeros((S, S, 3), jnp.uint8),
            start=i32(start),
        )

    def goal_view(self, state, params):
        return self._image(state.goal)

    def observe(self, state, params):
        return {"rgb": self._image(state.pos), "goal_rgb": state.goal_rgb}

    def optimal_actions(self, state):
        return jnp.zeros((7,), bool)

    def geodesic_distance(self, state):
        return jnp.abs(state.goal - state.pos)

    def reset(self, key, params):
        state = self.reset_state(key, params)
        state = state.replace(goal_rgb=self.goal_view(state, params))
        return self.observe(state, params), state

    def step_state(self, key, state, action, params):
        delta = jnp.where(action == MOVE_AHEAD, 1, jnp.where(action == MOVE_BACK, -1, 0))
        target = state.pos + delta
        collided = (target < 0) | (target >= self.length)
        pos = jnp.where(collided, state.pos, target).astype(jnp.int32)
        terminated = action == STOP
        success = terminated & (pos == state.goal)
        time = state.time + 1
        truncated = ~terminated & (time >= params.max_steps)
        reward = (
            params.reward_step
            + params.reward_collision * collided
            + params.reward_success * success
        ).astype(jnp.float32)
        new = state.replace(pos=pos, time=time, ret=state.ret + reward)
        done = terminated | truncated
        info = {
            "success": success,
            "done": done,
            "episode_return": new.ret,
            "episode_length": new.time,
            "optimal_actions": jnp.zeros((7,), bool),
            "geodesic_distance": self.geodesic_distance(new),
        }
        return new, reward, terminated, truncated, info

    def step(self, key, state, action, params):
        state, r, te, tr, info = self.step_state(key, state, action, params)
        return self.observe(state, params), state, r, te, tr, info


def uniform_values(
    gamma: float,
    params: CorridorParams,
    penalty: float = 0.0,
    progress: float = 0.0,
    clip: float | tuple[float, float] = 0.0,
) -> np.ndarray:
    """V of the uniform policy on the two-cell corridor, from its Bellman equations by hand.

    p = 1/7 per action; r = step reward, c = collision penalty, R = success bonus.
      V0 = p(r + G + g V1)         MoveAhead -> cell 1 (G = rl.progress_reward: 1 action closer)
         + p(r + c + g V0)         MoveBack: blocked
         + p (r - P)               Stop: ends (failure; P = rl.failed_stop_penalty)
         + 4p(r + g V0)            MoveLeft/Right, RotateLeft/Right: wait
      V1 = p(r + c + g V1)         MoveAhead: blocked
         + p(r - G + g V0)         MoveBack -> cell 0 (1 action farther)
         + p(r + R)                Stop: success
         + 4p(r + g V1)
    i.e. A [V0, V1] = b with the matrix below; with ``clip`` C (rl.reward_clip) every
    transition's reward above is clipped to [-C, C] first (``clip=(lo, hi)``: to [lo, hi],
    for the tests' one-sided clips).
    """
    p, r, c, big = 1 / 7, params.reward_step, params.reward_collision, params.reward_success
    a = np.array([[1 - 5 * p * gamma, -p * gamma], [-p * gamma, 1 - 5 * p * gamma]])
    g = progress

    lo, hi = clip if isinstance(clip, tuple) else (-clip, clip)

    def k(x):
        return float(np.clip(x, lo, hi)) if clip else x

    b0 = p * (k(r + g) + k(r + c) + k(r - penalty) + 4 * k(r))
    b1 = p * (k(r + c) + k(r - g) + k(r + big) + 4 * k(r))
    return np.linalg.solve(a, np.array([b0, b1]))


class Tabular(nn.Module):
    """A lookup table over corridor cells (read from the image): logits and value per cell.

    With ``learn_policy=False`` the policy is uniform and only the value table trains."""

    num_cells: int = 2
    learn_policy: bool = True

    def initialize_carry(self, batch_size):
        return jnp.zeros((batch_size, 1), jnp.float32)

    @nn.compact
    def __call__(self, carry, inputs, *, train=False):
        cell = inputs.rgb[..., 0, 0, 0].astype(jnp.int32) // 30
        onehot = jax.nn.one_hot(cell, self.num_cells)
        v_table = self.param("v", nn.initializers.zeros, (self.num_cells,))
        value = onehot @ v_table
        if self.learn_policy:
            logits = onehot @ self.param("pi", nn.initializers.zeros, (self.num_cells, 7))
        else:
            logits = jnp.zeros(cell.shape + (7,))
        return carry, ACOutput(logits, value, {})


class TinyConv(nn.Module):
    """A stand-in backbone with the interface's signature and a BatchNorm."""

    num_features = 4

    @nn.compact
    def __call__(self, x, train=False):
        x = nn.Conv(4, (3, 3), (2, 2))(x)
        x = nn.BatchNorm(use_running_average=not train)(x)
        x = nn.relu(x)
        return x.mean((1, 2)), x


def rl_config(**over) -> RL:
    base = dict(
        algorithm="a2c",
        rollout_length=5,
        gamma=0.9,
        gae_lambda=1.0,
        ent_coef=0.01,
        vf_coef=0.5,
        clip_eps=0.2,
        num_epochs=2,
        num_minibatches=2,
        bootstrap_truncated=True,
    )
    return RL(**{**base, **over})


def opt_config(lr=1e-2) -> Optimizer:
    return Optimizer(
        name="adam", learning_rate=lr, momentum=0.9, weight_decay=0.0, grad_clip=0.0, warmup_steps=0
    )


def setup(model, key, *, length=2, max_steps=100, num_envs=8, lr=1e-2, keep_final=True):
    base = Corridor(length=length, max_steps=max_steps)
    env = rl.WithRoomType(AutoReset(base, keep_final_obs=keep_final))
    params = base.default_params
    k_init, k_env = jax.random.split(key)
    obs, _ = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_env, 2), params)
    state = rl.create_train_state(model, opt_config(lr), k_init, obs)
    carry = rl_rollout.init_carry(env, params, model, state, k_env, num_envs)
    return env, params, carry


# ----------------------------------------------------------------------------- GAE
def gae_numpy(reward, value, last_value, terminated, truncated, bootstrap, gamma, lam):
    t_len, b = reward.shape
    adv = np.zeros((t_len, b))
    for j in range(b):
        running = 0.0
        for t in reversed(range(t_len)):
            if terminated[t, j]:
                nxt, running = 0.0, 0.0
            elif truncated[t, j]:
                nxt, running = bootstrap[t, j], 0.0
            else:
                nxt = value[t + 1, j] if t + 1 < t_len else last_value[j]
            delta = reward[t, j] + gamma * nxt - value[t, j]
            running = delta + gamma * lam * running
            adv[t, j] = running
    return adv, adv + value


@pytest.mark.parametrize("lam", [0.0, 0.95, 1.0])
def test_gae_matches_numpy_reference(rng, lam):
    t_len, b, gamma = 7, 5, 0.9
    reward = rng.normal(size=(t_len, b)).astype(np.float32)
    value = rng.normal(size=(t_len, b)).astype(np.float32)
    last = rng.normal(size=(b,)).astype(np.float32)
    term = rng.random((t_len, b)) < 0.2
    trunc = ~term & (rng.random((t_len, b)) < 0.2)
    boot = np.where(trunc, rng.normal(size=(t_len, b)), 0).astype(np.float32)
    adv, ret = actor_critic.compute_gae(
        *map(jnp.asarray, (reward, value, last, term, trunc, boot)), gamma, lam
    )
    adv_np, ret_np = gae_numpy(reward, value, last, term, trunc, boot, gamma, lam)
    np.testing.assert_allclose(adv, adv_np, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ret, ret_np, rtol=1e-5, atol=1e-5)


def test_gae_truncation_bootstraps_but_termination_does_not():
    # One env, two steps, each ending an episode; V = 0 everywhere except the bootstrap.
    z = jnp.zeros((2, 1))
    adv, _ = actor_critic.compute_gae(
        z + 1.0,
        z,
        jnp.zeros(1),
        jnp.array([[True], [False]]),
        jnp.array([[False], [True]]),
        jnp.array([[5.0], [5.0]]),
        0.5,
        1.0,
    )
    np.testing.assert_allclose(adv[:, 0], [1.0, 1.0 + 0.5 * 5.0])


def test_successor_targets_follow_the_td_recursion_per_feature(rng):
    """target_t = phi_t + gamma * next_t, next = 0 at a termination, the bootstrap psi at a
    truncation, psi after the rollout's end: a plain loop over t, per env and feature."""
    t_len, b, d, gamma = 6, 3, 4, 0.8
    phi = rng.normal(size=(t_len, b, d)).astype(np.float32)
    psi = rng.normal(size=(t_len, b, d)).astype(np.float32)
    last = rng.normal(size=(b, d)).astype(np.float32)
    term = rng.random((t_len, b)) < 0.25
    trunc = ~term & (rng.random((t_len, b)) < 0.25)
    boot = np.where(trunc[..., None], rng.normal(size=(t_len, b, d)), 0).astype(np.float32)
    got = actor_critic.successor_targets(
        *map(jnp.asarray, (phi, psi, last, term, trunc, boot)), gamma
    )
    want = np.zeros_like(phi)
    nxt = last
    for t in reversed(range(t_len)):
        nxt = np.where(term[t][:, None], 0.0, np.where(trunc[t][:, None], boot[t], nxt))
        want[t] = phi[t] + gamma * nxt
        nxt = want[t]
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-5, atol=1e-5)


def test_successor_losses_by_hand():
    extras = {
        "psi": jnp.array([[1.0, 2.0]]),
        "phi": jnp.array([[0.5, -1.0]]),
        "w": jnp.array([[2.0, 1.0]]),
    }
    out = actor_critic.successor_losses(extras, jnp.array([1.0]), jnp.array([[0.0, 4.0]]))
    np.testing.assert_allclose(float(out["loss_sf"]), 0.5 * (1.0 + 4.0) / 2)  # mean over d
    np.testing.assert_allclose(float(out["loss_reward"]), 0.5 * (0.0 - 1.0) ** 2)


# ----------------------------------------------------------------------------- loss
def test_a2c_policy_gradient_is_the_score_function_times_advantage():
    logits = jnp.array([[0.3, -0.2, 0.0, 0.1, 0.5, -1.0, 0.2]])
    action, adv = jnp.array([4]), jnp.array([2.0])

    def loss(z):
        return actor_critic.actor_critic_loss(
            z,
            jnp.zeros(1),
            action,
            jnp.zeros(1),
            jnp.zeros(1),
            adv,
            jnp.zeros(1),
            ppo=False,
            clip_eps=0.2,
            vf_coef=0.0,
            ent_coef=0.0,
        )[0]

    grad = jax.grad(loss)(logits)
    expected = -(jax.nn.one_hot(action, 7) - jax.nn.softmax(logits)) * adv[:, None]
    np.testing.assert_allclose(grad, expected, rtol=1e-5, atol=1e-6)


def test_ppo_matches_a2c_at_ratio_one_and_clips_beyond():
    logits = jnp.array([[0.3, -0.2, 0.0, 0.1, 0.5, -1.0, 0.2]])
    action, adv = jnp.array([2]), jnp.array([1.5])
    logp = jax.nn.log_softmax(logits)[0, 2]
    kw = dict(clip_eps=0.2, vf_coef=0.0, ent_coef=0.0)

    def loss(z, old, ppo):
        return actor_critic.actor_critic_loss(
            z, jnp.zeros(1), action, old, jnp.zeros(1), adv, jnp.zeros(1), ppo=ppo, **kw
        )[0]

    g_a2c = jax.grad(loss)(logits, jnp.array([logp]), False)
    g_ppo = jax.grad(loss)(logits, jnp.array([logp]), True)
    np.testing.assert_allclose(g_ppo, g_a2c, rtol=1e-5, atol=1e-6)
    # ratio = e^1 > 1 + eps with a positive advantage: the clipped surrogate has no gradient
    g_clip = jax.grad(loss)(logits, jnp.array([logp - 1.0]), True)
    np.testing.assert_allclose(g_clip, 0.0, atol=1e-7)
    _, m = actor_critic.actor_critic_loss(
        logits,
        jnp.zeros(1),
        action,
        jnp.array([logp - 1.0]),
        jnp.zeros(1),
        adv,
        jnp.zeros(1),
        ppo=True,
        **kw,
    )
    assert float(m["clip_frac"]) == 1.0
    np.testing.assert_allclose(m["loss_policy"], -(1 + 0.2) * 1.5, rtol=1e-6)


def test_value_loss_and_entropy_by_hand():
    logits = jnp.zeros((2, 7))  # uniform: entropy log 7
    _, m = actor_critic.actor_critic_loss(
        logits,
        jnp.array([1.0, 2.0]),
        jnp.array([0, 1]),
        jnp.zeros(2),
        jnp.zeros(2),
        jnp.zeros(2),
        jnp.array([3.0, 2.0]),
        ppo=False,
        clip_eps=0.2,
        vf_coef=0.5,
        ent_coef=0.01,
    )
    np.testing.assert_allclose(m["loss_value"], 0.5 * (4.0 + 0.0) / 2, rtol=1e-6)
    np.testing.assert_allclose(m["entropy"], np.log(7), rtol=1e-6)
    np.testing.assert_allclose(m["loss"], 0.5 * 1.0 - 0.01 * np.log(7), rtol=1e-6)


# ----------------------------------------------------------------------------- two-state value
class TimeoutAsTermination(Wrapper):
    """The mistake PureJaxRL's STYLE note warns of: a time-out reported as a termination."""

    def step(self, key, state, action, params):
        obs, state, r, te, tr, info = self.env.step(key, state, action, params)
        return obs, state, r, te | tr, jnp.zeros_like(tr), info


def _train_uniform_values(
    key,
    timeout_as_termination: bool = False,
    updates: int = 400,
    keep_final: bool = True,
    **rl_over,
):
    model = Tabular(learn_policy=False)
    env, params, carry = setup(model, key, max_steps=3, num_envs=64, lr=0.03, keep_final=keep_final)
    if timeout_as_termination:
        env = TimeoutAsTermination(env)
    cfg = rl_config(rollout_length=6, gamma=0.9, gae_lambda=0.9, **rl_over)
    chunk = jax.jit(rl.make_train_chunk(cfg, env, params, model, updates))
    carry, metrics = chunk(carry, key, jnp.int32(0))
    return np.asarray(carry.train_state.params["v"]), metrics


def test_a2c_learns_the_hand_computed_value_of_a_two_state_problem(key):
    """Episodes are cut after 3 steps; with the cut bootstrapped the critic converges to the
    infinite-horizon V of the uniform policy (time is not in the state). Treating the cut as a
    termination lands far from it, so the check can fail."""
    truth = uniform_values(0.9, CorridorParams())
    tol = 0.08 * np.abs(truth).max()
    v, metrics = _train_uniform_values(key)
    assert np.isfinite(np.asarray(metrics["loss"])).all()
    np.testing.assert_allclose(v, truth, atol=tol)
    wrong, _ = _train_uniform_values(key, timeout_as_termination=True)
    assert np.abs(wrong - truth).max() > 2 * tol, (wrong, truth)
    # bootstrap_truncated=False (no final observation kept) means what it says: a cut is
    # not bootstrapped, so the critic learns what it learns when the cut is a termination
    unbooted, _ = _train_uniform_values(key, keep_final=False)
    np.testing.assert_allclose(unbooted, wrong, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize(
    "knobs, terms",
    [
        ({"failed_stop_penalty": 5.0}, {"penalty": 5.0}),
        ({"progress_reward": 3.0}, {"progress": 3.0}),
        # The clip reaches both bounds: the success bonus 10 -> 5, a failed Stop -8.01 -> -5.
        ({"reward_clip": 5.0, "failed_stop_penalty": 8.0}, {"clip": 5.0, "penalty": 8.0}),
    ],
    ids=["penalty", "progress", "clip"],
)
def test_reward_knobs_move_the_learned_value_to_their_bellman_solution(key, knobs, terms):
    """The learner's reward terms, at the critic's fixed point: rl.failed_stop_penalty P makes
    Stop's reward r - P in cell 0 only (a Stop at the goal is not penalised);
    rl.progress_reward G adds G per action toward the goal and -G per action away, on cut
    steps too (the distance is read where the step landed, before the reset); rl.reward_clip
    C clips each reward to [-C, C] (with P = 8: the success bonus of 10 to 5 and a failed
    Stop's -8.01 to -5). The uniform policy's critic converges to the Bellman solution with
    that reward, not the plain one (nor, for the clip, a clip of one bound only)."""
    truth = uniform_values(0.9, CorridorParams(), **terms)
    tol = 0.08 * np.abs(truth).max()
    others = [uniform_values(0.9, CorridorParams())]  # the check can fail
    if "clip" in terms:  # ...and so can a clip that misses either bound
        c, rest = terms["clip"], {k: v for k, v in terms.items() if k != "clip"}
        for one_sided in ((-c, np.inf), (-np.inf, c)):
            others.append(uniform_values(0.9, CorridorParams(), clip=one_sided, **rest))
    for other in others:
        assert np.abs(truth - other).max() > 2 * tol, (truth, other)
    v, _ = _train_uniform_values(key, **knobs)
    np.testing.assert_allclose(v, truth, atol=tol)


def test_a2c_and_ppo_solve_the_corridor(key):
    for algo in ("a2c", "ppo"):
        model = Tabular(num_cells=4)
        env, params, carry = setup(model, key, length=4, max_steps=20, num_envs=16, lr=0.05)
        cfg = rl_config(algorithm=algo, rollout_length=8, gamma=0.95, gae_lambda=0.95)
        chunk = jax.jit(rl.make_train_chunk(cfg, env, params, model, 150))
        carry, m = chunk(carry, key, jnp.int32(0))
        done, succ = np.asarray(m["episodes_done"]), np.asarray(m["success"])
        early = succ[:20].sum() / max(done[:20].sum(), 1)
        late = succ[-20:].sum() / max(done[-20:].sum(), 1)
        assert late > 0.9 and late > early + 0.3, (algo, early, late)


# ----------------------------------------------------------------------------- baselines
@pytest.mark.parametrize("variant", ["td_a3c", "gla3c", "lstm_nav", "hausr"])
def test_one_jitted_update_per_baseline(key, variant):
    kw = dict(hidden_dim=16) | ({} if variant == "td_a3c" else {"lstm_dim": 8})
    model = build_baseline(variant, backbone=TinyConv(), **kw)
    env, params, carry = setup(model, key, max_steps=3, num_envs=4)
    sf = {"sf_coef": 1.0, "reward_coef": 1.0} if variant == "hausr" else {}
    cfg = rl_config(algorithm="ppo", rollout_length=4, **sf)
    update = jax.jit(rl.make_update(cfg, env, params, model))
    before = carry.train_state.params
    new, metrics = update(carry, key)
    assert int(new.train_state.step) == cfg.num_epochs * cfg.num_minibatches
    names = ("loss", "loss_policy", "loss_value", "entropy") + tuple(
        f"loss_{k}" for k in ("sf", "reward") if sf
    )
    for k in names:
        assert np.isfinite(float(metrics[k])), k
    if sf:  # the reward regression trains phi, which nothing else reaches
        phi_before = before["params"]["phi"] if "params" in before else before["phi"]
        phi_after = new.train_state.params
        phi_after = phi_after["params"]["phi"] if "params" in phi_after else phi_after["phi"]
        assert not np.allclose(phi_before["kernel"], phi_after["kernel"])
    changed = jax.tree_util.tree_map(
        lambda a, b: bool(np.any(np.asarray(a) != np.asarray(b))), before, new.train_state.params
    )
    assert any(jax.tree_util.tree_leaves(changed))
    # recurrent state: one [B, H] per LSTM slot, and zeroed where an episode starts
    assert jax.tree_util.tree_structure(new.rnn) == jax.tree_util.tree_structure(carry.rnn)


def test_chunks_resume_exactly_through_a_checkpoint(key, tmp_path):
    model = build_baseline("lstm_nav", backbone=TinyConv(), hidden_dim=8, lstm_dim=8)
    env, params, carry = setup(model, key, max_steps=4, num_envs=4)
    cfg = rl_config(algorithm="ppo", rollout_length=3)
    chunk = jax.jit(rl.make_train_chunk(cfg, env, params, model, 2))
    base = jax.random.PRNGKey(7)
    straight = carry
    for start in (0, 2, 4):
        straight, _ = chunk(straight, base, jnp.int32(start))
    c, _ = chunk(carry, base, jnp.int32(0))
    ckpt = Checkpointer(tmp_path / "ckpt")
    ckpt.save(2, baselines.checkpoint_items(c))
    ckpt.close()
    template = setup(model, jax.random.PRNGKey(99), max_steps=4, num_envs=4)[2]
    step, items = Checkpointer(tmp_path / "ckpt").restore(baselines.checkpoint_items(template))
    resumed = baselines.carry_from_items(items)
    assert step == 2
    for start in (2, 4):
        resumed, _ = chunk(resumed, base, jnp.int32(start))
    same = jax.tree_util.tree_map(
        lambda a, b: np.array_equal(np.asarray(a), np.asarray(b)),
        straight.train_state.params,
        resumed.train_state.params,
    )
    assert all(jax.tree_util.tree_leaves(same))


def _assert_same_update(m_a, m_b, params_a, params_b, rtol, atol):
    """The same metrics and parameters, up to the order of float reductions (`a` the actual
    values, `b` the desired ones)."""
    for k in m_b:
        np.testing.assert_allclose(m_a[k], m_b[k], rtol=rtol, atol=atol, err_msg=k)
    jax.tree_util.tree_map(
        lambda a, b: np.testing.assert_allclose(a, b, rtol=rtol, atol=atol), params_a, params_b
    )


def test_host_loop_chunk_equals_the_scan_chunk(key):
    """The host loop over one jitted update draws the same keys as the scan of updates: same
    metrics and parameters (up to the order of float reductions in the two programs)."""
    model = build_baseline("lstm_nav", backbone=TinyConv(), hidden_dim=8, lstm_dim=8)
    env, params, carry = setup(model, key, max_steps=4, num_envs=4)
    cfg = rl_config(algorithm="ppo", rollout_length=3)
    # the host loop donates its carry; copied in one program, not one per leaf shape
    copy = jax.jit(lambda c: jax.tree_util.tree_map(jnp.copy, c))(carry)
    scan, m_scan = jax.jit(rl.make_train_chunk(cfg, env, params, model, 3))(
        carry, key, jnp.int32(5)
    )
    host, m_host = rl.make_host_chunk(cfg, env, params, model, 3)(copy, key, jnp.int32(5))
    _assert_same_update(
        m_host, m_scan, host.train_state.params, scan.train_state.params, rtol=1e-4, atol=1e-6
    )
    np.testing.assert_array_equal(host.env_state.pos, scan.env_state.pos)


@pytest.mark.parametrize("algo", ["a2c", "ppo"])
def test_unrolled_gradient_steps_are_the_scanned_update(key, algo):
    """The gradient steps unrolled at the program's top level (CPU's default: fast convolution
    gradients on XLA CPU) give the update of the scan over epochs and minibatches."""
    model = build_baseline("lstm_nav", backbone=TinyConv(), hidden_dim=8, lstm_dim=8)
    env, params, carry = setup(model, key, max_steps=4, num_envs=4)
    cfg = rl_config(algorithm=algo, rollout_length=3)
    out = {
        loop: jax.jit(rl.make_update(cfg, env, params, model, grad_loop=loop))(carry, key)
        for loop in ("unrolled", "scan")
    }
    (a, m_a), (b, m_b) = out["unrolled"], out["scan"]
    steps = 1 if algo == "a2c" else cfg.num_epochs * cfg.num_minibatches
    assert int(a.train_state.step) == int(b.train_state.step) == steps
    assert set(m_a) == set(m_b)
    _assert_same_update(m_a, m_b, a.train_state.params, b.train_state.params, rtol=1e-5, atol=1e-7)
    moved = jax.tree_util.tree_map(
        lambda x, y: bool(jnp.any(x != y)), carry.train_state.params, a.train_state.params
    )
    assert any(jax.tree_util.tree_leaves(moved))


def test_curriculum_bounds_the_starts_of_each_update_then_lets_go(key):
    """Update i's auto-resets start at most the curriculum's bound of step i from the goal
    (i counted in updates, not in PPO's gradient steps), then the env params' own bound."""
    model = Tabular(num_cells=6)
    env, params, carry = setup(model, key, length=6, max_steps=2, num_envs=8)
    cfg = rl_config(algorithm="ppo", rollout_length=4)  # 2 epochs x 2 minibatches an update
    update = jax.jit(rl.make_update(cfg, env, params, model, curriculum=(1, 5, 4)))
    starts = []
    for i in range(6):
        carry, _ = update(carry, jax.random.fold_in(key, i))
        # episodes last <= 2 steps and an update is 4: every env reset during update i
        starts.append(np.asarray(carry.env_state.goal - carry.env_state.start))
    bounds = [1, 2, 3, 4, 5, 5]  # round(1 + 4 i / 4), then min(1000, 5): the corridor's end
    for i, (d, b) in enumerate(zip(starts, bounds, strict=True)):
        np.testing.assert_array_equal(d, b, err_msg=f"update {i}")
    # without a curriculum every start is the env params' own
    _, _, plain = setup(model, key, length=6, max_steps=2, num_envs=8)
    plain, _ = jax.jit(rl.make_update(cfg, env, params, model))(plain, key)
    np.testing.assert_array_equal(np.asarray(plain.env_state.goal - plain.env_state.start), 5)


# ----------------------------------------------------------------------------- end to end
CONFIGS = ROOT / "experiments" / "configs" / "baselines"


@pytest.mark.parametrize("name", ["random_walk", "td_a3c", "gla3c", "lstm_nav", "hausr"])
def test_configs_load_validate_and_shrink(name):
    from experiments.configs.baselines import common

    c = load_config(CONFIGS / f"{name}.py")
    baselines.check(c)
    assert c.trainer == ("none" if name == "random_walk" else "rl")
    if name != "random_walk":
        assert c.model.backbone == "resnet50" and c.model.variant == name
        frames = c.total_steps * c.num_envs * c.rl.rollout_length
        assert frames == pytest.approx(common.BUDGET_FRAMES, rel=0.01)
    tiny = apply_overrides(c, common.tiny(c))
    baselines.check(tiny)
    if name == "random_walk":
        with pytest.raises(ConfigError, match="random_walk"):
            baselines.check(apply_overrides(tiny, ["trainer=rl"]))
    else:
        with pytest.raises(ConfigError, match="rl.algorithm"):
            baselines.check(apply_overrides(c, ["rl.algorithm=a3c"]))
        assert (c.rl.sf_coef > 0) == (name == "hausr")  # successor features: HAUSR only
        if name != "hausr":
            with pytest.raises(ConfigError, match="hausr"):
                baselines.check(apply_overrides(c, ["rl.sf_coef=1.0"]))


def _tiny(name, *extra):
    from experiments.configs.baselines import common

    c = load_config(CONFIGS / f"{name}.py")
    return validate(apply_overrides(c, common.tiny(c) + list(extra)))
