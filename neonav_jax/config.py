"""Experiment configs: load a config file, apply `--config.key=value` overrides, validate.

A config file is a Python module with `get_config() -> ml_collections.ConfigDict` (as in the Flax
examples and big_vision); every knob lives in it, so the file is the whole spec. Overrides may
only touch keys that exist and must keep their type. Validation runs once at start-up and
raises `ConfigError` with one line naming the key and what is allowed.
"""

from __future__ import annotations

import ast
import importlib.util
import json
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import ml_collections

__all__ = [
    "ConfigError",
    "load_config",
    "apply_overrides",
    "split_overrides",
    "validate",
    "to_json",
    "from_json",
    "read_config",
]


class ConfigError(ValueError):
    """A bad config: the message names the key and what is allowed."""


def load_config(path: str | Path) -> ml_collections.ConfigDict:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"--config: no such file {path}")
    # Configs import their base (`from experiments.configs import base`): make the folder that
    # holds the `experiments` package importable, wherever the command runs from.
    for parent in path.resolve().parents:
        if parent.name == "experiments" and (parent / "__init__.py").exists():
            if str(parent.parent) not in sys.path:
                sys.path.insert(0, str(parent.parent))
            break
    spec = importlib.util.spec_from_file_location(f"_neonav_config_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    try:  # a config that does not run is the user's file, not our bug: one line
        spec.loader.exec_module(module)
        if not hasattr(module, "get_config"):
            raise ConfigError(f"--config: {path} defines no get_config()")
        config = module.get_config()
    except ConfigError:
        raise
    except Exception as e:  # noqa: BLE001 (anything the file raises)
        raise ConfigError(f"--config: {path} fails to load: {type(e).__name__}: {e}") from e
    if not isinstance(config, ml_collections.ConfigDict):
        raise ConfigError(f"--config: {path}:get_config() must return a ConfigDict")
    return config


def _parse_value(text: str, old: Any, key: str) -> Any:
    if isinstance(old, str):
        return text
    try:
        value = ast.literal_eval(text)
    except (ValueError, SyntaxError):
        if old is None:
            return text
        raise ConfigError(f"config.{key}: cannot parse {text!r} as {type(old).__name__}") from None
    if old is None:
        return value
    if isinstance(old, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"config.{key}: expected true/false (bool), got {text!r}")
        return value
    if isinstance(old, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(old, tuple) and isinstance(value, list | tuple):
        return tuple(value)
    if isinstance(old, list) and isinstance(value, list | tuple):
        return list(value)
    if type(value) is not type(old):
        raise ConfigError(
            f"config.{key}: expected {type(old).__name__} (like {old!r}), got {text!r}"
        )
    return value


def split_overrides(parser, rest: Iterable[str]) -> list[str]:
    """The `KEY=VALUE` parts of `--config.KEY=VALUE` arguments; anything else is a usage error
    of `parser` (an argparse parser, which exits with status 2)."""
    overrides = []
    for item in rest:
        if not item.startswith("--config."):
            parser.error(f"unrecognised argument {item!r} (overrides look like --config.KEY=VALUE)")
        overrides.append(item[len("--config.") :])
    return overrides


def apply_overrides(config: ml_collections.ConfigDict, overrides: Iterable[str]):
    """Apply `key.sub=value` strings (the part after `--config.`); unknown keys are errors."""
    config = ml_collections.ConfigDict(config.to_dict())
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"--config.{item}: expected --config.KEY=VALUE")
        key, text = item.split("=", 1)
        parts = key.split(".")
        node = config
        for i, part in enumerate(parts):
            if not isinstance(node, ml_collections.ConfigDict) or part not in node:
                here = ".".join(parts[:i]) or "config"
                allowed = sorted(node.keys()) if isinstance(node, ml_collections.ConfigDict) else []
                raise ConfigError(
                    f"config.{key}: unknown key {part!r} in {here}; allowed: {', '.join(allowed)}"
                )
            if i < len(parts) - 1:
                node = node[part]
        old = node[parts[-1]]
        if isinstance(old, ml_collections.ConfigDict):
            raise ConfigError(f"config.{key}: is a group; set one of its keys: {sorted(old)}")
        node[parts[-1]] = _parse_value(text, old, key)
    return config


# Rules: key -> (predicate, what is allowed). Keys absent from a config are skipped, so a
# baseline config with no `loss` group validates too.
_positive_int = (lambda v: isinstance(v, int) and not isinstance(v, bool) and v > 0, "an int > 0")
_nonneg_int = (lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0, "an int >= 0")
_positive = (lambda v: isinstance(v, int | float) and v > 0, "a number > 0")
_nonneg = (lambda v: isinstance(v, int | float) and v >= 0, "a number >= 0")
_prob = (lambda v: isinstance(v, int | float) and 0 <= v <= 1, "a number in [0, 1]")


def _one_of(*options: str) -> tuple[Callable[[Any], bool], str]:
    return (lambda v: v in options, "one of " + ", ".join(repr(o) for o in options))


RULES: dict[str, tuple[Callable[[Any], bool], str]] = {
    "seed": _nonneg_int,
    "num_envs": _positive_int,
    "total_steps": _positive_int,
    "steps_per_chunk": _positive_int,
    "log_every": _positive_int,
    "eval_every": _nonneg_int,
    "checkpoint_every": _positive_int,
    "keep_checkpoints": _positive_int,
    "optimizer.learning_rate": _positive,
    "optimizer.momentum": _prob,
    "optimizer.weight_decay": _nonneg,
    "optimizer.grad_clip": _nonneg,
    "optimizer.name": _one_of("sgd", "adam", "adamw"),
    "dagger_prob": _prob,
    "dagger_schedule.hold": _nonneg_int,
    "dagger_schedule.steps": _nonneg_int,
    "dagger_schedule.end": _prob,
    "prev_action_dropout": _prob,
    "chunk_loop": _one_of("host", "scan"),
    "curriculum.start": _nonneg_int,
    "curriculum.final": _nonneg_int,
    "curriculum.steps": _nonneg_int,
    "optimizer.decay_steps": _nonneg_int,
    "data.procedural_per_type": _nonneg_int,
    "data.max_scenes_per_type": _nonneg_int,
    "env.image_size": _positive_int,
    "env_params.max_steps": _positive_int,
    "env.renderer": _one_of("fused", "mjx"),
    "env.n_headings": (lambda v: v in (4, 8), "4 or 8"),
    "loss.alpha": _nonneg,
    "loss.beta": _nonneg,
    "loss.gamma": _nonneg,
    "loss.epsilon": _positive,
    "eval.episodes": _positive_int,
    "eval.max_steps": _positive_int,
    "precision": _one_of("float32", "bfloat16"),
    "view_table": (lambda v: isinstance(v, bool), "true or false"),
    "view_table_max_mb": _positive,
    "features.frozen": (lambda v: isinstance(v, bool), "true or false"),
    "features.encoder": _one_of("random", "imitation", "dense", "file"),
    "features.encoder_file": (lambda v: isinstance(v, str), "a path (str)"),
    "features.pretrain_procedural_per_type": _nonneg_int,
    "features.project_dim": _nonneg_int,
    "features.project_views": _positive_int,
    "features.pretrain_steps": _positive_int,
    "features.pretrain_envs": _positive_int,
    "features.pretrain_batch": _positive_int,
    "features.pretrain_views": _nonneg_int,
    "features.pretrain_lr": _positive,
    "features.dense_grid": _positive_int,
    "features.dtype": _one_of("float16", "float32"),
    "features.max_mb": _positive,
    "features.encode_batch": _positive_int,
    "features.dropout": (lambda v: isinstance(v, int | float) and 0 <= v < 1, "a number in [0, 1)"),
}


def validate(config: ml_collections.ConfigDict, rules=None) -> ml_collections.ConfigDict:
    """Check every rule whose key the config has; raise ConfigError on the first failure."""
    flat = _flatten(config.to_dict())
    for key, (ok, allowed) in (rules or RULES).items():
        if key in flat and not ok(flat[key]):
            raise ConfigError(f"config.{key}={flat[key]!r}: must be {allowed}")
    gen = flat.get("model.kwargs.generator")
    if flat.get("features.frozen") and gen == "pixel" and flat.get("model.variant") != "ablation_a":
        raise ConfigError(
            "config.model.kwargs.generator='pixel': the frozen-feature path (features.frozen) "
            "has no image to generate; set --config.model.kwargs.generator=feature"
        )
    return config


def _flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def to_json(config: ml_collections.ConfigDict) -> str:
    return json.dumps(config.to_dict(), indent=2, sort_keys=True, default=list)


def from_json(text: str) -> ml_collections.ConfigDict:
    return ml_collections.ConfigDict(json.loads(text))


def read_config(workdir: str | Path) -> ml_collections.ConfigDict:
    """The run config a workdir was trained with (``config.json``). Here, below the modules
    that evaluate and export a run, so that both read it without importing each other."""
    path = Path(workdir) / "config.json"
    if not path.exists():
        raise FileNotFoundError(f"{path} not found: is {workdir} a training workdir?")
    return from_json(path.read_text())
