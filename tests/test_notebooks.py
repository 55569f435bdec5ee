"""The notebooks run top to bottom on the tiny config (nbclient) and are committed without
outputs. Notebook 03 reads the results folder that notebook 02's run leaves behind."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"
NAMES = ("01_scenes_and_world", "02_train_and_evaluate", "03_reproduce_paper")


@pytest.fixture(scope="module")
def nb_env(tmp_path_factory):
    """Environment of the kernels: CPU, a shared compilation cache, a results folder."""
    env = {
        "JAX_PLATFORMS": "cpu",
        "NEONAV_NB_WORKDIR": str(tmp_path_factory.mktemp("nb-results")),
        "MPLBACKEND": "Agg",
    }
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    yield env
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


def _run(name: str, timeout: int = 600):
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    NotebookClient(
        nb, timeout=timeout, kernel_name="python3", resources={"metadata": {"path": NOTEBOOKS}}
    ).execute()
    return nb


def _text(nb) -> str:
    out = []
    for cell in nb.cells:
        for o in cell.get("outputs", []):
            out.append(o.get("text", ""))
            out.extend(str(v) for v in o.get("data", {}).values())
    return "\n".join(out)


@pytest.mark.parametrize("name", NAMES)
def test_committed_without_outputs(name):
    nb = json.loads((NOTEBOOKS / f"{name}.ipynb").read_text())
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            assert cell["outputs"] == [] and cell["execution_count"] is None, name


@pytest.mark.slow
def test_scenes_and_world(nb_env):
    text = _text(_run(NAMES[0]))
    assert "FloorPlan" in text and "success True" in text


@pytest.mark.slow
def test_train_evaluate_then_reproduce(nb_env):
    text = _text(_run(NAMES[1]))
    assert "random walk" in text
    workdir = Path(nb_env["NEONAV_NB_WORKDIR"]) / "tiny_neonav"
    assert (workdir / "eval" / "tables.json").exists()
    os.environ["NEONAV_RESULTS"] = nb_env["NEONAV_NB_WORKDIR"]
    try:
        text = _text(_run(NAMES[2]))
    finally:
        os.environ.pop("NEONAV_RESULTS", None)
    assert "1 run(s)" in text and "NeoNav" in text
    assert "not measured" in text  # no baselines or improved runs in this folder
    assert "Table 1" in text and "Figure 12" in text
