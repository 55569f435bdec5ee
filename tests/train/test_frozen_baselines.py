"""The actor-critic baselines on the frozen-feature path: a network without a backbone on
looked-up features computes what the same network computes on the images, the encoder never
trains, and a frozen baseline run trains, evaluates and resumes bit for bit."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
import pytest

from neonav_jax import trainers
from neonav_jax.config import ConfigError, apply_overrides, load_config, validate
from neonav_jax.env import AutoReset
from neonav_jax.models.backbones import get_backbone
from neonav_jax.models.baselines import ACInputs, build_baseline
from neonav_jax.models.neonav import IMAGENET_MEAN, IMAGENET_STD, normalize_images
from neonav_jax.options import decode
from neonav_jax.tables import encoder
from neonav_jax.tables.features import FeatureTableEnv
from neonav_jax.train import loop
from neonav_jax.train.actor_critic import baselines, rl

pytestmark = pytest.mark.xdist_group("frozen_baselines")

ROOT = Path(__file__).resolve().parents[2]
BACKBONE = dict(width=8, stage_sizes=(1, 1, 1, 1), stem_width=8)


def frozen_config(name: str = "lstm_nav", *extra: str):
    """`baselines/frozen_<name>.py` at `common.TINY` with a random encoder (seconds to make)."""
    from experiments.configs.baselines import common

    c = load_config(ROOT / "experiments" / "configs" / "baselines" / f"frozen_{name}.py")
    over = [*common.tiny(c), "features.encoder=random", "checkpoint_every=2", *extra]
    return validate(apply_overrides(c, over))


@pytest.mark.parametrize("variant", ["td_a3c", "gla3c", "lstm_nav", "hausr"])
def test_the_network_on_features_equals_it_on_images(variant):
    kw = dict(hidden_dim=16, **({} if variant == "td_a3c" else {"lstm_dim": 8}))
    kw.update(sf_dim=8) if variant == "hausr" else None
    pix = build_baseline(variant, backbone="resnet50", backbone_kwargs=BACKBONE, **kw)
    t, b, s = 3, 2, 32
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(0), 3)
    rgb = jax.random.randint(k1, (t, b, s, s, 3), 0, 256).astype(jnp.uint8)
    goal = jax.random.randint(k2, (t, b, s, s, 3), 0, 256).astype(jnp.uint8)
    prev = jnp.asarray([[-1, -1], [2, 0], [1, 3]], jnp.int32)
    reset = jnp.asarray([[True, True], [False, False], [False, True]])
    head = jnp.asarray([[0, 1]] * t, jnp.int32)
    inputs = ACInputs(rgb, goal, prev, reset, head)
    # jitted: one program each, not hundreds of eager ones
    variables = jax.jit(pix.init)(k3, pix.initialize_carry(b), inputs)
    _, want = jax.jit(pix.apply)(variables, pix.initialize_carry(b), inputs)

    backbone = get_backbone("resnet50", **BACKBONE)
    bvars = {"params": variables["params"]["backbone"]}
    if "batch_stats" in variables:
        bvars["batch_stats"] = variables["batch_stats"]["backbone"]

    def encode(images):  # [T, B, S, S, 3] -> [T, B, D], as the feature table stores them
        x = normalize_images(images.reshape(t * b, s, s, 3), IMAGENET_MEAN, IMAGENET_STD)
        return backbone.apply(bvars, x, train=False)[0].reshape(t, b, -1)

    feat = build_baseline(variant, backbone=None, feature_dim=backbone.num_features, **kw)
    heads = {"params": {k: v for k, v in variables["params"].items() if k != "backbone"}}
    encode = jax.jit(encode)
    _, got = jax.jit(feat.apply)(
        heads, feat.initialize_carry(b), inputs._replace(rgb=encode(rgb), goal=encode(goal))
    )
    np.testing.assert_allclose(
        np.asarray(got.logits), np.asarray(want.logits), rtol=1e-4, atol=1e-5
    )
    np.testing.assert_allclose(np.asarray(got.value), np.asarray(want.value), rtol=1e-4, atol=1e-5)
    with pytest.raises(ValueError, match="takes features"):  # images into a feature network
        feat.apply(heads, feat.initialize_carry(b), inputs)


def test_td_a3c_without_a_backbone_needs_the_feature_width():
    net = build_baseline("td_a3c", backbone=None, hidden_dim=8)
    with pytest.raises(ValueError, match="feature_dim"):
        net.initialize_carry(2)


def test_a_baseline_cannot_take_the_imitation_encoder():
    with pytest.raises(ConfigError, match="features.encoder='imitation'"):
        baselines.check(frozen_config("td_a3c", "features.encoder=imitation"))


class Recorded(NamedTuple):
    """What `loop.run` was given: the initial train state's parameters (host copies, before
    any chunk could donate them) and each chunk's start step, in order."""

    start_params: dict
    chunk_steps: list


