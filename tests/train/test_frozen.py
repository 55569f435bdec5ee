"""The frozen-feature path: feature tables equal the encoder on fresh renders, the encoder
stays frozen, the budget and bad files are refused clearly, a run resumes bit for bit, and
the pieces' maths (the dense targets, the two-level start draw, feature dropout)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from neonav_jax.config import ConfigError, apply_overrides, load_config, validate
from neonav_jax.env import EnvParams
from neonav_jax.env.api import uniform_cell
from neonav_jax.options import decode
from neonav_jax.tables import encoder
from neonav_jax.tables.features import FeatureTableEnv, FeatureTableTooLarge, build_feature_table
from neonav_jax.train import build, imitation, loop
from neonav_jax.train.imitation import trainer

# One worker runs this module (`make test`: --dist loadgroup): its fixtures compile once.
pytestmark = pytest.mark.xdist_group("frozen")

ROOT = Path(__file__).resolve().parents[2]


def tiny_frozen(*extra: str):
    """tiny_frozen.py (20 steps in chunks of 5, checkpoints every 10), no final evaluation."""
    cfg = load_config(ROOT / "experiments" / "configs" / "tiny_frozen.py")
    return validate(apply_overrides(cfg, ["eval.at_end=False", *extra]))


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    cfg = tiny_frozen()
    wd = tmp_path_factory.mktemp("enc")
    enc = encoder.make_encoder(decode(cfg), wd)
    train_env, test_env, params = trainer.feature_world(decode(cfg), wd)
    return cfg, enc, train_env, test_env, params


def test_lookups_equal_the_encoder_on_fresh_renders(world):
    cfg, enc, train_env, test_env, params = world
    assert isinstance(train_env, FeatureTableEnv)
    for env in (train_env, test_env):
        nav = env.env
        keys = jax.random.split(jax.random.PRNGKey(3), 64)

        @jax.jit  # one program, not hundreds of eager ones
        def looked_up_and_rendered(keys, env=env, nav=nav):
            states = jax.vmap(nav.reset_state, in_axes=(0, None))(keys, params)
            rgb = jax.vmap(lambda s: nav.render_pose(s.scene, s.pos, s.heading, params)[0])
            return (
                jax.vmap(env.observe)(states),
                rgb(states),
                jax.vmap(lambda s: nav.goal_view(s, params))(states),
            )

        obs, rgb, goal = looked_up_and_rendered(keys)
        fresh, fresh_goal = enc.encode(rgb), enc.encode(goal)
        assert float(jnp.std(fresh)) > 1e-3  # real features, not zeros
        # float16 storage: within its rounding (relative 2^-11 of each value, plus tiny ones)
        tol = dict(rtol=2**-10, atol=1e-4)
        np.testing.assert_allclose(np.asarray(obs["feat"]), np.asarray(fresh), **tol)
        np.testing.assert_allclose(np.asarray(obs["goal_feat"]), np.asarray(fresh_goal), **tol)


def test_float32_table_matches_the_encoder_and_the_budget_is_enforced(world):
    cfg, enc, train_env, _, params = world
    env = train_env.env
    t32 = build_feature_table(
        env, params, enc.encode, enc.digest("float32"), dim=enc.dim, dtype="float32", cache=False
    )
    s = jnp.asarray([0, 1], jnp.int32)
    cells = np.argwhere(np.asarray(env.bank.free)[:2])
    first = [cells[cells[:, 0] == i][0] for i in range(2)]
    pos = jnp.asarray([c[1:] for c in first], jnp.int32)
    h = jnp.asarray([0, 3], jnp.int32)
    got = jax.jit(jax.vmap(t32.lookup))(s, pos, h)
    rgb = jax.jit(jax.vmap(lambda a, b, c: env.render_pose(a, b, c, params)[0]))(s, pos, h)
    np.testing.assert_allclose(np.asarray(got), np.asarray(enc.encode(rgb)), rtol=1e-5, atol=1e-6)
    with pytest.raises(FeatureTableTooLarge, match=r"would need .* MiB.*features.max_mb"):
        build_feature_table(
            env, params, enc.encode, "x", dim=enc.dim, max_bytes=t32.nbytes // 4, cache=False
        )
    small = tiny_frozen("features.max_mb=0.01")
    with pytest.raises(ConfigError, match=r"config.features: the feature table would need"):
        build.build_feature_env(decode(small), "train", enc, params)


def test_a_training_step_moves_the_heads_and_never_the_encoder(world):
    cfg, enc, train_env, _, params = world
    model, loss_fn, act_fn, weights = build.build_learner(decode(cfg))
    state = build.create_train_state(model, decode(cfg), jax.random.PRNGKey(0))
    assert "backbone" not in state.params  # no encoder parameter is trained at all
    before_heads = jax.tree_util.tree_map(np.array, state.params)
    carry = imitation.init_carry(train_env, params, state, jax.random.PRNGKey(1), cfg.num_envs)
    step = jax.jit(imitation.make_one_step(train_env, params, loss_fn, act_fn, dagger_prob=0.5))
    for i in range(3):  # past step 0, where every previous action is "none" (zero input)
        carry, m = step(carry, jnp.int32(i), jax.random.PRNGKey(2), weights)
        assert np.isfinite(float(m["loss"]))
    moved = jax.tree_util.tree_map(
        lambda a, b: bool(np.any(a != np.asarray(b))), before_heads, carry.train_state.params
    )
    assert all(jax.tree_util.tree_leaves(moved))  # every head layer got an update
    # The encoder is still the recipe's, drawn afresh from its seed (a random backbone), not
    # only itself; the table the steps read holds that encoder's features of the views,
    # encoded here directly (the first free cell of two rooms, two headings).
    key = jax.random.fold_in(jax.random.PRNGKey(encoder.encoder_seed(decode(cfg))), 0xE0C)
    drawn = encoder._init(enc.module, key, cfg.env.image_size)
    differ = jax.tree_util.tree_map(lambda x, y: not np.array_equal(x, y), drawn, enc.variables)
    moved = [jax.tree_util.keystr(k) for k, v in jax.tree_util.tree_leaves_with_path(differ) if v]
    assert jax.tree_util.tree_leaves(drawn) and not moved, f"encoder moved: {moved}"
    env = train_env.env
    cells = np.argwhere(np.asarray(env.bank.free)[:2])
    first = [cells[cells[:, 0] == i][0] for i in range(2)]
    s, h = jnp.asarray([0, 1], jnp.int32), jnp.asarray([0, 3], jnp.int32)
    pos = jnp.asarray([c[1:] for c in first], jnp.int32)
    rgb = jax.jit(jax.vmap(lambda a, b, c: env.render_pose(a, b, c, params)[0]))(s, pos, h)
    direct = jax.jit(encoder.Encoder(enc.module, drawn).encode)(rgb)
    looked_up = jax.jit(jax.vmap(train_env.table.lookup))(s, pos, h)
    assert float(jnp.std(direct)) > 1e-3  # real features, not zeros
    tol = dict(rtol=2**-10, atol=1e-4)  # the table's float16
    np.testing.assert_allclose(np.asarray(looked_up), np.asarray(direct), **tol)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A 20-step tiny frozen run, uninterrupted: ``(config, workdir)``."""
    cfg = tiny_frozen()
    a = tmp_path_factory.mktemp("run") / "a"
    trainer.train_and_evaluate(cfg, a)
    return cfg, a


