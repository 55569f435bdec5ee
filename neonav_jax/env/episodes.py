"""Fixed episode sets, as navigation benchmarks ship them (habitat's episode datasets: scene,
start, goal, geodesic distance): a JSON file of episodes that an evaluation runs as they are,
instead of drawing its episodes from a key.

    doc = episodes.document(env, episode_set, meta)        # a draw, e.g. rollouts.draw_episodes
    episodes.write(path, doc)
    spec = episodes.read(path)                             # the file's form checked
    episode_set = episodes.resolve(spec, env)              # ... and against the env
    records = rollouts.run_episodes(env, params, policy, key, episode_set.size,
                                    episodes=episode_set)

The file (``FORMAT``, ``VERSION``), one episode a line:

    {"format": "neonav-episodes", "version": 1,
     "meta": {"split": "test", "n_headings": 4, "goal_mode": "pose", ...},
     "episodes": [
    {"scene": "FloorPlan21", "target": "Lamp", "start": [3, 4, 1], "goal": [5, 6, 0],
     "geodesic_actions": 7, "geodesic_m": 1.25},
    ...]}

Per episode: the room's name, the target (a name of `scenes.categories.TARGETS`), the start
and the goal pose (row, col, heading; headings in ``meta.n_headings``, counter-clockwise from
+x as docs/interfaces.md says), and the start's geodesic distance into the success region in
the expert's actions (moves and turns, Stop excluded: the env state's ``shortest``) and in
metres (moves only, `expert.geodesic_metres`). ``meta`` says how the episodes were drawn
(split, seed, count, the env settings that shape the draw) and the command that remakes them.

`resolve` maps names and poses onto an env's bank (the scene by name, the target slot by
name, the goal slot by pose) and checks each episode against it: a pose off the grid or in a
wall, a goal the env never draws, or a geodesic length other than the env's (a file made for
other env settings) is an `EpisodeFileError` naming the episode, as is any malformed file.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from pathlib import Path
from typing import Any

import jax
import numpy as np

from neonav_jax.env import core
from neonav_jax.scenes.categories import TARGETS

__all__ = [
    "FORMAT",
    "VERSION",
    "SETTINGS",
    "EpisodeFileError",
    "EpisodeFile",
    "settings_of",
    "document",
    "write",
    "read",
    "resolve",
    "load",
    "describe",
]

FORMAT = "neonav-episodes"
VERSION = 1
#: The `EnvConfig` fields that shape an episode's goal region and so its geodesic lengths:
#: ``meta`` records them and `resolve` checks them against the env.
SETTINGS = ("n_headings", "goal_mode", "success_distance", "heading_tolerance_deg")
KEYS = ("scene", "target", "start", "goal", "geodesic_actions", "geodesic_m")
METRES_TOL = 1e-3  # the file's metres are written to 1e-4


class EpisodeFileError(ValueError):
    """A malformed episode file, or one that does not fit the env: one line naming the file,
    the episode (by its index in the file) and the problem."""


@dataclasses.dataclass(frozen=True)
class EpisodeFile:
    """A read episode file: `path`, `meta` and the episodes' dicts (`rows`), form checked."""

    path: str
    meta: dict
    rows: list

    @property
    def split(self) -> str:
        return self.meta["split"]

    @property
    def size(self) -> int:
        return len(self.rows)


def settings_of(env) -> dict:
    """The env's `SETTINGS` as the file's ``meta`` holds them."""
    cfg = env.config
    return {k: getattr(cfg, k) for k in SETTINGS}


def _starts(env, episode_set: core.Episodes):
    """The start states of `episode_set` with their distances: ``(state, actions [E],
    metres [E])`` (numpy)."""

    def one(ep):
        s = env.episode_state(ep)
        return s, env.geodesic_distance(s), env.geodesic_metres(s)

    state, d, m = jax.jit(jax.vmap(one))(episode_set)
    return state, np.asarray(d), np.asarray(m)


