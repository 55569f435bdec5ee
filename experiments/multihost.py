"""The multi-host flags that `experiments.train` and `experiments.sweep` share.

One process per host, all with the same command; `--distributed` calls
`jax.distributed.initialize()` (through `neonav_jax.train.parallel.initialize_distributed`)
before any JAX computation. Kept apart from the library so that `--help` imports no jax.
"""

from __future__ import annotations

import argparse
import sys


def add_args(parser: argparse.ArgumentParser) -> None:
    multi = parser.add_argument_group(
        "multi-host", "one process per host, all with the same command (jax.distributed)"
    )
    multi.add_argument(
        "--distributed", action="store_true", help="call jax.distributed.initialize() first"
    )
    multi.add_argument("--coordinator", help="host:port of process 0 (not under Slurm/MPI)")
    multi.add_argument("--num-processes", type=int, help="number of processes (hosts)")
    multi.add_argument("--process-id", type=int, help="this process's index, 0 .. N-1")


def initialize(args: argparse.Namespace) -> int:
    """0 when done (or not asked for); 2 after printing what is wrong with the flags."""
    if not args.distributed:
        return 0
    from neonav_jax.train import parallel

    try:
        parallel.initialize_distributed(args.coordinator, args.num_processes, args.process_id)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0
