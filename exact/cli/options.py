"""The command line's options: the adders shared by the subcommands, and the parsing of what they give (sizes, the
theta file); :class:`UsageError` for a wrong one."""

from __future__ import annotations

import argparse
import json
import stat
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from model_export.checks import ARITHMETICS

from .._validation import parameter_array, shown
from ..engines.graph.budgets import DEFAULT_MAX_NODES
from ..engines.options import ENGINES
from ..engines.percall import OBSERVERS
from ..engines.rational import RATIONAL_MAX_NODES
from ..engines.tree import DEFAULT_MAX_SEQUENCES
from ..errors import ExactError
from ..examples import EXAMPLES
from ..examples.uav_ground_robot import GOALS, SEMANTICS

#: The ``add_subparsers`` object each subcommand's ``register`` adds its parser to.
Subparsers = argparse._SubParsersAction


class UsageError(ExactError):
    """A command-line argument is wrong."""


def add_problem_options(p: argparse.ArgumentParser) -> None:
    """--example/--goals/--semantics or --model, optionally --task/--secret, the controller and objective settings,
    the engine and its size budgets, --json and --out."""
    _add_source_options(p)
    _add_controller_options(p)
    _add_budget_options(p)
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.add_argument("--out", type=Path, help="directory to write results into")


def _add_source_options(p: argparse.ArgumentParser) -> None:
    """The problem: a built-in example, a JSON model file or a model of another tool, and LTLf formulas."""
    src = p.add_argument_group("problem (a built-in example, or a JSON model file)")
    src.add_argument("--example", choices=sorted(EXAMPLES), help="built-in example (default: uav-ground-robot)")
    src.add_argument("--goals", choices=sorted(GOALS), help="example goal setting (default: overlapping)")
    src.add_argument("--semantics", choices=SEMANTICS, help="example semantics (default: paper)")
    src.add_argument("--model", type=Path, help="JSON model file (docs/model-format.md)")
    add_import_options(src)
    src.add_argument(
        "--task",
        metavar="FORMULA",
        help="LTLf task formula in place of the problem's DFA (docs/ltlf.md), e.g. '(!tau -> F a) & "
        "(tau -> F p)'; with the example, paper semantics only",
    )
    src.add_argument("--secret", metavar="FORMULA", help="LTLf secret formula (with --task), e.g. 'tau'")


def _add_controller_options(p: argparse.ArgumentParser) -> None:
    """Horizon, memory, objective, theta, engine, observer, controller and a fixed policy."""
    p.add_argument("--horizon", type=int, help="horizon T (default: the problem's, 5 for the example)")
    p.add_argument("--memory", type=int, help="controller memory K (last K observations; default 2)")
    p.add_argument("--alpha", type=float, help="weight of P(W_T=1) in the objective (default 1)")
    p.add_argument("--entropy-unit", choices=("bits", "nats"), default="bits", help="unit of H in the objective")
    p.add_argument("--theta", type=Path, help="parameter array (.npy or .json nested list); default 0 (uniform)")
    p.add_argument(
        "--engine",
        choices=ENGINES,
        help="exact engine: merged prefixes (default, fast), the tree of sequences (the oracle), or "
        "per-call / per-call-tree (recomputed at each theta; the default, and the only ones, where "
        "the observer's beliefs depend on theta: --observer observations, --controller state)",
    )
    p.add_argument(
        "--observer",
        choices=OBSERVERS,
        help="what the observer sees (default: the problem's, observations+actions as in the paper)",
    )
    p.add_argument(
        "--controller",
        choices=("observations", "state"),
        help="the controller: the last K observations (softmax), or a softmax policy on the product "
        "state (default: the problem's)",
    )
    p.add_argument(
        "--policy",
        type=Path,
        metavar="FILE.json",
        help='a fixed policy by names, {"memory or state name": {"action": probability}} '
        "(docs/model-format.md); replaces --theta",
    )