def document(env, episode_set: core.Episodes, meta: dict) -> dict:
    """The file's content for `episode_set` in `env` (`rollouts.draw_episodes`' draw, or any
    other), `meta` (the draw's split, seed and command) completed with the env's `SETTINGS`
    and the episode count."""
    bank = env.bank
    _, d, m = _starts(env, episode_set)
    names = bank.scene_names or tuple(f"scene {i}" for i in range(bank.num_scenes))
    scene, target = np.asarray(episode_set.scene), np.asarray(episode_set.target)
    goal, start = np.asarray(episode_set.goal), np.asarray(episode_set.start)
    target_id, poses = np.asarray(bank.target_id), np.asarray(bank.goal_pose)
    rows = []
    for i in range(episode_set.size):
        s, t = int(scene[i]), int(target[i])
        gr, gc, gh = (int(v) for v in poses[s, t, goal[i]])
        gh = int(core.convert_heading(gh, bank.n_headings, env.n_headings))
        rows.append(
            {
                "scene": names[s],
                "target": TARGETS[int(target_id[s, t])],
                "start": [int(v) for v in start[i]],
                "goal": [gr, gc, gh],
                "geodesic_actions": int(d[i]),
                "geodesic_m": round(float(m[i]), 4),
            }
        )
    meta = {**meta, **settings_of(env), "episodes": len(rows)}
    return {"format": FORMAT, "version": VERSION, "meta": meta, "episodes": rows}


