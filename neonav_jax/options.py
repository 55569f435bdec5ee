"""A run config decoded once, at the entry, into typed option structs that the library takes.

    opts = decode(config)                    # experiments.train, the trainers' entries, tests
    opts.features.encoder                    # "dense"
    opts.env, opts.env_params                # an EnvConfig and an EnvParams

Every key a config file may set is a field here, with its type and its default: the value a
config without the key runs with (the baselines' configs leave out the imitation learner's
keys). A key that is not a field, or a value of the wrong type, is a `ConfigError` naming
it. Below the entries nothing reads a ConfigDict (tests/test_options.py checks). Free-form
groups whose keys are another function's keyword arguments (``model.kwargs``,
``model.backbone_kwargs``, ``loss.kwargs``, ``loss.weights``) stay dicts.

`Options.source` is the config's JSON (`config.to_json`) as the entry read it: a workdir's
``config.json``, compared on resume. `derive` makes the options of a run that is another's
with some fields changed (the imitation phase of an encoder, the encoder's rooms), with a
JSON of its own.
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from dataclasses import dataclass, field
from typing import Any

import ml_collections

from neonav_jax.config import ConfigError, to_json
from neonav_jax.env.core import EnvConfig, EnvParams

__all__ = [
    "Curriculum",
    "DaggerSchedule",
    "Data",
    "Eval",
    "Features",
    "Loss",
    "Model",
    "Optimizer",
    "Options",
    "RL",
    "decode",
    "derive",
    "expect",
]


@dataclass(frozen=True)
class Data:
    """The scene banks: the iTHOR splits, a prefix of each room type, procedural rooms."""

    train_split: str = "train"
    test_split: str = "test"
    room_types: tuple[str, ...] = ()  # () = all four
    max_scenes_per_type: int = 0  # 0 = all scenes of the split
    procedural_per_type: int = 0  # extra procedural training rooms per room type


@dataclass(frozen=True)
class Model:
    variant: str = "neonav"  # a key of models.VARIANTS (or models.baselines.BASELINES)
    backbone: str = ""  # the baselines' backbone name ("": the variant's)
    backbone_kwargs: dict = field(default_factory=dict)
    kwargs: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Loss:
    weights: dict = field(default_factory=dict)  # losses.LossWeights fields
    kwargs: dict = field(default_factory=dict)  # losses.make_loss_fn keywords


@dataclass(frozen=True)
class Optimizer:
    name: str = "adam"  # sgd | adam | adamw
    learning_rate: float = 3e-4
    momentum: float = 0.9
    weight_decay: float = 0.0
    grad_clip: float = 1.0  # 0: no clipping
    warmup_steps: int = 0
    decay_steps: int = 0  # > 0: cosine decay to 5 % at this step


@dataclass(frozen=True)
class DaggerSchedule:
    hold: int = 0
    steps: int = 0  # 0: a constant dagger_prob
    end: float = 0.5


@dataclass(frozen=True)
class Curriculum:
    start: int = 0  # 0: off
    final: int = 0
    steps: int = 0


@dataclass(frozen=True)
class Features:
    """The frozen-feature path: the encoder's recipe and the feature table."""

    frozen: bool = False
    encoder: str = "dense"  # random | imitation | dense | file
    encoder_file: str = ""
    encoder_seed: int | None = None  # None: the run's seed
    backbone: str = ""  # "": the variant's backbone
    pretrain_steps: int = 600
    pretrain_envs: int = 64
    pretrain_batch: int = 128
    pretrain_views: int = 16384
    pretrain_procedural_per_type: int = 0
    project_dim: int = 0
    project_views: int = 16384
    pretrain_lr: float = 1e-3
    dense_grid: int = 8
    dtype: str = "float16"
    max_mb: float = 2048.0
    encode_batch: int = 1024
    dropout: float = 0.0


@dataclass(frozen=True)
class Eval:
    episodes: int = 1000
    episodes_during_training: int = 200
    train_episodes: int = 0  # the learner on the training rooms too, at the end (0: skip)
    max_steps: int = 100
    seed: int = 1234
    at_end: bool = True
    greedy: bool = True


@dataclass(frozen=True)
class RL:
    """The actor-critic baselines' update (experiments/configs/baselines/common.py)."""

    algorithm: str = "a2c"  # a2c | ppo
    rollout_length: int = 20
    gamma: float = 0.99
    gae_lambda: float = 0.95
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    clip_eps: float = 0.2
    num_epochs: int = 4
    num_minibatches: int = 4
    bootstrap_truncated: bool = True
    failed_stop_penalty: float = 0.0
    progress_reward: float = 0.0
    reward_clip: float = 0.0
    sf_coef: float = 0.0
    reward_coef: float = 0.0


