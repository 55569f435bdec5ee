"""What every command line of the project shares, below every layer: argparse with a usage
error on one line (a bad flag is one line and status 2, like every other bad input)."""

from __future__ import annotations

import argparse

__all__ = ["Parser"]


class Parser(argparse.ArgumentParser):
    """argparse with a usage error on one line (the usage itself is one ``--help`` away) and
    the description printed as written (the commands' module docstrings)."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message):
        self.exit(2, f"error: {message} (see {self.prog} --help)\n")
