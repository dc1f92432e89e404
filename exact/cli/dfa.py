"""``exact-perception dfa FORMULA``: the minimal DFA of an LTLf task (and secret), as a table, dot text or JSON."""

from __future__ import annotations

import argparse
from collections.abc import Iterable

from ..io.write import automaton_to_dict, dumps
from ..logic.dfa import DFA, to_dot
from ..logic.ltlf import task_secret_dfa
from .options import Subparsers


def register(sub: Subparsers) -> None:
    p = sub.add_parser(
        "dfa",
        help="the minimal DFA of an LTLf formula (docs/ltlf.md)",
        description="Translate an LTLf task formula (and a secret formula) to its complete, minimal "
        "DFA over 2^AP and print its states, guards, final (F) and secret (F_sec) states.",
    )
    p.add_argument("formula", help="LTLf task formula, e.g. '(!tau -> F a) & (tau -> F p)'")
    p.add_argument("--secret", metavar="FORMULA", help="LTLf secret formula: F_sec = the states where it holds")
    p.add_argument(
        "--propositions",
        metavar="P,Q,...",
        help="comma-separated AP the formulas must stay within (default: the propositions they use)",
    )
    output = p.add_mutually_exclusive_group()
    output.add_argument("--dot", action="store_true", help="print Graphviz dot text")
    output.add_argument("--json", action="store_true", help="print the 'automaton' object of a model file")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    propositions = None
    if args.propositions is not None:
        propositions = tuple(p.strip() for p in args.propositions.split(",") if p.strip())
    dfa = task_secret_dfa(args.formula, args.secret, propositions)
    if args.dot:
        print(to_dot(dfa), end="")
    elif args.json:
        print(dumps(automaton_to_dict(dfa)), end="")
    else:
        print(dfa_table(dfa, args.formula, args.secret))
    return 0


def dfa_table(dfa: DFA, task: str, secret: str | None) -> str:
    """The DFA as text: what it translates, AP, states, F, F_sec, then one line per edge."""

    def names(states: Iterable[str]) -> str:
        return ", ".join(q for q in dfa.states if q in states) or "(none)"

    width = max(len(q) for q in dfa.states)
    lines = [
        f"task         {task}",
        *([f"secret       {secret}"] if secret is not None else []),
        f"AP           {', '.join(dfa.propositions or ()) or '(none)'}",
        f"states       {dfa.n_states}: {', '.join(dfa.states)} (initial {dfa.initial})",
        f"F            {names(dfa.final)}   (the task holds)",
        f"F_sec        {names(dfa.secret)}" + ("   (the secret holds)" if secret is not None else ""),
        "transitions",
    ]
    for q in dfa.states:
        for guard, target in dfa.transitions[q]:
            lines.append(f"  {q:<{width}} -> {target:<{width}}  on  {guard}")
    return "\n".join(lines)
