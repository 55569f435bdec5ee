"""The benchmark JSON's commit and dirty flag describe the tree as the run started: a suite's
partial saves, which rewrite a tracked result file, do not mark the run's own output as a
local change."""

from __future__ import annotations

import json
import shutil
import subprocess

import pytest

from experiments.bench import common

pytestmark = pytest.mark.skipif(shutil.which("git") is None, reason="needs git")


def _git(cwd, *args):
    subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True)


def test_a_result_file_rewritten_mid_run_leaves_the_run_clean(tmp_path, monkeypatch):
    _git(tmp_path, "init", "-q")
    out = tmp_path / "results"
    common.write_result(out, "x", {"a": 0})  # a committed result, as in experiments/results/
    _git(tmp_path, "add", ".")
    _git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "r")
    monkeypatch.chdir(tmp_path)
    common.git_state.cache_clear()
    try:
        commit, dirty = common.git_state()  # the run starts on a clean tree
        assert len(commit) == 40 and dirty is False
        for i in range(2):  # a partial save, then the final one, into the tracked file
            path = common.write_result(out, "x", {"a": i + 1})
            env = json.loads(path.read_text())["environment"]
            assert env["commit"] == commit and env["dirty"] is False
        common.git_state.cache_clear()  # a new run on the tree the last one left
        assert common.git_state() == (commit, True)
    finally:
        common.git_state.cache_clear()