def _add_budget_options(p: argparse.ArgumentParser) -> None:
    """The size budgets of the engines, and --force to lift them."""
    p.add_argument(
        "--max-sequences",
        type=int,
        default=DEFAULT_MAX_SEQUENCES,
        help=f"tree engine: refuse enumerations larger than this (default {DEFAULT_MAX_SEQUENCES:,})",
    )
    p.add_argument(
        "--max-nodes",
        type=int,
        help=f"merged engine: refuse graphs larger than this (default {DEFAULT_MAX_NODES:,}; "
        f"{RATIONAL_MAX_NODES:,} for the rational engine of evaluate --exact)",
    )
    p.add_argument(
        "--max-memory",
        type=memory_size,
        metavar="SIZE",
        help="merged engine: refuse graphs projected to need more memory than this, e.g. 8GB or 500MB "
        "(default: half the memory available when the build starts)",
    )
    p.add_argument(
        "--force", action="store_true", help="lift the size budgets (--max-nodes, --max-memory, --max-sequences)"
    )


def add_import_options(group: argparse._ActionsContainer, *, sources: bool = True) -> None:
    """--prism / --pomdp (a model of another tool, docs/real-models.md; with ``sources``) and --constants, --label."""
    if sources:
        group.add_argument(
            "--prism", type=Path, metavar="FILE", help="PRISM POMDP, read through stormpy (needs --task)"
        )
        group.add_argument("--pomdp", type=Path, metavar="FILE", help="Cassandra .pomdp file (needs --task)")
    group.add_argument("--constants", metavar="N=3,...", help="values of the PRISM program's undefined constants")
    group.add_argument(
        "--label",
        action="append",
        default=[],
        metavar="NAME=EXPR",
        help="a proposition: a PRISM expression over the state variables, or for .pomdp a "
        "comma-separated list of states (repeatable)",
    )


def add_arithmetic_option(p: argparse.ArgumentParser) -> None:
    """--arithmetic: exact rationals, floats, or exact where the numbers allow it (export and crosscheck)."""
    p.add_argument(
        "--arithmetic",
        choices=ARITHMETICS,
        default="auto",
        help="exact: rational probabilities (needs a rational model and, for a DTMC, a theta whose rows are "
        "constant, e.g. the default 0); float: shortest float reprs; auto (default): exact if possible",
    )


def memory_size(text: str) -> int:
    """``--max-memory``: a number of bytes, optionally with a unit KB, MB, GB or TB (powers of 1024)."""
    units = {"TB": 2**40, "GB": 2**30, "MB": 2**20, "KB": 2**10, "B": 1}
    raw = text.strip().upper()
    unit = next((u for u in units if raw.endswith(u)), "B")
    try:
        value = float(raw[: len(raw) - len(unit)] if raw.endswith(unit) else raw)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a size such as 8GB, 500MB or 1000000; got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"the size must be positive; got {text!r}")
    return int(value * units[unit])


def input_file(path: Path, option: str) -> Path:
    """``path`` checked to be a regular file (not missing, a directory or a FIFO, which would block the read)."""
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise UsageError(f"{option}: no such file {str(path)!r}") from None
    except OSError as err:
        raise UsageError(f"{option}: cannot read {str(path)!r} ({err.strerror or err})") from None
    if not stat.S_ISREG(mode):
        raise UsageError(f"{option}: {str(path)!r} is not a regular file")
    return path


def theta_from_args(args: argparse.Namespace, shape: tuple[int, ...]) -> NDArray[np.float64]:
    """--theta read from a .npy file or a JSON nested list, of the controller's ``shape``; zeros without it."""
    if args.theta is None:
        return np.zeros(shape)
    path = input_file(args.theta, "--theta")
    try:
        raw = np.load(path, allow_pickle=False) if path.suffix == ".npy" else json.loads(path.read_text())
    except (ValueError, OSError, EOFError, RecursionError, UnicodeDecodeError) as err:
        reason = "nested too deeply" if isinstance(err, RecursionError) else shown(str(err))
        raise UsageError(f"--theta: cannot read {str(path)!r} as .npy or a JSON nested list ({reason})") from None
    theta = parameter_array(raw, "theta")
    if theta.shape != tuple(shape):
        raise UsageError(f"--theta: {str(path)!r} has shape {theta.shape}; this controller needs {tuple(shape)}")
    return theta