def test_a_resumed_frozen_run_equals_the_uninterrupted_one(tiny_run, tmp_path, monkeypatch):
    cfg, a = tiny_run
    b = tmp_path / "b"
    # The uninterrupted run's folder as a run killed after checkpoint 10 (the loop truncates
    # the metrics past the checkpoint it resumes from).
    shutil.copytree(a, b, ignore=shutil.ignore_patterns("*.png"))
    shutil.rmtree(b / "checkpoints" / "20")
    # Each chunk's start step and the first chunk's parameters (host copies: the chunk
    # donates its carry), so a run that starts over at 0, and ends the same, fails.
    chunks, run = [], loop.run

    def noting(algo, *args, **kwargs):
        def chunk(carry, start):
            chunks.append((int(start), jax.device_get(carry.train_state.params)))
            return algo.chunk(carry, start)

        return run(algo._replace(chunk=chunk), *args, **kwargs)

    monkeypatch.setattr(loop, "run", noting)
    trainer.train_and_evaluate(cfg, b)  # resumes at 10: the encoder file and the tables reload
    assert [s for s, _ in chunks] == list(range(10, cfg.total_steps, cfg.steps_per_chunk))
    assert (a / "metrics.jsonl").read_text() == (b / "metrics.jsonl").read_text()
    from neonav_jax.train.checkpoint import Checkpointer

    like = {
        "train_state": build.create_train_state(
            build.build_learner(decode(cfg))[0], decode(cfg), jax.random.PRNGKey(0)
        )
    }
    equal = lambda p, q: all(
        jax.tree_util.tree_leaves(
            jax.tree_util.tree_map(lambda x, y: np.array_equal(np.asarray(x), np.asarray(y)), p, q)
        )
    )
    # It went on from checkpoint 10's parameters, and ended at the uninterrupted run's.
    at_10 = Checkpointer(a / "checkpoints").restore(like, step=10)[1]["train_state"].params
    assert equal(chunks[0][1], at_10)
    pa = Checkpointer(a / "checkpoints").restore(like)[1]["train_state"].params
    pb = Checkpointer(b / "checkpoints").restore(like)[1]["train_state"].params
    assert equal(pa, pb) and not equal(pa, at_10)


