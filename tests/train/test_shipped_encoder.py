"""The shipped encoder (``features.encoder=file``): a file made once is read back as the same
encoder, a file of another format or architecture is refused in one line that names it, and
the encoder's own rooms (every view, procedural rooms) never leak into the heads' rooms."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments import make_encoder, train
from neonav_jax.config import apply_overrides, load_config, validate
from neonav_jax.env import EnvConfig, EnvParams, NavEnv
from neonav_jax.options import decode
from neonav_jax.scenes import ithor_names
from neonav_jax.tables import encoder, params_file
from neonav_jax.train import build

pytestmark = pytest.mark.xdist_group("frozen")

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "experiments" / "configs" / "tiny_frozen.py"


def tiny(*extra: str):
    return validate(apply_overrides(load_config(TINY), ["eval.at_end=False", *extra]))


@pytest.fixture(scope="module")
def shipped(tmp_path_factory):
    """A random-recipe encoder made by `experiments.make_encoder` (seed 3), and its file."""
    out = tmp_path_factory.mktemp("shipped")
    assert make_encoder.main(["--config", str(TINY), "--workdir", str(out), "--config.seed=3"]) == 0
    return out / encoder.ENCODER_FILE


def _images(n: int = 8) -> jax.Array:
    return jax.random.randint(jax.random.PRNGKey(1), (n, 32, 32, 3), 0, 256).astype(jnp.uint8)


def test_a_shipped_file_is_read_back_as_the_encoder_it_was_made_from(shipped, tmp_path):
    meta = encoder.load_encoder(shipped, encoder.backbone_of(decode(tiny())), 32)[1]
    assert meta["architecture"] == encoder.architecture_of(decode(tiny()))
    assert meta["recipe"] == "random" and meta["seed"] == 3
    assert "make_encoder" in (shipped.parent / "command.txt").read_text()
    # The file's encoder is the one make_encoder built: seed 3's initialisation, bit for bit.
    cfg = tiny("seed=3")
    key = jax.random.fold_in(jax.random.PRNGKey(3), 0xE0C)
    fresh = encoder.Encoder(
        encoder.backbone_of(decode(cfg)), encoder._init(encoder.backbone_of(decode(cfg)), key, 32)
    )
    read = tiny("features.encoder=file", f"features.encoder_file={shipped}")
    got = encoder.make_encoder(
        decode(read), tmp_path
    )  # seed 0 here: the file decides, not the seed
    x = _images()
    np.testing.assert_array_equal(np.asarray(got.encode(x)), np.asarray(fresh.encode(x)))
    other = encoder.make_encoder(decode(tiny()), None)  # seed 0's random encoder: other features
    assert not np.allclose(np.asarray(other.encode(x)), np.asarray(got.encode(x)))
    assert (tmp_path / encoder.ENCODER_FILE).read_bytes() == shipped.read_bytes()  # run's copy
    assert got.digest("float16") == fresh.digest("float16")  # so the same feature tables


def test_a_shipped_file_of_another_format_or_architecture_is_refused_by_name(shipped, tmp_path):
    read = lambda path, *extra: tiny(  # noqa: E731
        "features.encoder=file", f"features.encoder_file={path}", *extra
    )
    wider = read(shipped, "model.backbone_kwargs.width=16")
    with pytest.raises(encoder.EncoderError, match=r"another encoder than the config"):
        encoder.read_shipped(decode(wider))
    with pytest.raises(encoder.EncoderError, match=r"image_size: file 32, config 16"):
        encoder.read_shipped(decode(read(shipped, "env.image_size=16")))
    enc, meta = encoder.read_shipped(decode(read(shipped)))
    future = tmp_path / "future.msgpack"
    params_file.write(future, "encoder", 3, enc.variables, meta)
    with pytest.raises(
        encoder.EncoderError, match="has encoder format 3, this code reads format 2"
    ):
        encoder.read_shipped(decode(read(future)))
    with pytest.raises(encoder.EncoderError, match="not found: make it with"):
        encoder.read_shipped(decode(read(tmp_path / "missing.msgpack")))
    with pytest.raises(encoder.EncoderError, match="needs features.encoder_file"):
        encoder.read_shipped(decode(tiny("features.encoder=file")))


def test_train_with_a_missing_shipped_file_exits_2_with_one_line(tmp_path, capsys):
    argv = ["--config", str(TINY), "--workdir", str(tmp_path / "run")]
    argv += ["--config.features.encoder=file", f"--config.features.encoder_file={tmp_path}/x"]
    assert train.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "x not found" in err[0]
    # make_encoder keeps an existing encoder unless --force
    out = tmp_path / "enc"
    out.mkdir()
    (out / encoder.ENCODER_FILE).write_bytes(b"keep me")
    assert make_encoder.main(["--config", str(TINY), "--workdir", str(out)]) == 2
    assert (out / encoder.ENCODER_FILE).read_bytes() == b"keep me"
    assert "--force" in capsys.readouterr().err


def test_procedural_rooms_for_the_encoder_never_reach_the_heads_rooms():
    cfg = tiny("features.pretrain_procedural_per_type=2")
    heads = build.build_bank(decode(cfg).data, cfg.data.train_split, cfg.seed)
    ithor = set(ithor_names("train", ["kitchen", "bathroom"]))
    assert heads.num_scenes == 4 and set(heads.scene_names) <= ithor
    pre = encoder.pretrain_env(decode(cfg)).bank
    assert pre.num_scenes == 4 + 2 * 2  # two procedural rooms of each of the two types
    assert list(pre.scene_names[:4]) == list(heads.scene_names)
    assert not set(pre.scene_names[4:]) & ithor
    # Unless the config puts procedural rooms in the heads' rooms too (data.procedural_per_type)
    both = tiny("data.procedural_per_type=1")
    assert build.build_bank(decode(both).data, both.data.train_split, both.seed).num_scenes == 4 + 2


def test_every_view_is_drawn_once_with_zero_views_and_n_draws_otherwise():
    cfg = tiny()
    env = NavEnv(build.build_bank(decode(cfg).data, "val", 0), EnvConfig(**cfg.env.to_dict()))
    free = np.asarray(env.bank.free)
    poses = encoder.dense_poses(env, 0, seed=0)
    assert poses.shape == (int(free.sum()) * env.n_headings, 4)
    assert len({tuple(p) for p in poses}) == len(poses)  # each (scene, cell, heading) once
    assert free[poses[:, 0], poses[:, 1], poses[:, 2]].all()
    assert set(poses[:, 3]) == set(range(env.n_headings))
    drawn = encoder.dense_poses(env, 50, seed=0)
    assert drawn.shape == (50, 4) and free[drawn[:, 0], drawn[:, 1], drawn[:, 2]].all()
    assert set(env.bank.scene_names) <= set(ithor_names("val"))


def test_an_exported_policy_reads_the_shipped_file_it_names_and_no_other(shipped, tmp_path):
    import json

    read = tiny("features.encoder=file", f"features.encoder_file={shipped}")
    (tmp_path / "export.json").write_text(
        json.dumps({"encoder_sha256": encoder.file_sha256(shipped)})
    )
    enc = encoder.read_exported(decode(read), tmp_path)
    assert enc.digest("float16") == encoder.read_shipped(decode(read))[0].digest("float16")
    (tmp_path / "export.json").write_text(json.dumps({"encoder_sha256": "0" * 64}))
    with pytest.raises(encoder.EncoderError, match="is not the encoder .* was trained on"):
        encoder.read_exported(decode(read), tmp_path)


def test_the_projection_is_the_features_principal_components(shipped):
    """fit_projection: an orthonormal basis of the top-K covariance eigenvectors; the
    projected features of the fitting views are centred with the top-K eigenvalues as their
    variances, and `kept` is those eigenvalues' share of the trace."""
    cfg = tiny()
    env = NavEnv(build.build_bank(decode(cfg).data, "val", 0), EnvConfig(**cfg.env.to_dict()))
    params = EnvParams(**cfg.env_params.to_dict())
    enc = encoder.read_shipped(
        decode(tiny("features.encoder=file", f"features.encoder_file={shipped}"))
    )[0]
    k, n = 4, 256
    proj, kept = encoder.fit_projection(enc, env, params, k, views=n, seed=5)
    idx = encoder.dense_poses(env, n, 5)
    rgb = jax.jit(jax.vmap(lambda i: env.render_pose(i[0], i[1:3], i[3], params)[0]))(idx)
    f = np.asarray(enc.encode(rgb), np.float64)
    z = np.asarray(proj.encode(rgb), np.float64)
    assert proj.dim == k and z.shape == (n, k)
    basis = np.asarray(proj.variables["projection"]["basis"], np.float64)
    np.testing.assert_allclose(basis.T @ basis, np.eye(k), atol=1e-5)
    eig = np.sort(np.linalg.eigvalsh(np.cov(f.T, bias=True)))[::-1]
    np.testing.assert_allclose(z.mean(0), 0, atol=1e-3 * np.sqrt(eig[0]))
    np.testing.assert_allclose(z.var(0), eig[:k], rtol=1e-3)
    assert kept == pytest.approx(eig[:k].sum() / eig.sum(), rel=1e-4)
    with pytest.raises(ValueError, match="already has a projection"):
        encoder.fit_projection(proj, env, params, k)
    # a config that asks for a projection cannot read a file without one, and says so
    with pytest.raises(encoder.EncoderError, match="project_dim: file 0, config 4"):
        encoder.read_shipped(
            decode(
                tiny(
                    "features.encoder=file",
                    f"features.encoder_file={shipped}",
                    "features.project_dim=4",
                )
            )
        )


