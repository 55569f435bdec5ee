"""The trainer's building blocks in-process: mixed precision, banks with procedural rooms."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from neonav_jax.config import apply_overrides, load_config
from neonav_jax.models import dummy_batch
from neonav_jax.options import decode
from neonav_jax.train import build, imitation

TINY = Path(__file__).resolve().parents[2] / "experiments" / "configs" / "tiny.py"


def test_bfloat16_step_keeps_float32_params_and_finite_loss():
    config = apply_overrides(load_config(TINY), ["precision=bfloat16"])
    model, loss_fn, _, weights = build.build_learner(decode(config))
    assert model.backbone.dtype == jnp.bfloat16
    state = build.create_train_state(model, decode(config), jax.random.PRNGKey(0))
    step = jax.jit(imitation.make_train_step(loss_fn))
    batch = dummy_batch(4, config.env.image_size)
    batch["labels"] = batch["labels"].at[:, 0].set(True)
    new, metrics = step(state, batch, jax.random.PRNGKey(1), weights)
    assert np.isfinite(float(metrics["loss"]))
    leaves = jax.tree_util.tree_leaves(new.params)
    assert all(x.dtype == jnp.float32 for x in leaves)
    changed = any(
        not np.array_equal(a, b)
        for a, b in zip(leaves, jax.tree_util.tree_leaves(state.params), strict=True)
    )
    assert changed


def test_training_bank_adds_procedural_rooms_and_test_bank_does_not():
    config = apply_overrides(load_config(TINY), ["data.procedural_per_type=2"])
    train = build.build_bank(decode(config).data, config.data.train_split)
    test = build.build_bank(decode(config).data, config.data.test_split)
    n_types = len(config.data.room_types)
    assert train.num_scenes == config.data.max_scenes_per_type * n_types + 2 * n_types
    assert test.num_scenes == config.data.max_scenes_per_type * n_types
    # Every procedural room has a free cell and a valid goal pose.
    proc = slice(train.num_scenes - 2 * n_types, None)
    assert np.asarray(train.free[proc]).any(axis=(1, 2)).all()
    assert np.asarray(train.goal_valid[proc]).any(axis=(1, 2)).all()


def _tiny_world_and_learner(overrides=()):
    config = apply_overrides(load_config(TINY), list(overrides))
    env, _, params = build.build_world(decode(config))
    model, loss_fn, act_fn, weights = build.build_learner(decode(config))
    state = build.create_train_state(model, decode(config), jax.random.PRNGKey(0))
    return config, env, params, loss_fn, act_fn, weights, state


#: A copy of a tree of arrays in one program (eager `jnp.copy` compiles one per leaf shape).
copy_tree = jax.jit(lambda tree: jax.tree_util.tree_map(jnp.copy, tree))


def test_host_loop_chunk_matches_the_scan_chunk():
    config, env, params, loss_fn, act_fn, weights, state = _tiny_world_and_learner(
        ["dagger_prob=0.5", "prev_action_dropout=0.5", "steps_per_chunk=2"]
    )
    out = {}
    for loop in ("host", "scan"):
        config.chunk_loop = loop
        fresh = copy_tree(state)  # the chunk donates its carry
        carry = imitation.init_carry(env, params, fresh, jax.random.PRNGKey(1), config.num_envs)
        chunk = imitation.make_chunk(decode(config), env, params, loss_fn, act_fn)
        carry, metrics = chunk(carry, jax.random.PRNGKey(2), jnp.asarray(0, jnp.int32), weights)
        out[loop] = jax.device_get((carry, metrics))
    (c_host, m_host), (c_scan, m_scan) = out["host"], out["scan"]
    assert m_host["loss"].shape == (config.steps_per_chunk,)
    # The world follows the same actions: identical states and observations.
    for a, b in zip(
        jax.tree_util.tree_leaves((c_host.env_state, c_host.obs)),
        jax.tree_util.tree_leaves((c_scan.env_state, c_scan.obs)),
        strict=True,
    ):
        np.testing.assert_array_equal(a, b)
    # The updates agree up to float reassociation (the two programs fuse differently).
    np.testing.assert_allclose(m_host["loss"], m_scan["loss"], rtol=1e-4, atol=1e-5)
    for a, b in zip(
        jax.tree_util.tree_leaves(c_host.train_state.params),
        jax.tree_util.tree_leaves(c_scan.train_state.params),
        strict=True,
    ):
        np.testing.assert_allclose(a, b, rtol=1e-3, atol=1e-4)


def test_one_step_renders_one_image_and_masks_the_last_transition():
    """The step's next-observation target is the state the env is in after the step; at an
    episode's end that is the new episode's start, so `next_valid` is False there."""
    config, env, params, _, act_fn, weights, state = _tiny_world_and_learner(
        ["env_params.max_steps=2"]
    )
    seen = []

    def recording_loss(p, batch_stats, batch, key, w):
        seen.append(batch)
        return jnp.float32(0.0) * sum(jnp.sum(x) for x in jax.tree_util.tree_leaves(p)), (
            {},
            batch_stats,
        )

    step = imitation.make_one_step(env, params, recording_loss, act_fn, prev_action_dropout=0.0)
    carry = imitation.init_carry(env, params, state, jax.random.PRNGKey(1), config.num_envs)
    key = jax.random.PRNGKey(3)

    @jax.jit  # one compiled step (eagerly, every op compiles on its own: a minute)
    def recorded_step(carry, i):
        seen.clear()
        carry, _ = step(carry, i, key, weights)
        return carry, seen[0]  # the batch the loss saw, as this program's output

    batches, carries = [], [carry]
    for i in range(3):
        carry, batch = recorded_step(carry, jnp.asarray(i, jnp.int32))
        batches.append(batch)
        carries.append(carry)
    # Episodes last at most 2 steps: step index 1 ends every episode not ended at step 0.
    valid = np.stack([np.asarray(b["next_valid"]) for b in batches])
    assert not valid[1].any()
    env_step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    for b, before, after in zip(batches, carries[:-1], carries[1:], strict=True):
        v = np.asarray(b["next_valid"])
        np.testing.assert_array_equal(np.asarray(b["next_obs"]), np.asarray(after.obs["rgb"]))
        # Where the episode goes on, the target is the view after the action, rendered anew.
        keys = jax.random.split(key, config.num_envs)
        stepped = env_step(keys, before.env_state, b["action"], params)[0]["rgb"]
        np.testing.assert_array_equal(np.asarray(stepped)[v], np.asarray(b["next_obs"])[v])
        np.testing.assert_array_equal(np.asarray(after.prev_action)[~v], -1)
    assert valid.any()


def test_curriculum_bounds_the_start_distance_then_lets_go():
    """The reset bound ramps linearly from `start` to `final` over `steps`, then the env
    params' own bound returns; resets under it start no farther than the bound."""
    config = apply_overrides(load_config(TINY), [])
    env, _, params = build.build_world(decode(config))
    cur = (2, 10, 100)
    bounds = [
        int(build.curriculum_params(params, cur, jnp.int32(s)).max_start_distance)
        for s in (0, 50, 99, 100, 5000)
    ]
    assert bounds == [2, 6, 10, params.max_start_distance, params.max_start_distance]
    assert build.curriculum_params(params, None, jnp.int32(0)) is params
    reset = jax.jit(jax.vmap(env.reset_state, in_axes=(0, None)))
    keys = jax.random.split(jax.random.PRNGKey(3), 256)
    early = reset(keys, build.curriculum_params(params, cur, jnp.int32(0)))
    late = reset(keys, build.curriculum_params(params, cur, jnp.int32(100)))
    assert int(early.shortest.max()) <= 2 and int(early.shortest.min()) >= 1
    assert int(late.shortest.max()) > 2  # the bound really constrained the early resets


