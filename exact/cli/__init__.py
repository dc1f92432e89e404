"""Command line: ``exact-perception <command>`` (also ``python -m exact``).

The CLI package is the only place that parses arguments, prints, draws progress bars and writes files; it composes
the library. One module a subcommand, each with ``register(subparsers)`` and ``run(args) -> int``; shared options
and helpers live in :mod:`exact.cli.common`.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import sys
import warnings

from ..errors import EnumerationTooLarge, ExactError

#: Subcommand modules, in the order ``--help`` lists them. A module in this list whose file does not exist (yet) is
#: skipped; one that exists but fails to import raises, as it should.
COMMAND_MODULES = ("evaluate", "optimize", "optimum", "front", "reproduce", "export", "crosscheck", "dfa",
                   "importer")


def commands() -> list:
    found = []
    for name in COMMAND_MODULES:
        if importlib.util.find_spec(f"{__name__}.{name}") is not None:
            found.append(importlib.import_module(f"{__name__}.{name}"))
    return found


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="exact-perception",
        description="Exact evaluation and optimisation of H(Z_T|Y) - alpha*P(W_T=1) for finite-state controllers.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for command in commands():
        command.register(sub)
    return parser


def run(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.handler(args)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"exact-perception: warning: {message}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _show_warning  # library warnings (e.g. an import's) as one plain line
            return run(argv)
    except ExactError as err:
        hint = ""
        if isinstance(err, EnumerationTooLarge):  # the library names its arguments; here they are flags
            hint = (" (on the command line: --max-nodes N for the merged engine, --max-sequences N for the tree "
                    "engine, --force to lift both; --gradient sampled for the sampled estimators)")
        print(f"exact-perception: error: {err}{hint}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader (e.g. `| head`) went away: not an error of ours
        sys.stderr = open(os.devnull, "w")
        return 0