def test_bad_encoder_files_are_refused_by_name(world, tmp_path):
    cfg, enc, *_ = world
    path = tmp_path / encoder.ENCODER_FILE
    encoder.save_encoder(path, enc, {"recipe": "random"})
    again, meta = encoder.load_encoder(path, enc.module, cfg.env.image_size)
    assert meta == {"recipe": "random"}
    same = jax.tree_util.tree_map(np.array_equal, enc.variables, again.variables)
    assert all(jax.tree_util.tree_leaves(same))
    path.write_bytes(path.read_bytes()[:100])  # torn
    with pytest.raises(encoder.EncoderError, match=rf"{path.name} is not a readable encoder"):
        encoder.load_encoder(path, enc.module, cfg.env.image_size)
    encoder.save_encoder(path, enc, {"recipe": "random"})
    other = encoder.backbone_of(decode(tiny_frozen("model.variant=improved")))  # CSP, not a ResNet
    with pytest.raises(encoder.EncoderError, match="another encoder than the config's"):
        encoder.load_encoder(path, other, cfg.env.image_size)


def test_an_exported_policy_evaluates_as_its_run_and_refuses_other_formats(tiny_run, tmp_path):
    from experiments import evaluate as evaluate_cli
    from neonav_jax.tables import params_file
    from neonav_jax.train import export
    from neonav_jax.trainers import evaluate_workdir

    _, run = tiny_run
    out = export.export_policy(run, tmp_path / "shipped")
    assert not (out / "checkpoints").exists() and (out / encoder.ENCODER_FILE).exists()
    assert json.loads((out / "export.json").read_text())["step"] == 20
    kw = dict(episodes=8, strip=0)
    t_run = json.loads((evaluate_workdir(run, **kw) / "tables.json").read_text())
    t_out = json.loads((evaluate_workdir(out, **kw) / "tables.json").read_text())
    # The same parameters on the same episodes: every metric but the wall time (NaN-safe).
    assert _metrics(t_run["learner"]) == _metrics(t_out["learner"])
    # Another format version: one line naming both versions and what to do, exit status 2.
    policy = out / export.POLICY_FILE
    tree, meta = params_file.read(policy, "policy", export.FORMAT, _tree_of(policy), Exception, "")
    params_file.write(policy, "policy", export.FORMAT + 1, tree, meta)
    with pytest.raises(
        export.PolicyError,
        match=rf"policy format {export.FORMAT + 1}, this "
        rf"code reads format {export.FORMAT}",
    ):
        evaluate_workdir(out, **kw)
    assert evaluate_cli.main(["--workdir", str(out), "--strip", "0"]) == 2
    params_file.write(policy, "encoder", export.FORMAT, tree, meta)  # not a policy at all
    with pytest.raises(export.PolicyError, match="holds a 'encoder' file, not a policy file"):
        evaluate_workdir(out, **kw)