def test_dagger_schedule_sets_the_share_of_envs_the_learner_drives():
    """Held at `dagger_prob`, then linear to `end`: at 0 and 1 the learner drives no env and
    every env exactly, and the drawn actions are the learner's argmax where it drives."""
    sched = (2, 4, 1.0)
    shares = [float(imitation.dagger_at(jnp.int32(s), 0.0, sched)) for s in range(8)]
    np.testing.assert_allclose(shares, [0, 0, 0, 0.25, 0.5, 0.75, 1, 1])
    assert float(imitation.dagger_at(jnp.int32(7), 0.3)) == np.float32(0.3)  # constant
    config = apply_overrides(
        load_config(TINY), ["dagger_schedule.hold=2", "dagger_schedule.steps=4"]
    )
    assert imitation.dagger_schedule_of(decode(config)) == (2, 4, 0.5)
    config, env, params, _, _, weights, state = _tiny_world_and_learner()
    greedy = 3  # a learner that always turns: its actions are told apart from the expert's

    def act_fn(p, batch_stats, obs, prev_action):
        return jax.nn.one_hot(jnp.full(prev_action.shape, greedy), 7)

    def zero_loss(p, batch_stats, batch, key, w):
        return jnp.float32(0.0) * sum(jnp.sum(x) for x in jax.tree_util.tree_leaves(p)), (
            {"action": batch["action"]},
            batch_stats,
        )

    step = jax.jit(
        imitation.make_one_step(
            env, params, zero_loss, act_fn, dagger_prob=0.0, dagger_schedule=sched
        )
    )
    carry = imitation.init_carry(env, params, state, jax.random.PRNGKey(1), config.num_envs)
    follow = []
    for s in range(8):
        carry, m = step(carry, jnp.int32(s), jax.random.PRNGKey(4), weights)
        follow.append(float(m["dagger_follow"]))
        if s >= 6:  # every env follows the learner
            np.testing.assert_array_equal(np.asarray(m["action"]), greedy)
    assert follow[:3] == [0.0, 0.0, 0.0] and follow[6:] == [1.0, 1.0]
    assert 0.0 < float(np.mean(follow[3:6])) < 1.0
