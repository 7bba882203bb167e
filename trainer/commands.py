"""The trainer's subcommands of `binsight`, registered by generator/cli.py."""

from __future__ import annotations

import argparse
from collections.abc import Callable


def register(sub: argparse._SubParsersAction, common: Callable[[argparse.ArgumentParser], None]) -> None:
    """Adds `train` and `export` (and later `validate`) to the `binsight` parser."""
