"""Command line: ``exact-perception <command>`` (also ``python -m exact``).

The CLI package is the only place that parses arguments, prints, draws progress bars and writes files; it composes
the library. One module a subcommand, each with ``register(subparsers)`` and ``run(args) -> int``; shared options
and helpers live in :mod:`exact.cli.common`.
"""

from __future__ import annotations

import argparse
import sys

from ..errors import ExactError
from . import evaluate, optimize

COMMANDS = [evaluate, optimize]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="exact-perception",
        description="Exact evaluation and optimisation of H(Z_T|Y) - alpha*P(W_T=1) for finite-state controllers.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for command in COMMANDS:
        command.register(sub)
    return parser


def run(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.handler(args)


def main(argv: list[str] | None = None) -> int:
    try:
        return run(argv)
    except ExactError as err:
        print(f"exact-perception: error: {err}", file=sys.stderr)
        return 2