def test_make_encoder_from_a_file_adds_the_projection_and_both_commands(shipped, tmp_path):
    out = tmp_path / "projected"
    argv = ["--config", str(TINY), "--workdir", str(out), "--from", str(shipped)]
    more = ["--config.features.project_dim=3", "--config.features.project_views=300"]
    assert make_encoder.main([*argv, *more, "--config.seed=3"]) == 0
    with pytest.raises(encoder.EncoderError, match="project_dim: file 3, config 2"):
        encoder.read_shipped(decode(tiny(*_file(out), "features.project_dim=2")))
    enc, meta = encoder.read_shipped(decode(tiny(*_file(out), "features.project_dim=3")))
    # project_dim 0 reads the backbone alone: the source's full-width features
    full = encoder.read_shipped(decode(tiny(*_file(out))))[0]
    x = _images()
    np.testing.assert_array_equal(
        np.asarray(full.encode(x)),
        np.asarray(encoder.read_shipped(decode(tiny(*_file(shipped.parent))))[0].encode(x)),
    )
    assert full.dim == enc.module.num_features
    assert (
        enc.dim == 3
        and meta["projection"]["dim"] == 3
        and 0 < meta["projection"]["variance_kept"] <= 1
    )
    lines = (out / "command.txt").read_text().splitlines()
    assert len(lines) == 2 and "--from" in lines[1] and "--from" not in lines[0]
    # the backbone is the source file's, bit for bit
    src = encoder.read_shipped(decode(tiny(*_file(shipped.parent))))[0]
    same = jax.tree_util.tree_map(
        np.array_equal, src.variables, {k: v for k, v in enc.variables.items() if k != "projection"}
    )
    assert all(jax.tree_util.tree_leaves(same))


def _file(folder: Path) -> tuple[str, str]:
    return ("features.encoder=file", f"features.encoder_file={folder / encoder.ENCODER_FILE}")


def test_the_shipped_file_is_the_encoder_default_py_reads():
    cfg = validate(load_config(ROOT / "experiments" / "configs" / "default.py"))
    assert cfg.features.encoder == "file"
    path = ROOT / cfg.features.encoder_file
    assert path.stat().st_size < 20 * 2**20  # the artifact's budget
    with_root = cfg.copy_and_resolve_references()
    with_root.features.encoder_file = str(path)
    enc, meta = encoder.read_shipped(decode(with_root))
    assert enc.dim == cfg.features.project_dim == build.feature_dim(decode(cfg)) == 256
    assert meta["rooms"] == "train" and meta["settings"]["pretrain_procedural_per_type"] == 100
    assert meta["architecture"] == encoder.architecture_of(decode(cfg))
    basis = np.asarray(enc.variables["projection"]["basis"])
    np.testing.assert_allclose(basis.T @ basis, np.eye(256), atol=1e-4)  # a PCA's basis
