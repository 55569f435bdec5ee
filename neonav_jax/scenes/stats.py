"""Per-room-type summaries of a `SceneBank` (free cells, objects, targets), for the CLI, the docs
and the procedural-vs-iTHOR tests."""

from __future__ import annotations

import numpy as np

from neonav_jax.scenes.bank import ROOM_TYPES, SceneBank
from neonav_jax.scenes.compile import NUM_STRUCTURAL_BOXES

__all__ = ["per_scene", "per_type", "format_table"]


def per_scene(bank: SceneBank) -> dict[str, np.ndarray]:
    """``[N]`` arrays: free cells, room cells, free fraction, objects, targets, targets with a
    valid goal pose, room type."""
    free = np.asarray(bank.free).sum((1, 2))
    cells = np.prod(np.asarray(bank.shape), axis=1)
    objects = np.asarray(bank.box_valid).sum(1) - NUM_STRUCTURAL_BOXES
    tid = np.asarray(bank.target_id) >= 0
    with_goal = tid & np.asarray(bank.goal_valid).any(-1)
    return {
        "free_cells": free,
        "cells": cells,
        "free_fraction": free / np.maximum(cells, 1),
        "objects": objects,
        "targets": tid.sum(1),
        "targets_with_goal": with_goal.sum(1),
        "room_type": np.asarray(bank.room_type),
    }


def per_type(bank: SceneBank) -> dict[str, dict[str, float]]:
    """Means per room type (types absent from `bank` are left out)."""
    s = per_scene(bank)
    out = {}
    for t, name in enumerate(ROOM_TYPES):
        m = s["room_type"] == t
        if m.any():
            out[name] = {k: float(v[m].mean()) for k, v in s.items() if k != "room_type"}
            out[name]["scenes"] = int(m.sum())
    return out


def format_table(stats: dict[str, dict[str, float]]) -> str:
    """A Markdown table of `per_type` output."""
    rows = [
        "| room type | scenes | free cells | cells | free fraction | objects | targets |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, s in stats.items():
        rows.append(
            f"| {name} | {s['scenes']} | {s['free_cells']:.1f} | {s['cells']:.1f} | "
            f"{s['free_fraction']:.3f} | {s['objects']:.1f} | {s['targets']:.2f} |"
        )
    return "\n".join(rows)