def _metrics(table: dict) -> str:
    """A learner table as text without its wall times, so NaN compares equal to NaN."""

    def drop(x):
        if isinstance(x, dict):
            return {k: drop(v) for k, v in x.items() if not k.startswith("wall_time")}
        return x

    return json.dumps(drop(table), sort_keys=True)


def _tree_of(policy: Path):
    """The raw tree of a params file, as its own template (no model needed)."""
    from flax import serialization

    return serialization.msgpack_restore(policy.read_bytes())["tree"]


def test_frozen_pixel_generator_is_a_config_error():
    with pytest.raises(ConfigError, match=r"generator='pixel'.*generator=feature"):
        tiny_frozen("model.kwargs.generator=pixel")


def test_dense_targets_are_block_means_and_centre_ids():
    depth = jnp.arange(16, dtype=jnp.float32).reshape(4, 4)
    sem = jnp.asarray([[5, 5, -1, 7], [5, 2, 7, 7], [0, 0, 1, 1], [0, 3, 1, 4]], jnp.int32)
    d, c = encoder.dense_targets(depth, sem, grid=2, max_depth=10.0)
    np.testing.assert_allclose(np.asarray(d), [[0.25, 0.45], [1.05, 1.25]], rtol=1e-6)
    # the id at each 2x2 block's centre pixel (index 1, 1 of the block), shifted by one
    np.testing.assert_array_equal(np.asarray(c), [[3, 8], [4, 5]])
    with pytest.raises(ValueError, match="must divide the image side"):
        encoder.dense_targets(depth, sem, grid=3, max_depth=10.0)


def test_a_dense_encoder_trains_once_per_recipe_and_is_then_read_from_the_cache(
    world, tmp_path, monkeypatch
):
    """The dense recipe's data are the view's block depths and centre ids, its pretraining
    moves the backbone, and a second run of the same recipe loads it from the render cache."""
    _, _, train_env, _, params = world
    monkeypatch.setenv("NEONAV_JAX_VIEW_CACHE", str(tmp_path / "cache"))
    recipe = ("features.encoder=dense", "features.pretrain_views=64", "features.pretrain_batch=8")
    cfg = tiny_frozen(*recipe, "features.pretrain_steps=30")
    rgb, d, cls = encoder._dense_data(decode(cfg), train_env.env, params, jax.random.PRNGKey(0))
    assert rgb.shape == (64, 32, 32, 3) and d.shape == cls.shape == (64, 8, 8)
    assert cfg.features.dense_grid == 8
    assert 0 <= float(d.min()) and float(d.max()) <= 1 and int(cls.max()) > 3
    for d in "abc":
        (tmp_path / d).mkdir()
    made = []
    pretrain = encoder.pretrain_dense
    monkeypatch.setattr(
        encoder, "pretrain_dense", lambda *a, **k: made.append(1) or pretrain(*a, **k)
    )
    first = encoder.make_encoder(decode(cfg), tmp_path / "a", train_env.env, params)
    # Pretraining moved every backbone weight from where `pretrain_dense` starts.
    key = jax.random.fold_in(jax.random.PRNGKey(encoder.encoder_seed(decode(cfg))), 0xE0C)
    start = encoder._init(first.module, jax.random.split(key, 4)[1], cfg.env.image_size)
    moved = jax.tree_util.tree_map(
        lambda a, b: bool(np.any(np.asarray(a) != np.asarray(b))),
        start["params"],
        first.variables["params"],
    )
    assert all(jax.tree_util.tree_leaves(moved))
    again = encoder.make_encoder(decode(cfg), tmp_path / "b", train_env.env, params)
    assert made == [1]  # the second run read the cache
    same = jax.tree_util.tree_map(np.array_equal, first.variables, again.variables)
    assert all(jax.tree_util.tree_leaves(same))
    assert (tmp_path / "b" / encoder.ENCODER_FILE).exists()  # the run keeps its own copy
    # Another recipe is another entry; a torn entry is pretrained again, not trusted.
    other = tiny_frozen(*recipe, "features.pretrain_steps=31")
    assert encoder.dense_cache_path(
        decode(other), train_env.env, params
    ) != encoder.dense_cache_path(decode(cfg), train_env.env, params)
    cached = encoder.dense_cache_path(decode(cfg), train_env.env, params)
    cached.write_bytes(cached.read_bytes()[:50])
    encoder.make_encoder(decode(cfg), tmp_path / "c", train_env.env, params)
    assert made == [1, 1]
    encoder.load_encoder(cached, first.module, cfg.env.image_size)  # rewritten whole


