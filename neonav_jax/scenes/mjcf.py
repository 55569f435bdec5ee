"""MJCF (MuJoCo XML) of a room: the bank's boxes as box geoms, in the bank's box order.

    xml = to_mjcf(room)            # a `schema.Room`, or
    xml = to_mjcf(bank, index=3)   # scene 3 of a `SceneBank`
    model = mujoco.MjModel.from_xml_string(xml)   # open it with `python -m mujoco.viewer`

Geom g (g < number of valid boxes) of the worldbody is box g of the bank, named
``box<g>_<Category>``, with `rgba` from `box_color`; all world geoms come first, in box order,
so ``model.geom_*[:n_boxes]`` line up with ``bank.box_*[i, :n_boxes]``. After them comes the
agent: a body "agent" with a slide-x, slide-y and hinge-z joint (mjx.forward needs a DoF) and
a capsule of the agent's radius. Each geom has its own material (mjx.ray needs one); blocking
boxes collide with the agent (contype/conaffinity 1), the rest only render (0).
"""

from __future__ import annotations

import numpy as np

from neonav_jax.scenes import categories as C
from neonav_jax.scenes.bank import SceneBank
from neonav_jax.scenes.compile import compile_bank
from neonav_jax.scenes.grid import GridOptions
from neonav_jax.scenes.schema import Room

__all__ = ["to_mjcf"]


def _f(v) -> str:
    return " ".join(f"{float(x):.4f}" for x in np.atleast_1d(v))


def to_mjcf(scene: Room | SceneBank, index: int = 0, options: GridOptions | None = None) -> str:
    """MJCF XML string of a `Room` (compiled on the fly) or of scene `index` of a `SceneBank`."""
    opts = options or GridOptions()
    bank = compile_bank([scene], options=opts) if isinstance(scene, Room) else scene
    name = bank.scene_names[index] if bank.scene_names else f"scene{index}"
    b = bank.scene_arrays(index)
    n = int(b["box_valid"].sum())
    if not b["box_valid"][:n].all():
        raise ValueError("bank boxes must be valid first, then padding")
    mats, geoms = [], []
    for g in range(n):
        cat = C.CATEGORIES[int(b["box_category"][g])]
        rgba = _f(np.append(b["box_color"][g], 1.0))
        mats.append(f'    <material name="m{g}" rgba="{rgba}"/>')
        con = 1 if b["box_blocks"][g] else 0
        half = np.maximum(b["box_half"][g], 1e-3)  # MuJoCo rejects zero-size boxes
        geoms.append(
            f'    <geom name="box{g}_{cat}" type="box" pos="{_f(b["box_center"][g])}" '
            f'size="{_f(half)}" material="m{g}" contype="{con}" conaffinity="{con}"/>'
        )
    cells = np.argwhere(b["free"])
    i, j = cells[0] if len(cells) else (0, 0)
    start = b["origin"] + (np.array([j, i]) + 0.5) * 0.25
    r = max(opts.agent_radius, 0.05)
    return "\n".join(
        [
            f'<mujoco model="{name}">',
            '  <compiler angle="radian"/>',
            '  <option gravity="0 0 0"/>',
            "  <asset>",
            *mats,
            '    <material name="agent" rgba="0.9 0.2 0.2 1"/>',
            "  </asset>",
            "  <worldbody>",
            '    <light pos="0 0 3" dir="0 0 -1" directional="true"/>',
            *geoms,
            f'    <body name="agent" pos="{_f(start)} 0.0">',
            '      <joint name="agent_x" type="slide" axis="1 0 0"/>',
            '      <joint name="agent_y" type="slide" axis="0 1 0"/>',
            '      <joint name="agent_yaw" type="hinge" axis="0 0 1"/>',
            f'      <geom name="agent" type="capsule" '
            f'fromto="0 0 {r:.3f} 0 0 {opts.agent_height - r:.3f}" '
            f'size="{r:.3f}" material="agent" mass="1" contype="1" conaffinity="1"/>',
            "    </body>",
            "  </worldbody>",
            "</mujoco>",
            "",
        ]
    )
