"""The env suite (experiments/bench/env.py) at the smallest sizes: our rows and Navix's (the
peer) in one JSON, with their ratios; without navix its row says it was skipped."""

from __future__ import annotations

import importlib.util
import json

import pytest

from experiments import benchmark
from experiments.bench import env as env_bench

ARGS = [
    "env",
    "--renderers=fused",
    "--modes=step",
    "--batch-sizes=2",
    "--steps=2",
    "--repeats=1",
    "--image-size=8",
    "--split=test",
    "--navix-obs=rgb",
]


def test_env_suite_has_a_navix_row(tmp_path):
    pytest.importorskip("navix")
    assert benchmark.main([*ARGS, "--out", str(tmp_path)]) == 0
    res = json.loads((tmp_path / "env-cpu.json").read_text())["result"]
    fused, navix = res["rows"]
    assert fused["renderer"] == "fused" and fused["batch"] == 2
    assert navix["renderer"] == "navix" and navix["mode"] == "rgb" and navix["batch"] == 2
    assert navix["env"] == env_bench.NAVIX_ENV and navix["observation"] == "64x64x3 uint8"
    assert navix["env_steps_per_s"] > 0 and navix["steps"] == fused["steps"] == 2
    ratio = res["ratios"]["fused step / navix rgb"]["2"]
    assert ratio == pytest.approx(fused["env_steps_per_s"] / navix["env_steps_per_s"])


def test_navix_row_is_skipped_without_navix(monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "navix" else real(name, *a)
    )
    args = type("Args", (), {"navix_env": env_bench.NAVIX_ENV, "navix_obs": "rgb", "repeats": 1})
    rows = env_bench.navix_rows(args, [2], 2)
    assert rows == [{"renderer": "navix", "skipped": "navix not installed"}]
    assert env_bench.ratios(rows) == {}
