"""Export a trained imitation run as a shipped policy folder (config, final parameters in a
versioned file, the frozen encoder, the final tables; no optimizer state):

    python -m experiments.export --workdir runs/default --out experiments/pretrained/default
    python -m experiments.evaluate --workdir experiments/pretrained/default   # no training
"""

from __future__ import annotations

import sys
from pathlib import Path

from experiments.cli import Parser


def main(argv: list[str] | None = None) -> int:
    p = Parser(prog="python -m experiments.export", description=__doc__)
    p.add_argument(
        "--workdir", required=True, help="a training workdir (make train's: runs/default)"
    )
    p.add_argument("--out", required=True, help="the folder to write")
    p.add_argument("--checkpoint", type=int, default=None, help="step (default: latest)")
    args = p.parse_args(argv)

    from neonav_jax.train.checkpoint import CheckpointError
    from neonav_jax.train.export import PolicyError, export_policy

    try:
        out = export_policy(Path(args.workdir), Path(args.out), args.checkpoint)
    except (CheckpointError, FileNotFoundError, PolicyError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    size = sum(f.stat().st_size for f in out.iterdir()) / 2**20
    print(f"wrote {out} ({size:.1f} MiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
