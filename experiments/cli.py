"""What the run commands share: `experiments.train` and `experiments.sweep` take the same
flags (``--config``, ``--workdir``, ``--force``, ``--config.<key>=<value>`` overrides, the
multi-host group) and answer bad input the same way (exit status 2 and one line naming the
problem; 3 when training stopped on a non-finite loss).

The trainers are imported only after the flags parse, so ``--help`` compiles nothing (it
does import jax: the config decoding lives in the library, and its package configures jax).
"""

from __future__ import annotations

import sys
from collections.abc import Callable

from experiments import multihost
from neonav_jax.cli import Parser
from neonav_jax.config import ConfigError, apply_overrides, load_config, split_overrides


def parse(prog: str, doc: str, argv: list[str] | None, what: str = "run", add_args=None):
    """``(args, overrides)`` of a run command's command line; `add_args(parser)` adds the
    command's own flags."""
    parser = Parser(prog=prog, description=doc)
    if add_args is not None:
        add_args(parser)
    parser.add_argument("--config", required=True, help=f"{what} config file with get_config()")
    parser.add_argument("--workdir", required=True, help=f"{what} folder (resumed if it exists)")
    parser.add_argument(
        "--force",
        action="store_true",
        help="use a workdir made by another config (its checkpoints are ignored)",
    )
    multihost.add_args(parser)
    args, rest = parser.parse_known_args(argv)
    return args, split_overrides(parser, rest)


def load(args, overrides, check: Callable | None = None):
    """The config file with its overrides, checked by `check`; None after printing what is
    wrong with it."""
    try:
        config = apply_overrides(load_config(args.config), overrides)
        if check is not None:
            config = check(config) or config
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return None
    return config


def run(args, job: Callable[[], object]) -> int:
    """Multi-host set-up, the compilation cache, then `job()`; the exit status."""
    if multihost.initialize(args):
        return 2
    from neonav_jax.tables.encoder import EncoderError
    from neonav_jax.train.cache import enable_compilation_cache, hoist_large_constants
    from neonav_jax.train.checkpoint import CheckpointError
    from neonav_jax.train.loop import NonFiniteError, WorkdirError

    hoist_large_constants()
    enable_compilation_cache()
    try:
        job()
    except (WorkdirError, ConfigError, CheckpointError, EncoderError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except NonFiniteError as e:
        print(f"error: {e}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:  # the loop saves on Ctrl-C; before it (tables, compiling) not
        print(
            "interrupted before the training loop (building tables or compiling): nothing new "
            "to save; rerun the same command to resume from the last checkpoint",
            file=sys.stderr,
        )
        return 130
    return 0