def test_uniform_cell_draws_every_allowed_cell_equally():
    mask = np.zeros((6, 5), bool)
    mask[0, :] = True  # a full line
    mask[2, 1] = True  # a line of one
    mask[4, [0, 4]] = True
    keys = jax.random.split(jax.random.PRNGKey(0), 24_000)
    draws = np.asarray(jax.jit(jax.vmap(lambda k: uniform_cell(k, jnp.asarray(mask))))(keys))
    counts = np.bincount(draws, minlength=mask.size)
    assert counts[~mask.reshape(-1)].sum() == 0
    allowed = counts[mask.reshape(-1)]
    expected = len(keys) / mask.sum()  # 3,000 each
    # chi-square with 7 degrees of freedom: 24.3 is its 0.999 quantile
    assert ((allowed - expected) ** 2 / expected).sum() < 24.3
    # the line of one holds 1/8 of the draws, not 1/3 (a per-line uniform draw's bias)
    assert abs(counts[2 * 5 + 1] / len(keys) - 1 / 8) < 0.01


def test_feature_dropout_acts_in_training_only():
    from neonav_jax.models import build_variant, init_variables

    model, _ = build_variant(
        "neonav", features=True, generator="feature", latent_dim=4, hidden_dim=8,
        classifier_dims=(8,), feature_dropout=0.5,
    )  # fmt: skip
    v = init_variables(model, jax.random.PRNGKey(0), feature_dim=6)
    x = jnp.ones((3, 6))
    a = jnp.zeros((3,), jnp.int32)
    rngs = {"latent": jax.random.PRNGKey(1), "dropout": jax.random.PRNGKey(2)}
    run = lambda train: model.apply(v, x, x, a - 1, a, x, train=train, sample=False, rngs=rngs)
    eval_a, eval_b = run(False), run(False)
    np.testing.assert_array_equal(eval_a["logits"], eval_b["logits"])
    np.testing.assert_array_equal(eval_a["target"], x)  # the target is never dropped
    trained = run(True)
    assert not np.allclose(trained["logits"], eval_a["logits"])
    np.testing.assert_array_equal(trained["target"], x)


def test_config_json_of_the_default_says_frozen_and_five_million_frames():
    cfg = validate(load_config(ROOT / "experiments" / "configs" / "default.py"))
    assert cfg.features.frozen and cfg.model.kwargs.generator == "feature"
    assert cfg.total_steps * cfg.num_envs >= 5_000_000
    assert json.loads(json.dumps(cfg.to_dict()))["features"]["dtype"] == "float16"
    EnvParams(**cfg.env_params.to_dict())


