"""Every committed sweep config loads and expands into valid run configs: a renamed config key
or a misspelt override in a group fails here, not minutes into a sweep."""

from __future__ import annotations

from pathlib import Path

import pytest

from neonav_jax.config import load_config
from neonav_jax.train.sweeps.config import expand_runs, group_names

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
            got = runs[0].options  # the decoded run: groups are fields, free-form ones dicts
            for part in key.split("."):
                got = got[part] if isinstance(got, dict) else getattr(got, part)
            assert str(got) == value.strip("'\"") or repr(got) == value, (group, override)


def test_selected_groups_are_the_sweeps_own_runs_and_unknown_ones_are_named(capsys):
    """`--groups`: the chosen groups expand to exactly the runs they have in the whole sweep
    (one process per group on a GPU trains what the whole sweep would); the config itself is
    not changed; a name that is not a group exits with status 2, listing the groups."""
    from experiments import sweep as sweep_cli
    from neonav_jax.config import ConfigError
    from neonav_jax.train.sweeps.config import select_groups

    whole = load_config(SWEEPS / "frozen_claims.py")
    some = select_groups(whole, ["neonav", "ablation_a"])
    assert group_names(some) == ["ablation_a", "neonav"]  # the config's order
    assert len(group_names(whole)) == 4
    for g in group_names(some):
        assert [r.options for r in expand_runs(some, g)] == [
            r.options for r in expand_runs(whole, g)
        ]
    with pytest.raises(ConfigError, match="its groups: ablation_a, ablation_c, improved"):
        select_groups(whole, ["neonav", "nope"])
    argv = ["--config", str(SWEEPS / "frozen_claims.py"), "--workdir", "unused", "--groups", "x"]
    assert sweep_cli.main(argv) == 2
    assert "'x'" in capsys.readouterr().err
