"""Command line for scenes.

python -m neonav_jax.scenes show FloorPlan201 --out room.png   # or a JSON file
python -m neonav_jax.scenes validate FILE [FILE ...]
python -m neonav_jax.scenes export FloorPlan201 --out room.json
python -m neonav_jax.scenes stats                              # all 120 iTHOR rooms
python -m neonav_jax.scenes procedural --n 10000               # time + compare with iTHOR
python -m neonav_jax.scenes mjcf FloorPlan201 --out room.xml
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import jax
import numpy as np

from neonav_jax.cli import Parser
from neonav_jax.scenes.bank import ROOM_TYPES
from neonav_jax.scenes.compile import compile_bank
from neonav_jax.scenes.draw import draw_scene
from neonav_jax.scenes.grid import GridOptions
from neonav_jax.scenes.ithor import SPLITS, get_room, load_ithor
from neonav_jax.scenes.mjcf import to_mjcf
from neonav_jax.scenes.procedural import sample_rooms
from neonav_jax.scenes.schema import SceneError, load_room, save_room
from neonav_jax.scenes.stats import format_table, per_scene, per_type


def _room(spec: str):
    return load_room(spec) if spec.endswith((".json", ".json.gz")) else get_room(spec)


def _options(args):
    return GridOptions(agent_radius=args.agent_radius, n_headings=args.n_headings)


def cmd_show(args) -> int:
    bank = compile_bank([_room(args.scene)], options=_options(args))
    print(draw_scene(bank, 0, args.out))
    return 0


def cmd_validate(args) -> int:
    bad = 0
    for f in args.files:
        try:
            room = load_room(f)
            print(f"{f}: ok ({room.id}, {room.room_type}, {len(room.objects)} objects)")
        except SceneError as e:
            print(f"error: {e}", file=sys.stderr)
            bad += 1
    return 1 if bad else 0


def cmd_export(args) -> int:
    save_room(_room(args.scene), args.out)
    print(args.out)
    return 0


def cmd_mjcf(args) -> int:
    Path(args.out).write_text(to_mjcf(_room(args.scene), options=_options(args)))
    print(args.out)
    return 0


def cmd_stats(args) -> int:
    bank = compile_bank(load_ithor(args.split), options=_options(args))
    print(
        f"iTHOR split={args.split}: {bank.num_scenes} rooms, grid {bank.grid_shape}, "
        f"K={bank.max_boxes}, agent_radius={args.agent_radius} m"
    )
    print(format_table(per_type(bank)))
    return 0


def cmd_procedural(args) -> int:
    types = np.arange(args.n) % len(ROOM_TYPES)
    opts = _options(args)
    t0 = time.perf_counter()
    bank = sample_rooms(jax.random.key(args.seed), args.n, types, options=opts)
    jax.block_until_ready(bank.free)
    t1 = time.perf_counter()
    bank = sample_rooms(jax.random.key(args.seed + 1), args.n, types, options=opts)
    jax.block_until_ready(bank.free)
    t2 = time.perf_counter()
    print(
        f"{args.n} procedural rooms (types cycling), one compiled program on {jax.devices()[0]}: "
        f"first call (with compile) {t1 - t0:.1f} s, second call {t2 - t1:.1f} s"
    )
    s = per_scene(bank)
    print(
        f"rooms with a free cell: {(s['free_cells'] > 0).sum()} / {args.n}; "
        f"with a valid goal pose: {(s['targets_with_goal'] > 0).sum()} / {args.n}; "
        f"targets without a goal pose: {(s['targets'] - s['targets_with_goal']).sum()}"
    )
    ref, got = per_type(compile_bank(load_ithor("all"), options=opts)), per_type(bank)
    print(
        "| room type | objects iTHOR | objects proc | rel. | free frac iTHOR | free frac proc "
        "| rel. |\n|---|---|---|---|---|---|---|"
    )
    for name in got:
        r, g = ref[name], got[name]
        print(
            f"| {name} | {r['objects']:.1f} | {g['objects']:.1f} | "
            f"{g['objects'] / r['objects'] - 1:+.1%} | {r['free_fraction']:.3f} | "
            f"{g['free_fraction']:.3f} | {g['free_fraction'] / r['free_fraction'] - 1:+.1%} |"
        )
    return 0


def main(argv=None) -> int:
    """The command's exit status: 0 done, 2 for a bad scene, name or file (one line)."""
    ap = Parser(prog="python -m neonav_jax.scenes", description=__doc__)
    ap.add_argument("--agent-radius", type=float, default=0.2, help="metres")
    ap.add_argument("--n-headings", type=int, default=4, choices=(4, 8))
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("show", help="top-down PNG of a room (iTHOR name or JSON file)")
    p.add_argument("scene")
    p.add_argument("--out", default="room.png")
    p.set_defaults(fn=cmd_show)
    p = sub.add_parser("validate", help="validate scene JSON files")
    p.add_argument("files", nargs="+")
    p.set_defaults(fn=cmd_validate)
    p = sub.add_parser("export", help="write a room as scene JSON")
    p.add_argument("scene")
    p.add_argument("--out", required=True)
    p.set_defaults(fn=cmd_export)
    p = sub.add_parser("mjcf", help="write a room as MJCF XML")
    p.add_argument("scene")
    p.add_argument("--out", required=True)
    p.set_defaults(fn=cmd_mjcf)
    p = sub.add_parser("stats", help="per room type means over the iTHOR rooms")
    p.add_argument("--split", default="all", choices=SPLITS)
    p.set_defaults(fn=cmd_stats)
    p = sub.add_parser("procedural", help="time procedural rooms and compare them with iTHOR")
    p.add_argument("--n", type=int, default=10000)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(fn=cmd_procedural)
    args = ap.parse_args(argv)
    try:
        return args.fn(args)
    except (SceneError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyError as e:  # an unknown iTHOR room name: the message says which exist
        print(f"error: {e.args[0]}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
