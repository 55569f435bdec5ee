"""Configs: overrides keep keys and types, validation names the key, the CLI exits with 2."""

import subprocess
import sys
from pathlib import Path

import pytest

from neonav_jax.config import ConfigError, apply_overrides, load_config, validate

ROOT = Path(__file__).resolve().parents[2]
BASE = ROOT / "experiments" / "configs" / "base.py"


def test_override_sets_nested_value_and_keeps_type():
    c = apply_overrides(load_config(BASE), ["optimizer.learning_rate=1", "env.renderer=mjx"])
    assert c.optimizer.learning_rate == 1.0 and isinstance(c.optimizer.learning_rate, float)
    assert c.env.renderer == "mjx"


@pytest.mark.parametrize(
    "override, needle",
    [
        ("optimizer.learnin_rate=1e-3", "learnin_rate"),
        ("num_envs=ten", "num_envs"),
        ("num_envs=1.5", "num_envs"),
        ("tensorboard=3", "tensorboard"),
        ("env=3", "env"),
    ],
)
def test_bad_override_names_the_key(override, needle):
    with pytest.raises(ConfigError, match=needle):
        apply_overrides(load_config(BASE), [override])


@pytest.mark.parametrize(
    "override, needle",
    [
        ("num_envs=0", "num_envs"),
        ("optimizer.learning_rate=-0.1", "learning_rate"),
        ("env.renderer='opengl'", "renderer"),
        ("dagger_prob=1.5", "dagger_prob"),
    ],
)
def test_validation_rejects_bad_values(override, needle):
    c = apply_overrides(load_config(BASE), [override])
    with pytest.raises(ConfigError, match=needle):
        validate(c)


def test_every_committed_config_validates():
    configs = sorted((ROOT / "experiments" / "configs").rglob("*.py"))
    # Shared helpers (common.py, _*.py) are not configs of their own.
    configs = [
        p
        for p in configs
        if p.name not in ("__init__.py", "common.py") and not p.name.startswith("_")
    ]
    assert len(configs) >= 2
    for path in configs:
        validate(load_config(path))


def test_cli_bad_key_exits_2_with_one_line(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "experiments.train",
            "--config",
            str(BASE),
            "--workdir",
            str(tmp_path / "w"),
            "--config.num_envs=0",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.strip().splitlines() if line]
    assert len(lines) == 1 and "num_envs" in lines[0]
    assert not (tmp_path / "w").exists()  # nothing written for a rejected config
