"""MJCF export loads in MuJoCo with geoms in the bank's box order; drawing and CLI work."""

import json

import mujoco
import numpy as np
import pytest

from neonav_jax.scenes import categories as C
from neonav_jax.scenes import compile_bank, get_room
from neonav_jax.scenes.__main__ import main
from neonav_jax.scenes.mjcf import to_mjcf


@pytest.mark.parametrize("name", ["FloorPlan1", "FloorPlan201", "FloorPlan301", "FloorPlan401"])
def test_mjcf_loads_in_box_order(name):
    room = get_room(name)
    bank = compile_bank([room])
    model = mujoco.MjModel.from_xml_string(to_mjcf(bank, 0))
    n = int(np.asarray(bank.box_valid[0]).sum())
    assert model.ngeom == n + 1 and model.nmat >= 1 and model.nv == 3
    np.testing.assert_allclose(model.geom_pos[:n], np.asarray(bank.box_center[0, :n]), atol=1e-4)
    for g in range(n):
        cat = C.CATEGORIES[int(bank.box_category[0, g])]
        assert mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) == f"box{g}_{cat}"
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)


def test_cli_show_export_validate(tmp_path, capsys):
    png, js = tmp_path / "room.png", tmp_path / "room.json"
    assert main(["show", "FloorPlan402", "--out", str(png)]) == 0
    assert png.stat().st_size > 10_000
    assert main(["export", "FloorPlan402", "--out", str(js)]) == 0
    assert json.loads(js.read_text())["id"] == "FloorPlan402"
    assert main(["validate", str(js)]) == 0
    bad = tmp_path / "bad.json"
    d = json.loads(js.read_text())
    d["objects"][3]["size"][1] = -1.0
    bad.write_text(json.dumps(d))
    assert main(["validate", str(bad)]) == 1
    assert "objects[3].size[1]" in capsys.readouterr().err


@pytest.mark.parametrize(
    "text, argv, expect",
    [
        ('{"name": "x", "objects": []}', ["show", "{f}", "--out", "{o}"], "floor: missing field"),
        ("garbage{", ["mjcf", "{f}", "--out", "{o}"], "not valid JSON"),
        (None, ["show", "NoSuchPlan", "--out", "{o}"], "no iTHOR room 'NoSuchPlan'"),
        (None, ["show", "FloorPlan1", "--bogus"], "unrecognized arguments: --bogus"),
    ],
)
def test_cli_bad_input_is_one_line(tmp_path, capsys, text, argv, expect):
    """A malformed scene file, an unknown room or a bad flag: one line naming it, status 2,
    and nothing written."""
    f, o = tmp_path / "bad.json", tmp_path / "out.png"
    if text is not None:
        f.write_text(text)
    argv = [a.format(f=f, o=o) for a in argv]
    try:
        status = main(argv)
    except SystemExit as e:  # argparse's usage errors exit
        status = e.code
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and expect in err[0], err
    assert not o.exists()