def write(path: str | Path, doc: dict) -> Path:
    """`doc` (`document`) as compact JSON, one episode a line; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    head = {k: v for k, v in doc.items() if k != "episodes"}
    lines = [json.dumps(r, separators=(",", ":")) for r in doc["episodes"]]
    text = json.dumps(head, indent=1)[:-2] + ',\n"episodes": [\n' + ",\n".join(lines) + "\n]}\n"
    path.write_text(text)
    return path


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _check_row(row, i: int, fail) -> None:
    if not isinstance(row, dict):
        fail(f"episode {i} is a {type(row).__name__}, not an object with keys {', '.join(KEYS)}")
    missing = [k for k in KEYS if k not in row]
    if missing:
        fail(f"episode {i} has no {', '.join(map(repr, missing))}")
    unknown = sorted(set(row) - set(KEYS))
    if unknown:
        fail(f"episode {i}: unknown key {', '.join(map(repr, unknown))} (keys: {', '.join(KEYS)})")
    for k in ("scene", "target"):
        if not isinstance(row[k], str) or not row[k]:
            fail(f"episode {i}: {k} must be a name (a non-empty string); got {row[k]!r}")
    for k in ("start", "goal"):
        v = row[k]
        if not (isinstance(v, list) and len(v) == 3 and all(map(_is_int, v))):
            fail(f"episode {i}: {k} must be [row, col, heading] (3 integers); got {v!r}")
    if not _is_int(row["geodesic_actions"]) or row["geodesic_actions"] < 1:
        fail(
            f"episode {i}: geodesic_actions must be an integer >= 1; "
            f"got {row['geodesic_actions']!r}"
        )
    m = row["geodesic_m"]
    if not (isinstance(m, int | float) and not isinstance(m, bool) and math.isfinite(m) and m >= 0):
        fail(f"episode {i}: geodesic_m must be a number of metres >= 0; got {m!r}")


def read(path: str | Path) -> EpisodeFile:
    """The episode file at `path`, its form checked (`EpisodeFileError` otherwise); `resolve`
    checks it against an env."""
    path = str(path)

    def fail(msg: str):
        raise EpisodeFileError(f"{path}: {msg}")

    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        fail("no such episode file")
    except (OSError, UnicodeDecodeError) as e:
        fail(f"cannot be read ({type(e).__name__}: {e})")
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        fail(f"not JSON ({e})")
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        fail(f'not an episode file (no "format": "{FORMAT}" at the top)')
    if doc.get("version") != VERSION:
        fail(f"version {doc.get('version')!r} is not the one this code reads ({VERSION})")
    meta = doc.get("meta")
    if not isinstance(meta, dict) or not isinstance(meta.get("split"), str):
        fail('"meta" must be an object with the episodes\' "split"')
    missing = [k for k in SETTINGS if k not in meta]
    if missing:
        fail(f'"meta" has no {", ".join(map(repr, missing))} (the env settings of the draw)')
    rows = doc.get("episodes")
    if not isinstance(rows, list) or not rows:
        fail('"episodes" must be a non-empty list')
    for i, row in enumerate(rows):
        _check_row(row, i, fail)
    return EpisodeFile(path=path, meta=meta, rows=rows)


def resolve(spec: EpisodeFile, env) -> core.Episodes:
    """`spec`'s episodes as `core.Episodes` of `env`'s bank, each checked against `env`
    (module docstring); `EpisodeFileError` names the first that does not fit."""

    def fail(msg: str):
        raise EpisodeFileError(f"{spec.path}: {msg}")

    have = settings_of(env)
    differ = [
        f"{k} {spec.meta[k]!r} (the env: {have[k]!r})" for k in SETTINGS if spec.meta[k] != have[k]
    ]
    if differ:
        fail(f"made for other env settings: {', '.join(differ)}")
    bank = env.bank
    scene_of = {name: i for i, name in enumerate(bank.scene_names or ())}
    target_id = np.asarray(bank.target_id)
    poses, valid = np.asarray(bank.goal_pose), np.asarray(bank.goal_valid)
    goal_ok, free = np.asarray(env.goal_ok), np.asarray(bank.free)
    n_h = env.n_headings
    gh = np.asarray(core.convert_heading(poses[..., 2], bank.n_headings, n_h))
    h_cells, w_cells = free.shape[1:]
    out = []
    for i, row in enumerate(spec.rows):
        where = f"episode {i} ({row['scene']}, {row['target']})"
        if row["scene"] not in scene_of:
            fail(f"episode {i}: scene {row['scene']!r} is not among the env's rooms")
        s = scene_of[row["scene"]]
        if row["target"] not in TARGETS:
            fail(f"{where}: no target is named {row['target']!r}")
        slots = np.flatnonzero(target_id[s] == TARGETS.index(row["target"]))
        if not slots.size:
            fail(f"{where}: the room has no {row['target']} target")
        r, c, h = row["start"]
        if not (0 <= r < h_cells and 0 <= c < w_cells and 0 <= h < n_h):
            fail(
                f"{where}: start {row['start']} is off the {h_cells}x{w_cells} grid or its "
                f"{n_h} headings"
            )
        if not free[s, r, c]:
            fail(f"{where}: start {row['start']} is not a free cell")
        goal = np.asarray(row["goal"])
        hit = [
            (t, g)
            for t in slots
            for g in np.flatnonzero(valid[s, t])
            if (poses[s, t, g, :2] == goal[:2]).all() and gh[s, t, g] == goal[2]
        ]
        if not hit:
            fail(f"{where}: goal {row['goal']} is none of the target's goal poses")
        t, g = hit[0]
        if not goal_ok[s, t, g]:
            fail(f"{where}: goal {row['goal']} is a pose the env never draws (no start reaches it)")
        out.append((s, t, g, r, c, h))
    a = np.asarray(out, np.int32)
    episode_set = core.Episodes.of(a[:, 0], a[:, 1], a[:, 2], a[:, 3:])
    _, d, m = _starts(env, episode_set)
    for i, row in enumerate(spec.rows):
        where = f"episode {i} ({row['scene']}, {row['target']})"
        if int(d[i]) != row["geodesic_actions"]:
            got = "unreachable" if m[i] < 0 else f"{int(d[i])}"
            fail(
                f"{where}: geodesic_actions {row['geodesic_actions']} in the file, {got} in this "
                "env (another env or room version?)"
            )
        if abs(float(m[i]) - row["geodesic_m"]) > METRES_TOL:
            fail(
                f"{where}: geodesic_m {row['geodesic_m']} in the file, {float(m[i]):.4f} in "
                "this env"
            )
    return episode_set


def load(path: str | Path, env) -> core.Episodes:
    """`resolve` of `read`."""
    return resolve(read(path), env)


def describe(spec: EpisodeFile) -> dict[str, Any]:
    """What an evaluation on `spec` records of it (its tables' ``meta``)."""
    data = Path(spec.path).read_bytes()
    return {"path": spec.path, "sha256": hashlib.sha256(data).hexdigest(), "episodes": spec.size}
