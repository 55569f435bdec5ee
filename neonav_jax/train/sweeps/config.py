"""A sweep config and the runs it stands for: its numeric axes (vmapped), its structural groups
(one compiled program each) and their expansion into validated single-run configs.

A sweep config (``experiments/configs/sweeps/<name>.py``) holds a run config (`base`), the
numeric `axes` that are vmapped (seeds, loss weights, learning rate), how they combine
(``product`` or ``zip``) and the structural `groups` (model variant, backbone, generator mode:
anything that changes shapes or code), each a tuple of ``key=value`` overrides.
`expand_runs` gives a group's runs; `sweep.run_sweep` trains them.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import ml_collections

from neonav_jax.config import ConfigError, apply_overrides, to_json, validate
from neonav_jax.options import Options, decode
from neonav_jax.train.sweeps.summary import fmt_value

__all__ = [
    "NUMERIC_AXES",
    "Run",
    "Sweep",
    "check_sweep",
    "decode_sweep",
    "expand_runs",
    "group_names",
    "select_groups",
]

#: The axes a sweep may vmap, and the run-config key each one sets.
NUMERIC_AXES: dict[str, str] = {
    "seed": "seed",
    "alpha": "loss.weights.alpha",
    "beta": "loss.weights.beta",
    "gamma": "loss.weights.gamma",
    "epsilon": "loss.weights.epsilon",
    "learning_rate": "optimizer.learning_rate",
}


@dataclass(frozen=True)
class Run:
    """One run of a group: its name, its axis values and its single-run options (decoded
    from the base config with the group's overrides and the run's values)."""

    name: str
    values: dict[str, Any]
    options: Options


@dataclass(frozen=True)
class Sweep:
    """A sweep config decoded (`decode_sweep`): each group's runs and the sweep's own keys.

    Attributes:
      groups: group name -> its runs (`expand_runs`), in the config's order.
      run_by_run: train a group's runs one after another instead of vmapped.
      extra_eval_max_steps: more episode limits the final evaluation runs at.
      train_rooms_episodes: episodes on the training rooms at the end (0: none).
      source: the sweep config's JSON (a sweep workdir's ``config.json``).
    """

    groups: dict[str, list[Run]]
    run_by_run: bool = False
    extra_eval_max_steps: tuple[int, ...] = ()
    train_rooms_episodes: int = 0
    source: str = ""


def decode_sweep(sweep) -> Sweep:
    """The sweep config checked (`check_sweep`) and every group expanded into its runs."""
    check_sweep(sweep)
    return Sweep(
        groups={g: expand_runs(sweep, g) for g in sweep.groups.keys()},
        run_by_run=bool(sweep.get("run_by_run", False)),
        extra_eval_max_steps=tuple(int(m) for m in sweep.get("extra_eval_max_steps", ())),
        train_rooms_episodes=int(sweep.get("train_rooms_episodes", 0)),
        source=to_json(sweep),
    )


def check_sweep(sweep) -> None:
    """The sweep config's own keys (`base`, `axes`, `groups`, `combine`, `run_by_run`), or a
    `ConfigError` naming the key."""
    for key in ("base", "axes", "groups", "combine"):
        if key not in sweep:
            raise ConfigError(f"sweep config: missing key {key!r} (see experiments/configs/sweeps)")
    if sweep.combine not in ("product", "zip"):
        raise ConfigError(f"config.combine={sweep.combine!r}: must be 'product' or 'zip'")
    for axis, values in sweep.axes.items():
        if axis not in NUMERIC_AXES:
            raise ConfigError(
                f"config.axes.{axis}: not a vmappable axis; allowed: {', '.join(NUMERIC_AXES)} "
                "(structural options go in config.groups)"
            )
        if not isinstance(values, list | tuple) or not values:
            raise ConfigError(f"config.axes.{axis}: must be a non-empty list of values")
    if not isinstance(sweep.get("run_by_run", False), bool):
        raise ConfigError(f"config.run_by_run={sweep.run_by_run!r}: must be True or False")
    if not sweep.groups:
        raise ConfigError("config.groups: needs at least one group (e.g. {'neonav': ()})")
    for name, overrides in sweep.groups.items():
        if "/" in name or name.startswith("."):
            raise ConfigError(f"config.groups.{name}: a group name must be a plain folder name")
        for o in overrides:
            key = o.split("=", 1)[0]
            if key in NUMERIC_AXES.values() and any(
                NUMERIC_AXES[a] == key for a in sweep.axes.keys()
            ):
                raise ConfigError(f"config.groups.{name}: {key} is a vmapped axis of this sweep")


def group_names(sweep) -> list[str]:
    """The names of the sweep's groups, in order (the config checked first)."""
    check_sweep(sweep)
    return list(sweep.groups.keys())


def select_groups(sweep, names: list[str] | tuple[str, ...]):
    """The sweep config with only the groups `names` (in the config's order), as a copy: a
    sweep's groups split over processes (each with its own workdir) that share one GPU. An
    unknown name is a `ConfigError` listing the groups."""
    known = group_names(sweep)
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        raise ConfigError(
            f"groups {unknown or list(names)}: not groups of this sweep; its groups: "
            + ", ".join(known)
        )
    out = ml_collections.ConfigDict(sweep.to_dict())
    out.groups = ml_collections.ConfigDict({g: sweep.groups[g] for g in known if g in names})
    return out


def expand_runs(sweep, group: str) -> list[Run]:
    """The runs of `group`: the base config with the group's overrides and each combination of
    the axes' values (their product, or zipped), validated. On the frozen-feature path every
    run's ``features.encoder_seed`` is the first run's: the group shares one encoder."""
    check_sweep(sweep)
    base = apply_overrides(sweep.base, list(sweep.groups[group]))
    axes = {a: list(v) for a, v in sweep.axes.items()}
    names = list(axes)
    if sweep.combine == "product":
        combos = list(itertools.product(*(axes[a] for a in names)))
    else:
        lengths = {len(v) for v in axes.values()}
        if len(lengths) > 1:
            raise ConfigError(f"config.combine='zip': axes differ in length {sorted(lengths)}")
        combos = list(zip(*(axes[a] for a in names), strict=True))
    runs = []  # (name, values, config)
    for combo in combos:
        values = dict(zip(names, combo, strict=True))
        cfg = apply_overrides(base, [f"{NUMERIC_AXES[a]}={v!r}" for a, v in values.items()])
        validate(cfg)
        name = "-".join(f"{a}{fmt_value(v)}" for a, v in values.items()) or "run"
        runs.append((name, values, cfg))
    if len({name for name, _, _ in runs}) != len(runs):
        raise ConfigError("config.axes: two runs have the same values (duplicate axis entries)")
    if base.get("features", {}).get("frozen", False):
        # A group makes one encoder, its first run's: each run's config names that encoder's
        # seed, so that the run alone (its config.json) makes the same encoder. (Procedural
        # rooms are drawn from `seed` itself: a group's world has its first run's rooms.)
        first = runs[0][2]
        seed = int(first.features.get("encoder_seed", first.seed))
        for _, _, cfg in runs:
            cfg.features.encoder_seed = seed
    return [Run(name=name, values=values, options=decode(cfg)) for name, values, cfg in runs]
