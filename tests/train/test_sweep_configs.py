"""Every committed sweep config loads and expands into valid run configs: a renamed config key
or a misspelt override in a group fails here, not minutes into a sweep."""

from __future__ import annotations

from pathlib import Path

import pytest

from neonav_jax.train.config import load_config
from neonav_jax.train.sweep_config import expand_runs, group_names

SWEEPS = Path(__file__).resolve().parents[2] / "experiments" / "configs" / "sweeps"
CONFIGS = sorted(p for p in SWEEPS.glob("*.py") if p.name not in ("__init__.py", "common.py"))


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.stem)
def test_sweep_config_expands(path):
    sweep = load_config(path)
    groups = group_names(sweep)
    assert groups
    for group in groups:
        runs = expand_runs(sweep, group)
        assert runs and len({r.name for r in runs}) == len(runs)
        for override in sweep.groups[group]:
            key, value = override.split("=", 1)
            got = runs[0].config
            for part in key.split("."):
                got = got[part]
            assert str(got) == value.strip("'\"") or repr(got) == value, (group, override)