def recording(monkeypatch) -> list[Recorded]:
    """`loop.run` wrapped to note, per run, its initial parameters and chunk start steps."""
    runs, run = [], loop.run

    def wrapped(algo, *args, **kwargs):
        rec = Recorded(jax.device_get(algo.carry.train_state.params), [])
        runs.append(rec)
        chunk = algo.chunk
        steps = lambda c, start: rec.chunk_steps.append(int(start)) or chunk(c, start)
        return run(algo._replace(chunk=steps), *args, **kwargs)

    monkeypatch.setattr(loop, "run", wrapped)
    return runs


@pytest.fixture(scope="module")
def frozen_run(tmp_path_factory):
    """TD-A3C (the frame-history carry) on features, 4 updates; ``(config, workdir, result,
    recorded)``, `recorded` the run's initial parameters and chunk start steps."""
    c = frozen_config("td_a3c")
    a = tmp_path_factory.mktemp("frozen_rl") / "a"
    with pytest.MonkeyPatch.context() as mp:
        runs = recording(mp)
        result = baselines.train_and_evaluate_rl(c, a)
    (recorded,) = runs
    return c, a, result, recorded


def _leaves_where(test, a, b) -> list[str]:
    """The paths of the leaves of trees `a` and `b` (one structure) where ``test(a, b)``."""
    hits = jax.tree_util.tree_map(lambda x, y: bool(test(np.asarray(x), np.asarray(y))), a, b)
    return [jax.tree_util.keystr(k) for k, v in jax.tree_util.tree_leaves_with_path(hits) if v]


def _train_state(ckpt_dir: Path):
    step = max(int(p.name) for p in ckpt_dir.iterdir() if p.name.isdigit())
    return ocp.StandardCheckpointer().restore(ckpt_dir / str(step) / "train_state")


def test_a_frozen_baseline_trains_its_heads_only_and_evaluates(frozen_run):
    c, a, result, recorded = frozen_run
    assert result["frames"] == c.total_steps * c.num_envs * c.rl.rollout_length
    assert {"learner", "random_walk"} <= set(result) and "learner" in result["train"]
    assert recorded.chunk_steps == list(range(0, c.total_steps, c.steps_per_chunk))
    state = _train_state(a / "checkpoints")
    assert "backbone" not in state["params"]  # no encoder parameter is trained at all
    # Every head layer moved from the run's initial parameters...
    unmoved = _leaves_where(np.array_equal, recorded.start_params, state["params"])
    assert jax.tree_util.tree_leaves(state["params"]) and not unmoved, f"not trained: {unmoved}"
    # ...while the encoder is still the recipe's: the random backbone drawn from its seed.
    module = encoder.backbone_of(decode(c))
    key = jax.random.fold_in(jax.random.PRNGKey(encoder.encoder_seed(decode(c))), 0xE0C)
    drawn = encoder._init(module, key, c.env.image_size)
    kept = encoder.load_encoder(a / encoder.ENCODER_FILE, module, c.env.image_size)[0]
    moved = _leaves_where(lambda x, y: not np.array_equal(x, y), drawn, kept.variables)
    assert jax.tree_util.tree_leaves(drawn) and not moved, f"encoder moved: {moved}"
    enc_before = (a / encoder.ENCODER_FILE).read_bytes()
    # the trained state restores and acts on the held-out rooms' features
    out = trainers.evaluate_workdir(a, episodes=4, max_steps=10)
    assert (out / "tables.json").exists()
    assert (a / encoder.ENCODER_FILE).read_bytes() == enc_before


