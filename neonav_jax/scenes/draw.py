"""Top-down pictures of compiled scenes (matplotlib, Agg backend): walls, objects, free cells,
goal poses."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from neonav_jax.scenes import categories as C
from neonav_jax.scenes.bank import CELL_SIZE, ROOM_TYPES, SceneBank
from neonav_jax.scenes.compile import NUM_STRUCTURAL_BOXES

__all__ = ["draw_scene"]

LABEL_MIN_AREA = 0.04  # m^2: smaller objects are drawn but not labelled (unless targets)


def draw_scene(bank: SceneBank, index: int, out: str | Path, title: str | None = None) -> Path:
    """Draw scene `index` of `bank` from above and save it to `out` (PNG); returns the path.

    Free cells are green squares; blocking objects are filled boxes, non-blocking ones (wall-hung,
    above the agent) dashed outlines; target boxes are outlined in red; each goal pose is an
    arrow from its cell centre along its heading, one colour per target.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    b = bank.scene_arrays(index)
    rows, cols = (int(v) for v in b["shape"])
    ox, oy = (float(v) for v in b["origin"])
    fig, ax = plt.subplots(figsize=(9, 9 * max(rows, 1) / max(cols, 1) + 0.6), dpi=110)
    for i, j in np.argwhere(b["free"]):
        ax.add_patch(
            Rectangle(
                (ox + j * CELL_SIZE, oy + i * CELL_SIZE),
                CELL_SIZE,
                CELL_SIZE,
                fc="#cdeccd",
                ec="#9fd39f",
                lw=0.3,
                zorder=1,
            )
        )
    targets = {
        int(b["target_box"][t]): t for t in range(len(b["target_id"])) if b["target_id"][t] >= 0
    }
    order = np.argsort(-b["box_half"][:, 2])  # tall first, so small objects stay visible
    for k in order:
        if not b["box_valid"][k]:
            continue
        (cx, cy, _), (hx, hy, _) = b["box_center"][k], b["box_half"][k]
        cat = int(b["box_category"][k])
        if cat in (C.FLOOR_ID, C.CEILING_ID):
            continue
        xy, w, h = (cx - hx, cy - hy), 2 * hx, 2 * hy
        if cat == C.WALL_ID:
            ax.add_patch(Rectangle(xy, w, h, fc="#444444", ec="none", zorder=4))
            continue
        blocks = bool(b["box_blocks"][k])
        ax.add_patch(
            Rectangle(
                xy,
                w,
                h,
                fc=b["box_color"][k] if blocks else "none",
                ec=b["box_color"][k] * 0.6,
                lw=0.8,
                alpha=0.55 if blocks else 1,
                ls="-" if blocks else "--",
                zorder=2,
            )
        )
        if k in targets:
            ax.add_patch(Rectangle(xy, w, h, fc="none", ec="red", lw=1.6, zorder=5))
        if k in targets or 4 * hx * hy >= LABEL_MIN_AREA:
            ax.text(
                cx,
                cy,
                C.CATEGORIES[cat],
                fontsize=6 if k not in targets else 7,
                ha="center",
                va="center",
                zorder=6,
                color="darkred" if k in targets else "k",
                weight="bold" if k in targets else "normal",
            )
    cmap = plt.get_cmap("tab10")
    nh = bank.n_headings
    for t in range(len(b["target_id"])):
        if b["target_id"][t] < 0:
            continue
        for g in np.nonzero(b["goal_valid"][t])[0]:
            r, c, hd = b["goal_pose"][t, g]
            x, y = ox + (c + 0.5) * CELL_SIZE, oy + (r + 0.5) * CELL_SIZE
            yaw = hd * 2 * math.pi / nh
            ax.arrow(
                x,
                y,
                0.1 * math.cos(yaw),
                0.1 * math.sin(yaw),
                width=0.015,
                head_width=0.07,
                color=cmap(t % 10),
                zorder=7,
                label=C.TARGETS[b["target_id"][t]] if g == 0 else None,
            )
    ax.set_xlim(ox - 0.3, ox + cols * CELL_SIZE + 0.3)
    ax.set_ylim(oy - 0.3, oy + rows * CELL_SIZE + 0.3)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    name = bank.scene_names[index] if bank.scene_names else f"scene {index}"
    rtype = ROOM_TYPES[int(np.asarray(bank.room_type[index]))]
    n_obj = int(b["box_valid"].sum()) - NUM_STRUCTURAL_BOXES
    ax.set_title(title or f"{name} ({rtype}): {n_obj} objects, {int(b['free'].sum())} free cells")
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8, title="goal poses")
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
