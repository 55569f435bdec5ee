"""The run config is decoded once, at the entry (`neonav_jax.options.decode`), into typed
option structs; the library below the entries takes those, never a ConfigDict."""

from __future__ import annotations

import ast
import dataclasses
import json
from pathlib import Path

import ml_collections
import pytest

from neonav_jax.config import ConfigError, load_config, to_json
from neonav_jax.env import EnvConfig, EnvParams
from neonav_jax.options import RL, Options, decode, derive

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "experiments" / "configs"

# The decoding modules (whole) and the entries (the functions a command calls with the file's
# config): only they may take a raw config.
DECODING = {"neonav_jax/config.py", "neonav_jax/options.py", "neonav_jax/train/sweeps/config.py"}
ENTRIES = {
    ("neonav_jax/train/imitation/trainer.py", "train_and_evaluate"),
    ("neonav_jax/train/actor_critic/baselines.py", "train_and_evaluate_rl"),
    ("neonav_jax/train/actor_critic/baselines.py", "check"),
    ("neonav_jax/train/sweeps/sweep.py", "run_sweep"),
    ("neonav_jax/trainers.py", "evaluate_run"),
}
TYPED = {"EnvConfig", "Options", "Optimizer", "RL", "Data", "Sweep"}  # annotations allowed


def _config_like(name: str) -> bool:
    return name in ("config", "cfg", "conf", "sweep") or name.endswith(("_cfg", "_config"))


def raw_config_takers(sources: dict[str, str]) -> list[str]:
    """``"file:function(param)"`` for every function outside the decoding modules and the
    entries with a parameter named like a config and not annotated with a typed struct, and
    ``"file: imports ml_collections"`` for every such module that reads ConfigDicts."""
    out = []
    for path, text in sorted(sources.items()):
        if path in DECODING:
            continue
        tree = ast.parse(text)
        for node in ast.walk(tree):
            if isinstance(node, ast.Import | ast.ImportFrom):
                names = [a.name for a in node.names] + [getattr(node, "module", None) or ""]
                if any(n.split(".")[0] == "ml_collections" for n in names):
                    if not any((path, f) in ENTRIES for f in _functions(tree)):
                        out.append(f"{path}: imports ml_collections")
            if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            if (path, node.name) in ENTRIES:
                continue
            a = node.args
            for arg in a.posonlyargs + a.args + a.kwonlyargs:
                hint = ast.unparse(arg.annotation) if arg.annotation is not None else ""
                if _config_like(arg.arg) and not any(t in hint.split(" | ") for t in TYPED):
                    out.append(f"{path}:{node.name}({arg.arg})")
    return out


def _functions(tree) -> set[str]:
    return {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}


def _library() -> dict[str, str]:
    return {
        p.relative_to(ROOT).as_posix(): p.read_text()
        for p in sorted((ROOT / "neonav_jax").rglob("*.py"))
    }


def test_no_function_below_the_entries_takes_the_raw_config():
    found = raw_config_takers(_library())
    assert not found, "raw configs below the entries: " + "; ".join(found)


def test_a_planted_raw_config_is_named():
    """The check can fail: a leaf that takes `config` (or `rl_cfg`, unannotated) again, and a
    leaf module importing ml_collections, are named; an annotated typed struct is not."""
    sources = _library()
    sources["neonav_jax/tables/world.py"] += "\n\ndef leaf(config, split):\n    return split\n"
    sources["neonav_jax/train/actor_critic/rl.py"] += "\n\ndef other(x, rl_cfg):\n    pass\n"
    sources["neonav_jax/evaluation/policy.py"] = (
        "import ml_collections\n" + sources["neonav_jax/evaluation/policy.py"]
    )
    sources["neonav_jax/train/build.py"] += "\n\ndef typed(config: Options):\n    pass\n"
    assert raw_config_takers(sources) == [
        "neonav_jax/evaluation/policy.py: imports ml_collections",
        "neonav_jax/tables/world.py:leaf(config)",
        "neonav_jax/train/actor_critic/rl.py:other(rl_cfg)",
    ]


def test_every_shipped_config_decodes_and_keeps_its_values():
    """Each config file decodes; every key it sets is the field's value (tuples for lists),
    and its source is the file's JSON (what a workdir's config.json holds)."""
    files = sorted(CONFIGS.glob("*.py")) + sorted((CONFIGS / "baselines").glob("*.py"))
    files = [f for f in files if f.stem not in ("__init__", "base", "common")]
    assert len(files) > 15
    for f in files:
        config = load_config(f)
        opts = decode(config)
        assert opts.source == to_json(config)
        raw = json.loads(to_json(config))
        for group in ("data", "optimizer", "eval", "features", "curriculum"):
            for k, v in raw.get(group, {}).items():
                got = getattr(getattr(opts, group), k)
                assert json.loads(json.dumps(got)) == v, (f.name, group, k)
        assert dataclasses.asdict(opts.env) == {**dataclasses.asdict(EnvConfig()), **raw["env"]}
        assert opts.env_params == EnvParams(**raw.get("env_params", {}))
        assert (opts.rl is None) == ("rl" not in raw), f.name


def test_absent_keys_take_the_fields_defaults_and_decode_is_idempotent():
    c = ml_collections.ConfigDict({"trainer": "rl", "seed": 3, "rl": {"gamma": 0.5}})
    opts = decode(c)
    assert opts.seed == 3 and opts.rl == RL(gamma=0.5)
    assert opts.dagger_prob == 0.0 and opts.eval.greedy and opts.chunk_loop == "host"
    assert opts.encoder_seed == 3  # features.encoder_seed absent: the run's seed
    assert decode(opts) is opts
    d = derive(opts, features={"encoder_seed": 7}, total_steps=10)
    assert d.encoder_seed == 7 and d.total_steps == 10 and d.rl == opts.rl
    assert json.loads(d.source)["features"]["encoder_seed"] == 7 and opts.total_steps != 10
    assert isinstance(opts, Options)


@pytest.mark.parametrize(
    "config, message",
    [
        ({"sede": 1}, "config.sede: not a key"),
        ({"features": {"frozn": True}}, "config.features.frozn: not a key"),
        ({"eval": {"episodes": "many"}}, "config.eval.episodes='many': must be int"),
        ({"view_table": 1}, "config.view_table=1: must be bool"),
        ({"env": {"image_sise": 32}}, "config.env:"),
        ({"data": 3}, "config.data: must be a group"),
    ],
)
def test_a_bad_key_or_value_is_one_config_error_naming_it(config, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        decode(ml_collections.ConfigDict(config))


def test_a_leaf_handed_a_raw_config_says_to_decode_it():
    """A ConfigDict would run wherever its keys exist (attribute access): the leaves that
    build a world, a learner or a run refuse it by name before any work."""
    from neonav_jax.train import build, loop
    from neonav_jax.train.imitation import learner

    raw = load_config(CONFIGS / "tiny.py")
    for call, name in [
        (lambda: build.build_world(raw), "build_world"),
        (lambda: build.build_learner(raw), "build_learner"),
        (lambda: learner.algorithm(raw), "algorithm"),
        (lambda: loop.run(None, raw, None, False), "run"),
    ]:
        with pytest.raises(TypeError, match=rf"{name} takes decoded options: pass .*decode"):
            call()
    assert build.frozen_features(decode(raw)) is False  # decoded, the same call runs
