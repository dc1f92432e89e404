"""Command line: ``exact-perception <command>`` (also ``python -m exact``).

The CLI package is the only place that parses arguments, prints, draws progress bars and writes files; it composes
the library. One module a subcommand, each with ``register(subparsers)`` and ``run(args) -> int``, and no subcommand
imports another. What they share lives in :mod:`exact.cli.options` (the options and their parsing),
:mod:`exact.cli.problems` (the problem and the settings), :mod:`exact.cli.engine_options` (the engine, its budgets
and the cluster), :mod:`exact.cli.output` (tables, files, progress) and :mod:`exact.cli.bounded` (the certified
interval of evaluate and optimize).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import sys
import traceback
import warnings
from typing import TextIO

from ..errors import EnumerationTooLarge, ExactError, InvalidArgument, InvalidModelFile

#: Subcommand modules, in the order ``--help`` lists them. A module in this list whose file does not exist (yet) is
#: skipped; one that exists but fails to import raises, as it should.
COMMAND_MODULES = ("evaluate", "optimize", "optimum", "front", "reproduce", "export", "crosscheck", "dfa", "importer")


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


def _show_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: TextIO | None = None,
    line: str | None = None,
) -> None:
    print(f"exact-perception: warning: {message}", file=sys.stderr)


#: The library's argument names and the options that set them: an :class:`InvalidArgument` about one of them is
#: reported with its option, since library messages do not know about the command line.
ARGUMENT_OPTIONS = {
    "horizon": "--horizon",
    "alpha": "--alpha",
    "memory length K": "--memory",
    "theta": "--theta",
    "step": "--step",
    "iterations": "--iterations",
    "samples": "--samples",
    "digits": "--digits",
    "gtol": "--gtol",
    "entropy_unit": "--entropy-unit",
    "rng": "--seed",
    "option step": "--step",
    "option maxiter": "--iterations",
    "option gtol": "--gtol",
    "starts": "--starts",
    "seed": "--seed",
    "method": "--method",
    "engine": "--engine",
}
#: The line printed under the traceback of an error that is not one of the package's refusals.
REPORT = (
    "exact-perception: internal error (a bug, not a problem with your input): please report it with the "
    "command line and the traceback above"
)


def error_message(err: Exception) -> str:
    """The message of a refusal, with the command-line option of the library argument it names, or the options
    that lift a size budget."""
    text = str(err)
    if isinstance(err, EnumerationTooLarge):  # the library names its arguments; here they are flags
        return (
            f"{text} (on the command line: --max-nodes N and --max-memory SIZE for the merged engine, "
            "--max-sequences N for the tree engine, --force to lift them all; --gradient sampled for the sampled "
            "estimators)"
        )
    if isinstance(err, InvalidModelFile) and ": undefined constant" in text:
        name = text.split(": undefined constant", 1)[1].split(":")[0].split()[-1].rstrip(",")
        return f"{text} (on the command line: --constants {name}=...)"
    if isinstance(err, InvalidArgument):
        for argument, option in ARGUMENT_OPTIONS.items():
            if text.startswith(argument + " ") or text.startswith(argument + "["):
                return f"{option}: {text}"
    return text


def main(argv: list[str] | None = None) -> int:
    """Run the command line; every refusal of the package (and an unreadable or unwritable path) prints
    ``exact-perception: error: ...`` and returns 2; any other exception is a bug: its traceback is printed with
    :data:`REPORT`, and 1 is returned."""
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _show_warning  # library warnings (e.g. an import's) as one plain line
            return run(argv)
    except ExactError as err:
        print(f"exact-perception: error: {error_message(err)}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader (e.g. `| head`) went away: not an error of ours
        sys.stderr = open(os.devnull, "w")
        return 0
    except OSError as err:  # the file system refused (full disk, permissions): the environment, not a bug
        where = f": {err.filename}" if err.filename else ""
        print(f"exact-perception: error: {err.strerror or err}{where}", file=sys.stderr)
        return 2
    except MemoryError:
        print(
            "exact-perception: error: out of memory (lower --horizon or --memory, or the size budgets "
            "--max-nodes / --max-memory / --max-sequences)",
            file=sys.stderr,
        )
        return 2
    except Exception:
        traceback.print_exc()
        print(REPORT, file=sys.stderr)
        return 1
