"""``exact-perception import FILE``: a PRISM or DRN POMDP (through stormpy) or a Cassandra ``.pomdp`` file, with an
LTLf task and secret, written as our JSON model file (docs/real-models.md, docs/model-format.md)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..io.write import dumps, problem_to_dict
from .options import Subparsers, UsageError, add_import_options
from .problems import imported_problem

#: File suffix -> kind of model.
SUFFIXES = {".prism": "prism", ".pm": "prism", ".nm": "prism", ".drn": "drn", ".pomdp": "pomdp", ".jani": "jani"}


def register(sub: Subparsers) -> None:
    p = sub.add_parser("import", help="convert a PRISM / DRN / Cassandra .pomdp model to a JSON model file")
    p.add_argument(
        "file", type=Path, help="the model (.prism/.pm/.nm, .drn, .pomdp; .jani is refused: Storm has no JANI POMDPs)"
    )
    add_import_options(p, sources=False)
    p.add_argument("--task", required=True, metavar="FORMULA", help="LTLf task formula (docs/ltlf.md)")
    p.add_argument("--secret", metavar="FORMULA", help="LTLf secret formula")
    p.add_argument("--out", type=Path, required=True, help="the JSON model file to write")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    kind = SUFFIXES.get(args.file.suffix.lower())
    if kind is None:
        raise UsageError(f"{args.file}: unknown kind of model file (suffixes: {', '.join(SUFFIXES)})")
    problem = imported_problem(args.file, kind, args)
    model, dfa = problem.model, problem.dfa
    if model is None or dfa is None:  # an import keeps both; a problem without them has nothing to write
        raise UsageError(f"{args.file}: the imported problem keeps no labeled POMDP and DFA to write")
    data = problem_to_dict(
        model,
        dfa,
        name=problem.name,
        description=problem.description,
        convention=problem.convention,
        initial_observation=problem.initial_observation,
        defaults={"horizon": problem.horizon, "memory": problem.memory},
    )
    args.out.write_text(dumps(data), encoding="utf-8")
    print(
        f"wrote {args.out}: {model.n_states} states, {model.n_actions} actions, "
        f"{model.n_observations} observations, {problem.product.n_states} product states "
        f"({problem.convention.value}"
        + (f", initial observation {problem.initial_observation}" if problem.initial_observation else "")
        + ("" if model.exact is not None else f"; not exact: {problem.exact_missing}")
        + ")"
    )
    return 0