@dataclass(frozen=True)
class Options:
    """One run, decoded (`decode`). Groups as in experiments/configs/base.py."""

    trainer: str = "imitation"  # imitation | rl | none (the random walk)
    seed: int = 0
    env: EnvConfig = field(default_factory=EnvConfig)
    env_params: EnvParams = field(default_factory=EnvParams)
    data: Data = field(default_factory=Data)
    model: Model = field(default_factory=Model)
    loss: Loss = field(default_factory=Loss)
    optimizer: Optimizer = field(default_factory=Optimizer)
    num_envs: int = 256
    total_steps: int = 20_000
    steps_per_chunk: int = 100
    reset_block: int = 0
    dagger_prob: float = 0.0
    dagger_schedule: DaggerSchedule = field(default_factory=DaggerSchedule)
    prev_action_dropout: float = 0.0
    chunk_loop: str = "host"  # host | scan
    curriculum: Curriculum = field(default_factory=Curriculum)
    precision: str = "float32"
    view_table: bool = False
    view_table_max_mb: float | None = None
    features: Features = field(default_factory=Features)
    log_every: int = 100
    eval_every: int = 0
    checkpoint_every: int = 1_000
    keep_checkpoints: int = 3
    tensorboard: bool = True
    eval: Eval = field(default_factory=Eval)
    rl: RL | None = None  # the baselines' group; None for the imitation learner
    source: str = field(default="", compare=False, repr=False)  # the config's JSON

    @property
    def encoder_seed(self) -> int:
        """The seed the frozen encoder is made with: ``features.encoder_seed`` if set (the
        frozen baselines: the imitation learners' encoder whatever their own seed), else
        ``seed``."""
        s = self.features.encoder_seed
        return self.seed if s is None else int(s)


_GROUPS = {
    "data": Data,
    "model": Model,
    "loss": Loss,
    "optimizer": Optimizer,
    "dagger_schedule": DaggerSchedule,
    "curriculum": Curriculum,
    "features": Features,
    "eval": Eval,
    "rl": RL,
}
_STRUCTS = {"env": EnvConfig, "env_params": EnvParams}  # the env's own typed configs
_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls) -> dict[str, Any]:
    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


def _check_type(where: str, hint, value) -> Any:
    """`value` as the field's type (ints where floats are asked, lists as tuples), or a
    `ConfigError` naming `where`."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        (hint,) = [a for a in args if a is not type(None)]
        origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is float and isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    if hint is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if hint in (str, bool) and isinstance(value, hint):
        return value
    if origin is tuple and isinstance(value, list | tuple):
        return tuple(value)
    if hint is dict and isinstance(value, dict):
        return value
    raise ConfigError(f"config.{where}={value!r}: must be {getattr(hint, '__name__', hint)}")


def _fields(cls, where: str, values: dict) -> dict:
    known = {f.name for f in dataclasses.fields(cls) if f.name != "source"}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ConfigError(
            f"config.{where}{unknown[0]}: not a key of the run config (known here: "
            f"{', '.join(sorted(known))})"
        )
    hints = _hints(cls)
    return {k: _check_type(f"{where}{k}", hints[k], v) for k, v in values.items()}


def _group(cls, where: str, value) -> Any:
    if not isinstance(value, dict):
        raise ConfigError(f"config.{where}: must be a group of keys, got {value!r}")
    out = {}
    for k, v in value.items():
        hint = _hints(cls)[k] if k in _hints(cls) else None
        out[k] = dict(v) if hint is dict and isinstance(v, dict) else v
    return cls(**_fields(cls, f"{where}.", out))


def _plain(d) -> dict:
    return d.to_dict() if isinstance(d, ml_collections.ConfigDict) else dict(d)


def decode(config: ml_collections.ConfigDict | dict | Options) -> Options:
    """The run config as `Options`: every key typed, every absent key at its default, an
    unknown key or a wrongly typed value a `ConfigError` naming it. Options are returned as
    they are (an entry may be handed either)."""
    if isinstance(config, Options):
        return config
    raw = _plain(config)
    top = {}
    for key, value in raw.items():
        if key in _GROUPS:
            top[key] = _group(_GROUPS[key], key, value)
        elif key in _STRUCTS:
            if not isinstance(value, dict):
                raise ConfigError(f"config.{key}: must be a group of keys, got {value!r}")
            try:
                top[key] = _STRUCTS[key](**value)
            except TypeError as e:
                names = ", ".join(f.name for f in dataclasses.fields(_STRUCTS[key]))
                raise ConfigError(f"config.{key}: {e} (its keys: {names})") from e
        else:
            top[key] = value
    checked = _fields(Options, "", {k: v for k, v in top.items() if k not in _GROUPS | _STRUCTS})
    structs = {k: v for k, v in top.items() if k in _GROUPS or k in _STRUCTS}
    source = to_json(config) if isinstance(config, ml_collections.ConfigDict) else _json(raw)
    return Options(**checked, **structs, source=source)


def _json(d: dict) -> str:
    return json.dumps(d, indent=2, sort_keys=True, default=list)


def to_dict(opts: Options) -> dict:
    """`opts` as plain nested data (what `derive` writes as the JSON of a derived run)."""
    out = {}
    for f in dataclasses.fields(opts):
        if f.name == "source":
            continue
        v = getattr(opts, f.name)
        out[f.name] = dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v
    return out


def derive(opts: Options, **changes) -> Options:
    """`opts` with `changes`: top-level fields, or ``group={field: value}`` for a group's
    fields (``features={"frozen": False}``); its `source` is the JSON of the result."""
    top = {}
    for key, value in changes.items():
        if isinstance(value, dict) and key in _GROUPS | _STRUCTS:
            value = dataclasses.replace(getattr(opts, key), **value)
        top[key] = value
    out = dataclasses.replace(opts, **top)
    return dataclasses.replace(out, source=_json(to_dict(out)))


def expect(opts, where: str) -> Options:
    """`opts` when it is decoded `Options`, else a TypeError that says what to do: a raw
    ConfigDict handed below the entries would otherwise run wherever its keys exist."""
    if not isinstance(opts, Options):
        raise TypeError(
            f"{where} takes decoded options: pass neonav_jax.options.decode(config), not a "
            f"{type(opts).__name__}"
        )
    return opts