def test_goal_diff_feeds_the_difference_to_the_classifier():
    from neonav_jax.models import build_variant, init_variables

    kw = dict(features=True, hidden_dim=8, classifier_dims=(8,))
    plain, _ = build_variant("ablation_a", goal_diff=True, **kw)
    v = init_variables(plain, jax.random.PRNGKey(0), feature_dim=6)
    # [f(x), f(g), f(x) - f(g)] (18) + the previous action's embedding (8)
    assert v["params"]["classifier"]["mlp_0"]["kernel"].shape == (18 + 8, 8)
    x = jax.random.normal(jax.random.PRNGKey(1), (4, 6))
    a = jnp.full((4,), -1, jnp.int32)
    # the difference enters linearly: its weights applied to x - g, checked against a manual
    # first layer on the concatenation
    k = v["params"]["classifier"]["mlp_0"]
    g = jax.random.normal(jax.random.PRNGKey(2), (4, 6))
    h = plain.apply(v, x, g, a, method="act")
    emb = jax.nn.relu(jnp.zeros((4, 7)) @ v["params"]["classifier"]["prev_action"]["kernel"]
                      + v["params"]["classifier"]["prev_action"]["bias"])  # fmt: skip
    first = jax.nn.relu(jnp.concatenate([x, g, x - g, emb], -1) @ k["kernel"] + k["bias"])
    want = first @ v["params"]["classifier"]["logits"]["kernel"]
    want = want + v["params"]["classifier"]["logits"]["bias"]
    np.testing.assert_allclose(np.asarray(h), np.asarray(want), rtol=1e-5, atol=1e-6)


def test_dense_encoder_key_covers_every_module_the_backbones_import():
    """The dense encoder's cache key hashes `encoder_code_files` (plus `normalize_images`),
    not the heads' modules: every `neonav_jax.models` module those files import must be in
    it, or an edit there would leave a stale encoder in the cache."""
    import ast
    from pathlib import Path

    from neonav_jax.tables import encoder

    files = {f.resolve() for f in encoder.encoder_code_files()}
    root = Path(encoder.__file__).resolve().parents[1]
    names = {p.name for p in files}
    assert {"resnest.py", "csp.py", "resnet.py", "layers.py", "encoder.py"} <= names
    assert "neonav.py" not in names and "baselines.py" not in names
    for f in files:
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith(
                "neonav_jax.models"
            ):
                mod = root.parent / Path(*node.module.split("."))
                target = mod.with_suffix(".py") if mod.with_suffix(".py").exists() else mod
                if target.name == "neonav.py":  # only normalize_images and its constants
                    assert {a.name for a in node.names} <= {
                        "IMAGENET_MEAN",
                        "IMAGENET_STD",
                        "normalize_images",
                    }, f
                    continue
                target = target / "__init__.py" if target.is_dir() else target
                assert target.resolve() in files, (f.name, node.module)


def test_a_run_config_read_back_from_json_names_the_same_feature_tables(world):
    """`experiments.evaluate` rebuilds the encoder from the run's config.json, where tuples
    come back as lists (``stage_sizes``): the same network, so the same table key, while
    another architecture or dtype is another key."""
    from neonav_jax.config import from_json, to_json
    from neonav_jax.tables.features import encoder_digest

    cfg, enc, *_ = world
    again = encoder.backbone_of(decode(from_json(to_json(cfg))))
    assert isinstance(again.stage_sizes, list)  # what the JSON gives back
    from neonav_jax.tables import encoder_file

    digest = enc.digest("float16")
    code = (encoder_file.__file__,)  # where `encode` lives: its projection is in the key too
    assert encoder_digest(again, enc.variables, "float16", code) == digest
    assert encoder_digest(again, enc.variables, "float32", code) != digest
    assert encoder_digest(again, enc.variables, "float16") != digest
    other = again.clone(stage_sizes=[*again.stage_sizes[:-1], 2])
    assert encoder_digest(other, enc.variables, "float16", code) != digest
