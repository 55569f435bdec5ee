"""Evaluate a trained run: tables per room type and per target, and a strip of episodes.

    python -m experiments.evaluate --workdir W [--checkpoint N] [--split test] [--episodes N]
        [--max-steps 100|1000] [--strip 4] [--probes] [--video N [--video-format mp4|gif]]
    python -m experiments.evaluate --workdir W --episodes-file experiments/episodes/test.json

Writes `W/eval/<split>-<step>-<max_steps>/tables.{md,json}`, `episodes.json` and `strip.png`
(first-person frames beside the top-down path, like the paper's Figure 13). `--probes` also
runs the learner with the goal view shuffled across episodes and with the previous action
hidden, on the same episodes (`probes.md`: does the policy use its goal?). `--video N` also
writes N episodes as videos in `videos/` there (`episode-00.mp4`, ..., and `index.json`):
first-person view, goal view and the top-down map with the path, side by side, with the step
and the action in the frame (`neonav_jax.evaluation.video`; MP4 needs imageio-ffmpeg, GIF
only Pillow).

`--episodes-file FILE` scores the run on exactly the episodes of an episode file
(`neonav_jax.env.episodes`; experiments/episodes/ holds the default evaluation's, and its
README the command that remakes them), on the file's split, into a folder named as above
with `-episodes-<file stem>` appended. The committed files are the seeded draw, so their
tables equal the plain ones. A malformed file, or one made for other env settings, exits
with status 2 and one line.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from neonav_jax.cli import Parser


def main(argv: list[str] | None = None) -> int:
    p = Parser(prog="python -m experiments.evaluate", description=__doc__)
    p.add_argument("--workdir", required=True)
    p.add_argument("--checkpoint", type=int, default=None, help="step (default: latest)")
    p.add_argument(
        "--split",
        default=None,
        choices=("train", "test", "all", "fit", "val"),
        help="default: test (with --episodes-file: the file's)",
    )
    p.add_argument("--episodes", type=int, default=None, help="default: config.eval.episodes")
    p.add_argument(
        "--episodes-file",
        default=None,
        help="run exactly these episodes (an episode file, e.g. experiments/episodes/test.json)",
    )
    p.add_argument("--max-steps", type=int, default=None, help="default: config.eval.max_steps")
    p.add_argument("--strip", type=int, default=4, help="episodes drawn in strip.png (0: none)")
    p.add_argument("--probes", action="store_true", help="goal-shuffle / no-prev-action rows")
    p.add_argument(
        "--greedy",
        action="store_true",
        help="take the argmax action (default: the run's config.eval.greedy; sampling in "
        "default.py); the tables go to a folder ending in -greedy",
    )
    p.add_argument("--video", type=int, default=0, help="episodes written as videos (0: none)")
    p.add_argument("--video-format", default="mp4", choices=["mp4", "gif"])
    p.add_argument("--video-fps", type=float, default=4.0)
    args = p.parse_args(argv)
    if args.video < 0:
        p.error(f"--video must be >= 0; got {args.video}")
    if args.episodes is not None and args.episodes_file is not None:
        p.error("--episodes and --episodes-file: give one (the file says how many)")

    from neonav_jax.env.episodes import EpisodeFileError, read

    split = args.split or "test"
    if args.episodes_file is not None:  # its form, before any run folder is read
        try:
            split = read(args.episodes_file).split
        except EpisodeFileError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2

    from neonav_jax.config import ConfigError
    from neonav_jax.tables.encoder import EncoderError
    from neonav_jax.train.cache import enable_compilation_cache
    from neonav_jax.train.checkpoint import CheckpointError
    from neonav_jax.train.export import PolicyError
    from neonav_jax.trainers import evaluate_workdir

    enable_compilation_cache()
    try:
        given = ("checkpoint", "split", "episodes", "max_steps", "strip", "probes", "episodes_file")
        greedy = True if args.greedy else None  # the flag only forces greedy; else the run's
        out = evaluate_workdir(
            Path(args.workdir), greedy=greedy, **{k: getattr(args, k) for k in given}
        )
        videos = []
        if args.video:
            from neonav_jax.trainers import workdir_videos

            videos = workdir_videos(
                Path(args.workdir),
                args.video,
                checkpoint=args.checkpoint,
                split=split,
                max_steps=args.max_steps,
                out_dir=out / "videos",
                fmt=args.video_format,
                fps=args.video_fps,
            )
    except (
        CheckpointError,
        ConfigError,
        FileNotFoundError,
        EncoderError,
        PolicyError,
        EpisodeFileError,
    ) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    result = {"wrote": str(out)}
    if videos:
        result["videos"] = [str(v) for v in videos]
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
