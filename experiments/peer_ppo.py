"""Our actor-critic trainer beside rejax's PPO: one task, the same frames, the same episodes.

    python -m experiments.peer_ppo [--room-types bathroom] [--scenes-per-type 2]
        [--image-size 16] [--max-start-distance 6] [--max-steps 40] [--timesteps 307200]
        [--episodes 1000] [--seed 0] [--nets td_a3c,pixel_mlp] [--workdir runs/peer_ppo]
        [--out peer.json]

rejax: `experiments.gymnax_ppo` unchanged (its MLP over the flattened views, through the gymnax
adapter). Ours: `baselines.train_and_evaluate_rl` on the same rooms, view size, start bound and
episode limit, with PPO and rejax's schedule (envs, rollout length, epochs, minibatches,
learning rate, gamma, entropy weight) and at least rejax's frame count (whole updates), once
per network of ``--nets``: our TD-A3C network (a small ResNet over the two views) and
``pixel_mlp``, rejax's network (two tanh MLPs over the flattened pixels) in our trainer, which
splits a gap into the trainer's part (rejax vs ours on one network) and the network's part
(ours on the two networks). The trained policies, sampling from their
action distributions as rejax's `make_act` does, and the random walk then run on the same
episodes of the adapter's world (one reset key, `rollouts.run_episodes`), so the tables differ
only in the policies. Printed: SR, SPL, collisions, path length, train wall time and frames/s.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import jax
import ml_collections

from experiments import gymnax_ppo
from neonav_jax import rollouts
from neonav_jax.config import apply_overrides, load_config
from neonav_jax.options import decode
from neonav_jax.train.actor_critic import baselines, rl

__all__ = ["our_config", "run", "main"]

ROOT = Path(__file__).resolve().parents[1]


#: The row name of our trainer over each network of ``--nets``.
NET_NAMES = {"td_a3c": "ppo (ours, TD-A3C net)", "pixel_mlp": "ppo (ours, rejax's MLP)"}


def our_config(args: argparse.Namespace, frames: int, net: str = "td_a3c"):
    """The TD-A3C baseline config on the adapter's task with rejax's PPO settings; ``net``
    "pixel_mlp" swaps the network for rejax's (`models.baselines.PixelMLP`, its widths)."""
    per_update = args.num_envs * args.num_steps
    updates = -(-frames // per_update)
    rooms = tuple(args.room_types.split(",")) if args.room_types else ()
    over = [
        f"env.image_size={args.image_size}",
        f"data.room_types={rooms!r}",
        f"data.max_scenes_per_type={args.scenes_per_type}",
        f"data.train_split={args.split}",
        f"env_params.max_steps={args.max_steps}",
        f"env_params.max_start_distance={args.max_start_distance}",
        f"eval.max_steps={args.max_steps}",
        "model.backbone_kwargs.width=8",
        "model.backbone_kwargs.stage_sizes=(1,1,1,1)",
        "model.backbone_kwargs.stem_width=8",
        f"model.kwargs.hidden_dim={args.hidden}",
        "rl.algorithm=ppo",
        f"rl.rollout_length={args.num_steps}",
        f"rl.num_epochs={args.epochs}",
        f"rl.num_minibatches={args.minibatches}",
        f"rl.gamma={args.gamma}",
        f"rl.ent_coef={args.ent_coef}",
        f"optimizer.learning_rate={args.lr}",
        f"num_envs={args.num_envs}",
        f"total_steps={updates}",
        f"steps_per_chunk={min(10, updates)}",
        f"checkpoint_every={updates}",
        f"seed={args.seed}",
        "eval_every=0",
        "tensorboard=False",
        f"eval.episodes={args.episodes}",
        f"eval.train_episodes={args.episodes}",
    ]
    cfg = apply_overrides(load_config(ROOT / "experiments/configs/baselines/td_a3c.py"), over)
    if net == "pixel_mlp":
        cfg.model.variant = net
        cfg.model.kwargs = ml_collections.ConfigDict(dict(hidden_dim=args.hidden, num_layers=2))
    elif net != "td_a3c":
        raise ValueError(f"--nets: unknown network {net!r}; choose from {sorted(NET_NAMES)}")
    if updates % cfg.steps_per_chunk:  # whole chunks
        cfg = apply_overrides(cfg, ["steps_per_chunk=1"])
    return cfg


def _ours(args, frames: int, workdir: Path, net: str):
    """Train ours; ``(policy, frames, seconds)`` (seconds: training and its final evaluation,
    compilation included, as rejax's figure)."""
    cfg = our_config(args, frames, net)
    shutil.rmtree(workdir, ignore_errors=True)  # a fresh run, so that its time is a run's
    t0 = time.perf_counter()
    baselines.train_and_evaluate_rl(cfg, workdir)
    seconds = time.perf_counter() - t0
    policy, _ = rl.restore_policy(decode(cfg), workdir)
    return policy, cfg.total_steps * cfg.num_envs * cfg.rl.rollout_length, seconds


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Train both, evaluate all three on the same episodes; returns the numbers printed."""
    rejax = gymnax_ppo.train_and_evaluate(args)
    rejax_frames, rejax_s = int(rejax.train_state.global_step), rejax.seconds
    tables = dict(rejax.tables)
    nav, nav_params = rejax.env.nav, rejax.env.nav_params(rejax.params)
    frames, seconds = {"ppo (rejax)": rejax_frames}, {"ppo (rejax)": rejax_s}
    for net in args.nets.split(","):
        name = NET_NAMES.get(net, net)
        workdir = Path(args.workdir) / net
        policy, frames[name], seconds[name] = _ours(args, rejax_frames, workdir, net)
        records = rl.run_policy(
            rl.WithRoomType(nav), nav_params, policy, jax.random.key(args.seed + 1),
            args.episodes, nav_params.max_steps,
        )  # fmt: skip
        tables[name] = rollouts.summary_tables(records, nav.bank)
    rows = {}
    for name, t in tables.items():
        o = t["overall"]
        rows[name] = {
            "sr": o["sr"],
            "spl": o["spl"],
            "collision_rate": o["collision_rate"],
            "path_length": o["path_length"],
            "frames": frames.get(name, 0),
            "train_seconds": seconds.get(name),
            "frames_per_s": frames[name] / seconds[name] if name in seconds else None,
        }
    return {
        "task": {
            "rooms": list(nav.bank.scene_names),
            "image_size": args.image_size,
            "max_start_distance": args.max_start_distance,
            "max_steps": args.max_steps,
            "episodes": args.episodes,
            "seed": args.seed,
        },
        "device": jax.devices()[0].device_kind,
        "policies": rows,
        "rejax": gymnax_ppo.summary(args, rejax),  # what `experiments.gymnax_ppo` prints
    }


def markdown(r: dict) -> str:
    lines = [
        "| policy | SR % | SPL % | collision % | path length | frames | train s | frames/s |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, p in r["policies"].items():
        t = "-" if p["train_seconds"] is None else f"{p['train_seconds']:.0f}"
        fps = "-" if p["frames_per_s"] is None else f"{p['frames_per_s']:,.0f}"
        lines.append(
            f"| {name} | {100 * p['sr']:.1f} | {100 * p['spl']:.1f} | "
            f"{100 * p['collision_rate']:.1f} | {p['path_length']:.2f} | {p['frames']:,} | "
            f"{t} | {fps} |"
        )
    return "\n".join(lines)


def _nets(text: str) -> str:
    """``--nets``, checked before anything trains (argparse prints the message, exit 2)."""
    bad = [n for n in text.split(",") if n not in NET_NAMES]
    if bad or not text:
        raise argparse.ArgumentTypeError(
            f"unknown network(s) {bad or [text]}; choose from {sorted(NET_NAMES)}"
        )
    return text


def parser() -> argparse.ArgumentParser:
    p = gymnax_ppo.parser()
    p.prog, p.description = "python -m experiments.peer_ppo", __doc__
    p.set_defaults(scenes_per_type=2, max_start_distance=6, max_steps=40, timesteps=307_200)
    p.add_argument(
        "--nets",
        default="td_a3c,pixel_mlp",
        type=_nets,
        help=f"our trainer's networks, comma-separated, of {list(NET_NAMES)}",
    )
    p.add_argument("--workdir", default="runs/peer_ppo", help="our runs' folder (one per net)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    r = run(args)
    t = r["task"]
    print(
        f"\n{', '.join(t['rooms'])}: {t['image_size']}x{t['image_size']} views, starts <= "
        f"{t['max_start_distance']} actions from the goal, at most {t['max_steps']} steps; "
        f"the same {t['episodes']} episodes for every policy ({r['device']}; train seconds "
        "include compilation and, for ours, its own final evaluation):\n"
    )
    print(markdown(r))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(r, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