def test_the_feature_env_auto_resets_without_rendering_a_goal(frozen_run):
    c, a, *_ = frozen_run
    train_env, _, params = baselines.feature_world(decode(c), a)
    assert isinstance(train_env, FeatureTableEnv)
    env = rl.WithRoomType(AutoReset(train_env, keep_final_obs=True))
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    obs, state = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    goal_of = jax.jit(jax.vmap(train_env.table.goal_lookup))
    for i in range(12):  # long enough that some episodes end (Stop ends one at once)
        act = jnp.full((4,), i % 7, jnp.int32)
        obs, state, *_, info = step(keys, state, act, params)
        want = goal_of(state.scene, state.target, state.goal)
        np.testing.assert_array_equal(np.asarray(obs["goal_feat"]), np.asarray(want))
        assert set(info["final_obs"]) == {"feat", "goal_feat", "room_type"}
    assert not np.asarray(state.goal_rgb).any()  # never rendered


def test_a_resumed_frozen_baseline_equals_the_uninterrupted_one(frozen_run, tmp_path, monkeypatch):
    """TD-A3C's frame-history carry through a checkpoint (the golden LSTM-Nav run of
    tests/train/test_driver.py resumes the LSTM carry on this path)."""
    c, a, _, straight = frozen_run
    b = tmp_path / "b"
    shutil.copytree(a, b, ignore=shutil.ignore_patterns("eval", "*.png"))
    steps = sorted(int(p.name) for p in (b / "checkpoints").iterdir() if p.name.isdigit())
    shutil.rmtree(b / "checkpoints" / str(steps[-1]))  # as if killed after the one before
    runs = recording(monkeypatch)
    baselines.train_and_evaluate_rl(c, b)  # the encoder file and the tables reload
    # It went on from the checkpoint left, not from step 0 (which ends the same way).
    assert 0 < steps[-2] < c.total_steps
    assert runs[0].chunk_steps == [s for s in straight.chunk_steps if s >= steps[-2]]
    assert (a / "metrics.jsonl").read_text() == (b / "metrics.jsonl").read_text()
    same = jax.tree_util.tree_map(
        np.array_equal, _train_state(a / "checkpoints"), _train_state(b / "checkpoints")
    )
    assert all(jax.tree_util.tree_leaves(same))


def test_the_shaped_td_a3c_config_is_the_frozen_one_with_shaping_and_more_frames():
    """`frozen_td_a3c_shaped.py` changes the reward shaping and the frames, and with them the
    schedules that `common.frozen` derives from the frames; nothing else."""
    from experiments.configs.baselines import frozen_td_a3c_shaped as shaped

    base = load_config(ROOT / "experiments" / "configs" / "baselines" / "frozen_td_a3c.py")
    c = load_config(ROOT / "experiments" / "configs" / "baselines" / "frozen_td_a3c_shaped.py")
    baselines.check(c)
    assert c.rl.progress_reward == 0.1 and base.rl.progress_reward == 0.0
    assert c.total_steps * c.num_envs * c.rl.rollout_length == shaped.SHAPED_FRAMES
    assert c.curriculum.steps == c.total_steps // 2 and c.eval_every == c.total_steps // 4
    derived = {"total_steps", "eval_every", "checkpoint_every", "curriculum", "rl"}
    a, b = c.to_dict(), base.to_dict()
    assert {k for k in a if a[k] != b[k]} <= derived
    assert {k for k in a["rl"] if a["rl"][k] != b["rl"][k]} == {"progress_reward"}
    assert {k for k in a["curriculum"] if a["curriculum"][k] != b["curriculum"][k]} == {"steps"}
