"""Fuzz surfaces of the logic: LTLf formulas (with a secret and propositions) and DFA guards."""

from __future__ import annotations

import itertools
import random

from ._fuzz_base import WrongResult, refusal

PROPOSITIONS = ("a", "b", "c", "p", "tau")
#: The connectives and constants formulas and guards share (parentheses twice, so they are drawn often).
CONNECTIVES = ("!", "~", "&", "|", "->", "<->", "(", ")", "(", ")", "true", "false")
FORMULA_TOKENS = PROPOSITIONS + (
    "X",
    "WX",
    "F",
    "G",
    "U",
    "R",
    *CONNECTIVES,
    "Fa",
    "Xb",
    "$",
    "\u00e9",
    "q",
    "1a",
    "_x",
)
GUARD_TOKENS = (
    "p",
    "q",
    "r",
    "tau",
    *CONNECTIVES,
    "x",
    "$",
    "-",
    ">",
    "<",
)


def generate_formula(rng: random.Random) -> tuple[str, str | None, tuple[str, ...] | None]:
    kind = rng.randrange(6)
    if kind <= 2:
        text = " ".join(rng.choice(FORMULA_TOKENS) for _ in range(rng.randint(1, 25)))
    elif kind == 3:  # a valid formula, mutated
        text = rng.choice(
            (
                "(!tau -> F a) & (tau -> F p)",
                "G (a -> X b)",
                "a U b U c",
                "F a & F b & F c",
                "WX false | X (a R b)",
                "a <-> b <-> c",
            )
        )
        at = rng.randrange(len(text) + 1)
        text = text[:at] + rng.choice(FORMULA_TOKENS) + " " + text[at:]
    elif kind == 4:  # long chains
        n = rng.choice((5, 20, 99, 101, 500))
        op = rng.choice(("X ", "! ", "F ", "G ", "WX "))
        text = (
            op * n + "a"
            if rng.random() < 0.5
            else f" {rng.choice(('&', '|', 'U', '<->', '->'))} ".join(rng.choice(PROPOSITIONS) for _ in range(n))
        )
    else:  # many propositions
        n = rng.randint(5, 14)
        op = rng.choice((" & ", " | ", " U ", " <-> "))
        text = op.join(f"{rng.choice(('F ', 'G F ', 'X ', ''))}p{i}" for i in range(n))
    secret = rng.choice((None, None, "tau", "F p", "a U", "G !a"))
    propositions = rng.choice((None, PROPOSITIONS, ("a",), ()))
    return text, secret, propositions


def check_formula(item: tuple[str, str | None, tuple[str, ...] | None]) -> str:
    from ..logic.ltlf import satisfies, task_secret_dfa

    text, secret, propositions = item

    def run() -> str:
        dfa = task_secret_dfa(text, secret, propositions)
        rng = random.Random(len(text))
        ap = dfa.propositions or ()
        for _ in range(6):  # the DFA agrees with the direct semantics on a few traces
            trace = [frozenset(p for p in ap if rng.random() < 0.5) for _ in range(rng.randint(1, 4))]
            q = dfa.states[dfa.run(trace)]
            if (q in dfa.final) != satisfies(text, trace) or (
                secret is not None and (q in dfa.secret) != satisfies(secret, trace)
            ):
                raise WrongResult(f"the DFA of {text!r} disagrees with the semantics on {trace}")
        return "accepted"

    return refusal(run)


def generate_guard(rng: random.Random) -> str:
    kind = rng.randrange(5)
    if kind <= 2:
        return " ".join(rng.choice(GUARD_TOKENS) for _ in range(rng.randint(1, 25)))
    if kind == 3:
        n = rng.choice((10, 99, 165, 990))
        return rng.choice(("(" * n + "p" + ")" * n, "!" * n + "p", "p -> " * n + "q", "p & " * n + "q"))
    n = rng.randint(2, 18)
    return rng.choice((" <-> ", " -> ", " | ", " & ")).join(f"{rng.choice(('', '!'))}p{i}" for i in range(n))


def check_guard(text: str) -> str:
    from ..logic.dfa import DFA
    from ..logic.guards import compile_guard, parse_guard

    def run() -> str:
        dfa = DFA(
            states=("yes", "no"),
            initial="yes",
            transitions={"yes": [(text, "yes"), (f"!({text})", "no")], "no": [("true", "no")]},
            final=frozenset(),
            secret=frozenset(),
        )
        props = dfa.propositions or ()
        guard = compile_guard(text)
        labels = (frozenset(c) for k in range(len(props) + 1) for c in itertools.combinations(props, k))
        expression = parse_guard(text) if len(props) <= 4 else None
        for label in itertools.islice(labels, 64):
            holds = dfa.step(0, label) == 0
            if holds != guard.holds(label):
                raise WrongResult(f"guard {text!r}: the DFA and the guard disagree on {set(label)}")
            if expression is not None:
                import sympy

                value = expression.subs({sympy.Symbol(p): (p in label) for p in props})
                if bool(value) != holds:
                    raise WrongResult(f"guard {text!r}: sympy says {value} on {set(label)}")
        return "accepted"

    return refusal(run)
