"""Hostile inputs for every surface of the package, and the check of one input (``tools/fuzz.py`` runs thousands
in a process pool; ``tests/testing/test_fuzz.py`` runs a few hundred under hypothesis).

A surface is a pair of functions: ``generate(rng)`` draws one input from a :class:`random.Random` (mutated model
files as text and as dicts, LTLf formulas, DFA guards, engine arguments, theta files, command lines), and
``check(item)`` runs it through the package and returns ``"accepted"`` or ``"refused"``. A refusal is an
:class:`~exact.errors.ExactError` (or, on the command line, exit status 2 with one ``exact-perception: error:``
line, or argparse's usage error); an accepted input is checked too (finite values, sum_y P(y) = 1, P in [0, 1], a
DFA that agrees with the direct LTLf semantics or with sympy on its guard), and a wrong result raises
:class:`WrongResult`. Any other exception escapes: it is a crash.
"""

from __future__ import annotations

import contextlib
import copy
import io as stdio
import itertools
import json
import math
import random
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ExactError


class WrongResult(AssertionError):
    """An accepted input gave a result that fails its check."""


@dataclass(frozen=True)
class Surface:
    name: str
    generate: Callable[[random.Random], Any]
    check: Callable[[Any], str]


# ----------------------------------------------------------------------------------------------------- pools

#: Numbers as they may be written in a model file (JSON text).
NUMBER_TEXTS = (
    "1e999",
    "-0",
    "1e-400",
    "NaN",
    "Infinity",
    "-Infinity",
    "7" * 5000,
    "1" + "0" * 400,
    "0.5000000001",
    "1.0000000001",
    '"\u0661/\u0662"',
    '"\uff11/\uff12"',
    '"1_0/2_0"',
    '"1/0"',
    '" 1/2"',
    "[[[0.5]]]",
    "null",
    "true",
    '"1e-999999"',
    "{}",
    "[]",
    '"0.5"',
    "0.5",
    "1",
    "0",
    '"1/3"',
    "2",
    "-1",
    '"0x1p-1"',
    '"nan"',
    '"inf"',
    '"1/2/3"',
    '"1e5/1e5"',
    "1E-3",
    '"." ',
    "0.25",
)
#: Strings as they may be written in a model file (JSON text).
STRING_TEXTS = (
    '""',
    '" "',
    '"goal "',
    '" goal"',
    '"\\u0000"',
    '"\\ud800"',
    '"X"',
    '"G"',
    '"true"',
    '"U"',
    '"a|b"',
    '"*"',
    '"' + "x" * 1000 + '"',
    '"goal|x"',
    '"\\t"',
    '"q0"',
    '"nominal"',
    '"look"',
    '"tau"',
    '"g"',
    '"F a"',
    '"g &"',
    '"!" ',
    '"(((("',
    '"' + "!" * 500 + 'g"',
    '"exact-perception/2"',
)
#: Python values a dict-shaped model file may hold.
VALUES = (
    None,
    True,
    False,
    0,
    1,
    -1,
    2,
    10**400,
    0.5,
    1 + 1e-10,
    float("nan"),
    float("inf"),
    -0.0,
    "1e999",
    "1e-400",
    "",
    " ",
    "goal ",
    "\x00",
    "\ud800",
    "X",
    "true",
    "1/3",
    "1/0",
    [],
    {},
    [[[[]]]],
    [0.5],
    {"a": 1},
    "nominal",
    "q0",
    "tau",
    "g",
    "*",
    "!g",
    "g & tau",
    "(" * 200 + "g" + ")" * 200,
    "!" * 500 + "g",
)
PROPOSITIONS = ("a", "b", "c", "p", "tau")
FORMULA_TOKENS = PROPOSITIONS + (
    "X",
    "WX",
    "F",
    "G",
    "U",
    "R",
    "!",
    "~",
    "&",
    "|",
    "->",
    "<->",
    "(",
    ")",
    "(",
    ")",
    "true",
    "false",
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
    "!",
    "~",
    "&",
    "|",
    "->",
    "<->",
    "(",
    ")",
    "(",
    ")",
    "true",
    "false",
    "x",
    "$",
    "-",
    ">",
    "<",
)


def _deep_list(depth: int) -> list:
    value: list = []
    for _ in range(depth):
        value = [value]
    return value


# ----------------------------------------------------------------------------------------------------- bases


def doc_example() -> dict:
    """The worked example of docs/model-format.md (look-or-go: 3 states, 2 actions, 3 observations)."""
    rows = {"nominal": {"nominal": 1}, "adversary": {"adversary": 1}, "goal": {"goal": 1}}
    return {
        "format": "exact-perception/1",
        "name": "look-or-go",
        "states": ["nominal", "adversary", "goal"],
        "actions": ["look", "go"],
        "observations": ["green", "red", "none"],
        "propositions": ["tau", "g"],
        "initial": {"nominal": "1/2", "adversary": 0.5},
        "labels": {"adversary": ["tau"], "goal": ["g"]},
        "transitions": {
            "go": {
                "nominal": {"goal": "1/2", "nominal": "1/2"},
                "adversary": {"goal": 0.5, "adversary": 0.5},
                "goal": {"goal": 1},
            },
            "*": rows,
        },
        "emissions": {
            "look": {
                "nominal": {"green": "3/4", "red": "1/4"},
                "adversary": {"green": 0.25, "red": "0.75"},
                "goal": {"none": 1},
            },
            "*": {"nominal": {"none": 1}, "adversary": {"none": 1}, "goal": {"none": 1}},
        },
        "automaton": {
            "states": ["q0", "qn", "qa", "fn", "fa"],
            "initial": "q0",
            "final": ["fn", "fa"],
            "secret": ["qa", "fa"],
            "transitions": {
                "q0": [{"guard": "tau", "to": "qa"}, {"guard": "!tau", "to": "qn"}],
                "qn": [{"labels": [["g"], ["g", "tau"]], "to": "fn"}, {"guard": "!g", "to": "qn"}],
                "qa": [{"guard": "g", "to": "fa"}, {"guard": "!g", "to": "qa"}],
                "fn": [{"guard": "true", "to": "fn"}],
                "fa": [{"guard": "true", "to": "fa"}],
            },
        },
        "convention": "observe-last",
        "defaults": {"horizon": 1, "memory": 1, "alpha": 1, "step": 0.5, "iterations": 200},
    }


def task_example() -> dict:
    """The worked example with its DFA given as LTLf formulas."""
    data = doc_example()
    del data["automaton"]
    data.update(task="F g", secret="tau")
    return data


BASES = (doc_example, task_example)


# ----------------------------------------------------------------------------------------------------- checks


def _check_problem(problem) -> str:
    """Evaluate an accepted problem at T = 1 with K = 1 (both engines) and check the numbers."""
    from ..engines.dispatch import evaluate

    controller = problem.controller(1)
    theta = controller.zero_parameters()
    results = [evaluate(problem.product, controller, theta, 1, engine=engine) for engine in ("merged", "tree")]
    _check_evaluation(results[0])
    if (
        abs(results[0].entropy_nats - results[1].entropy_nats) > 1e-9
        or abs(results[0].success_probability - results[1].success_probability) > 1e-9
    ):
        raise WrongResult(f"the engines disagree: {results[0].to_dict()} vs {results[1].to_dict()}")
    return "accepted"


def _check_evaluation(ev) -> None:
    numbers = [ev.entropy_nats, ev.success_probability, ev.secret_probability, ev.total_probability, ev.objective]
    if (
        not all(math.isfinite(x) for x in numbers)
        or not np.isfinite(ev.entropy_gradient_nats).all()
        or not np.isfinite(ev.success_gradient).all()
    ):
        raise WrongResult(f"a value is not finite: {numbers}")
    if not abs(ev.total_probability - 1) <= 1e-9 or not -1e-12 <= ev.success_probability <= 1 + 1e-12:
        raise WrongResult(f"sum_y P(y) = {ev.total_probability}, P(W) = {ev.success_probability}")


def _refusal(call: Callable[[], str]) -> str:
    try:
        return call()
    except ExactError:
        return "refused"


# ----------------------------------------------------------------------------------------------------- model text


#: Numbers a valid file may hold in place of another (a mutation that keeps many files valid).
BENIGN_NUMBERS = ("0.5", '"1/2"', "1", "0", '"0.50"', "5e-1", '"2/4"')


def generate_model_text(rng: random.Random) -> str:
    text = json.dumps(rng.choice(BASES)(), indent=1)
    if rng.random() < 0.3:  # benign: swap numbers for equal or other valid ones, so that some files stay valid
        spots = _token_spans(text, number=True)
        lo, hi = rng.choice(spots)
        return text[:lo] + rng.choice(BENIGN_NUMBERS) + text[hi:]
    for _ in range(rng.randint(1, 3)):
        text = _mutate_text(rng, text)
    return text


def _mutate_text(rng: random.Random, text: str) -> str:
    kind = rng.randrange(9)
    if kind <= 2:  # a number replaced by a hostile one
        spots = [m for m in _token_spans(text, number=True)]
        if spots:
            lo, hi = rng.choice(spots)
            return text[:lo] + rng.choice(NUMBER_TEXTS) + text[hi:]
    if kind <= 4:  # a string replaced
        spots = [m for m in _token_spans(text, number=False)]
        if spots:
            lo, hi = rng.choice(spots)
            return text[:lo] + rng.choice(STRING_TEXTS) + text[hi:]
    at = rng.randrange(len(text) + 1)
    if kind == 5:
        return text[:at] + text[at + rng.randint(1, 20) :]
    if kind == 6:
        return text[:at] + rng.choice('[]{}",:0123456789.e-/ \\x\u00e9\x00') + text[at:]
    if kind == 7:
        depth = rng.choice((3, 100, 1000, 100_000))
        return (
            text[:at] + "[" * depth + text[at:]
            if rng.random() < 0.5
            else text[:at] + "[" * depth + "]" * depth + text[at:]
        )
    return text[: rng.randrange(len(text) + 1)]  # truncated


def _token_spans(text: str, *, number: bool) -> list[tuple[int, int]]:
    import re

    pattern = r"-?[0-9][0-9.eE+-]*" if number else r'"(?:[^"\\]|\\.)*"'
    return [m.span() for m in re.finditer(pattern, text)]


def check_model_text(text: str) -> str:
    from ..io.model_file import load_problem

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "m.json"
        path.write_text(text, encoding="utf-8", errors="surrogatepass")
        return _refusal(lambda: _check_problem(load_problem(path)))


# ----------------------------------------------------------------------------------------------------- model dict


def generate_model_dict(rng: random.Random) -> dict:
    data = rng.choice(BASES)()
    if rng.random() < 0.2:  # benign: the horizon or memory changed, a row written another way
        data["defaults"][rng.choice(("horizon", "memory"))] = rng.choice((0, 1, 2))
        data["initial"] = rng.choice(({"nominal": "1/2", "adversary": "1/2"}, {"adversary": 1}, {"goal": 1.0}))
        return data
    for _ in range(rng.randint(1, 3)):
        _mutate_tree(rng, data)
    return data


def _mutate_tree(rng: random.Random, data: dict) -> None:
    node: Any = data
    path = []
    while isinstance(node, (dict, list)) and node and (not path or rng.random() < 0.7):
        key = rng.choice(list(node)) if isinstance(node, dict) else rng.randrange(len(node))
        path.append((node, key))
        node = node[key]
    if not path:
        return
    parent, key = path[-1]
    kind = rng.randrange(6)
    if kind == 0 and isinstance(parent, dict):
        del parent[key]
    elif kind == 1 and isinstance(parent, dict):
        parent[rng.choice(("extra", key + " ", key.upper(), "*"))] = copy.copy(parent[key])
    elif kind == 2:
        parent[key] = _deep_list(rng.choice((5, 5000)))
    else:
        parent[key] = copy.deepcopy(rng.choice(VALUES))


def check_model_dict(data: dict) -> str:
    from ..io.model_file import problem_from_dict

    return _refusal(lambda: _check_problem(problem_from_dict(data)))


# ----------------------------------------------------------------------------------------------------- formulas


def generate_formula(rng: random.Random) -> tuple[str, str | None, tuple | None]:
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


def check_formula(item) -> str:
    from ..logic.ltlf import satisfies, task_secret_dfa

    text, secret, propositions = item

    def run() -> str:
        dfa = task_secret_dfa(text, secret, propositions)
        rng = random.Random(len(text))
        ap = dfa.propositions
        for _ in range(6):  # the DFA agrees with the direct semantics on a few traces
            trace = [frozenset(p for p in ap if rng.random() < 0.5) for _ in range(rng.randint(1, 4))]
            q = dfa.states[dfa.run(trace)]
            if (q in dfa.final) != satisfies(text, trace) or (
                secret is not None and (q in dfa.secret) != satisfies(secret, trace)
            ):
                raise WrongResult(f"the DFA of {text!r} disagrees with the semantics on {trace}")
        return "accepted"

    return _refusal(run)


# ----------------------------------------------------------------------------------------------------- guards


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
            final=(),
            secret=(),
        )
        props = dfa.propositions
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

    return _refusal(run)


# ----------------------------------------------------------------------------------------------------- engine args

_HORIZONS = (0, 1, 2, 3, -1, 2.0, 2.5, float("nan"), float("inf"), None, True, "2", 10**400, 100_001, np.int64(2))
_ALPHAS = (1, 0, -3.5, 2.0, "1", float("nan"), float("inf"), 10**400, None, [1], 1j, np.float32(0.5))
_CONVENTIONS = ("observe-last", None, "transition-last", "x", 3)


def generate_engine_arguments(rng: random.Random) -> dict:
    valid = rng.random() < 0.3
    args = {
        "horizon": rng.choice(_HORIZONS[:4] if valid else _HORIZONS),
        "alpha": rng.choice(_ALPHAS[:4] if valid else _ALPHAS),
        "convention": rng.choice(_CONVENTIONS[:2] if valid else _CONVENTIONS),
        "entropy_unit": rng.choice(("bits", "nats") if valid else ("bits", "nats", "BITS", None, 2)),
        "gradient": rng.choice(("true",) if valid else ("true", "biased", "x", None)),
        "engine": rng.choice(("merged", "tree") if valid else ("merged", "tree", "fast", None, ["merged"])),
        "theta": rng.choice(
            ("zeros", "normal")
            if valid
            else (
                "zeros",
                "normal",
                "strings",
                "dict",
                "complex",
                "shape",
                "nan",
                "huge",
                "bool",
                "ragged",
                "empty",
                "scalar",
                "deep",
            )
        ),
        "budget": rng.choice((None,) if valid else (None, 0, -1, "x", 10**400, 1.5, 10)),
        "optimize": rng.random() < 0.2,
        "iterations": rng.choice((0, 1, 2) if valid else (0, 1, 2, -1, float("nan"), "1", 10**400, None)),
        "step": rng.choice((0.5,) if valid else (0.5, 0, -1, float("inf"), "0.5", None)),
        "seed": rng.randrange(1000),
    }
    return args


def _theta(kind: str, shape: tuple, seed: int):
    rng = np.random.default_rng(seed)
    return {
        "zeros": lambda: np.zeros(shape),
        "normal": lambda: rng.normal(size=shape),
        "strings": lambda: np.full(shape, "1"),
        "dict": lambda: {"theta": 0},
        "complex": lambda: np.zeros(shape) + 1j,
        "shape": lambda: np.zeros((shape[0] + 1, shape[1])),
        "nan": lambda: np.full(shape, np.nan),
        "huge": lambda: np.full(shape, 1e308),
        "bool": lambda: np.zeros(shape, dtype=bool),
        "ragged": lambda: [[0.0], [0.0, 0.0]],
        "empty": lambda: np.zeros(0),
        "scalar": lambda: 0.0,
        "deep": lambda: _deep_list(3000),
    }[kind]()


_PROBLEMS: dict = {}


def _doc_problem():
    if "doc" not in _PROBLEMS:
        from ..io.model_file import problem_from_dict

        _PROBLEMS["doc"] = problem_from_dict(doc_example())
    return _PROBLEMS["doc"]


def check_engine_arguments(args: dict) -> str:
    from ..engines.dispatch import evaluate
    from ..engines.options import EngineOptions
    from ..model.time import product_convention
    from ..optimize.minimize import minimize_objective

    problem = _doc_problem()
    convention = args["convention"]
    if convention == "transition-last" and isinstance(args["horizon"], int) and args["horizon"] == 0:
        convention = "observe-last"
    product = problem.product
    if convention in ("observe-last", "transition-last"):  # products carry their convention: build it so
        product = product.with_convention(convention)
    controller = problem.controller(1)
    theta = _theta(args["theta"], controller.parameter_shape, args["seed"])
    # an invalid convention is still passed, as the check it is (it must be refused, naming it)
    stated = None if convention in ("observe-last", "transition-last") else convention
    common = dict(alpha=args["alpha"], entropy_unit=args["entropy_unit"], gradient=args["gradient"])

    def run() -> str:
        engine = EngineOptions(engine=args["engine"], max_nodes=args["budget"], max_sequences=args["budget"])
        if args["optimize"]:
            product_convention(product, stated)
            result = minimize_objective(
                product,
                controller,
                args["horizon"],
                theta0=theta,
                method="fixed-step",
                options={"maxiter": args["iterations"], "step": args["step"]},
                engine=engine,
                **common,
            )
            _check_evaluation(result.evaluation)
        else:
            ev = evaluate(product, controller, theta, args["horizon"], convention=stated, engine=engine, **common)
            _check_evaluation(ev)
        return "accepted"

    return _refusal(run)


# ----------------------------------------------------------------------------------------------------- theta files


def generate_theta_file(rng: random.Random) -> tuple[str, bytes]:
    kind = rng.randrange(8)
    if kind <= 2:  # an .npy array
        shape = rng.choice(((4, 2), (4, 2), (2, 4), (0,), (), (4, 2, 1), (8, 3)))
        dtype = rng.choice((float, float, int, complex, bool, np.float32, "U3"))
        array = np.zeros(shape, dtype=dtype) if rng.random() < 0.5 else np.ones(shape, dtype=dtype)
        if rng.random() < 0.2 and array.size and array.dtype.kind == "f":
            array.flat[0] = rng.choice((np.nan, np.inf, 1e308))
        buffer = stdio.BytesIO()
        np.save(buffer, array)
        data = buffer.getvalue()
        if rng.random() < 0.2:
            data = data[: rng.randrange(len(data) + 1)]
        return ".npy", data
    if kind == 3:
        return rng.choice((".npy", ".json")), bytes(rng.randrange(256) for _ in range(rng.randint(0, 200)))
    values = rng.choice(
        (
            '"x"',
            '{"a": 1}',
            "[" * 100_000 + "]" * 100_000,
            "[[1e999, 0], [0, 0], [0, 0], [0, 0]]",
            "[[0, 0], [0, 0], [0, 0], [0, 0]]",
            "[[0, 0], [0], [0, 0], [0, 0]]",
            "",
            "null",
            "[[NaN]]",
            "[[" + "9" * 5000 + ", 0], [0, 0], [0, 0], [0, 0]]",
            '[["0", "0"]]',
            "[[true, false]]",
            "[[0.5, -0.5], [1, 2], [3, 4], [5, 6]]",
            "\u00e9",
            "[[1e-400, 0], [0, 0], [0, 0], [0, 0]]",
        )
    )
    return ".json", values.encode("utf-8")


def _cli(argv: list[str]) -> str:
    """Run the command line in-process: exit 0 (or 1, a failed comparison) is accepted, 2 refused; a traceback
    printed by an internal error is re-raised as a crash."""
    from ..cli import REPORT, main

    out, err = stdio.StringIO(), stdio.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            status = main(argv)
    except SystemExit as stop:  # argparse's usage errors
        status = stop.code
        if status == 2:
            return "refused"
    text = err.getvalue()
    if REPORT in text:
        raise RuntimeError(f"internal error on {argv}:\n{text}")
    if status == 2:
        if not text.startswith("exact-perception: error: ") or "Traceback" in text:
            raise WrongResult(f"a refusal is not a clear error line: {text!r}")
        return "refused"
    if status not in (0, 1):
        raise WrongResult(f"exit status {status} on {argv}")
    return "accepted"


def check_theta_file(item: tuple[str, bytes]) -> str:
    suffix, data = item
    with tempfile.TemporaryDirectory() as folder:
        model = Path(folder) / "m.json"
        model.write_text(json.dumps(doc_example()))
        theta = Path(folder) / f"theta{suffix}"
        theta.write_bytes(data)
        return _cli(
            ["evaluate", "--model", str(model), "--horizon", "1", "--memory", "1", "--theta", str(theta), "--json"]
        )


# ----------------------------------------------------------------------------------------------------- command lines

_OPTIONS = {
    "--horizon": ("0", "1", "2", "3", "-1", "nan", "1e3", "99999999999999999999", "x", ""),
    "--memory": ("0", "1", "2", "-1", "100", "x"),
    "--alpha": ("1", "0.5", "nan", "inf", "-inf", "1e999", "x"),
    "--entropy-unit": ("bits", "nats", "BITS"),
    "--engine": ("merged", "tree", "fast"),
    "--max-nodes": ("10", "0", "-5", "x", "100000"),
    "--max-sequences": ("10", "0", "-5", "1000000"),
    "--json": None,
    "--force": None,
    "--task": ("F g", "(!tau -> F g) & (tau -> F g)", "F x", "X " * 200 + "g", "g U", "G F g"),
    "--secret": ("tau", "F tau", "tau &"),
    "--goals": ("overlapping", "disjoint", "none"),
    "--semantics": ("paper", "authors-code"),
    "--theta": ("{d}/missing.npy", "{d}/afile", "{d}"),
    "--out": ("{d}/out", "{d}/afile", "{d}/afile/sub", "/proc/forbidden", "{d}"),
}
_COMMAND_OPTIONS = {
    "evaluate": {"--exact": None, "--digits": ("1", "30", "0", "-3", "100000", "x")},
    "optimize": {
        "--iterations": ("0", "1", "2", "-1", "x"),
        "--step": ("0.5", "0", "-1", "inf", "x"),
        "--gradient": ("exact", "sampled", "x"),
        "--samples": ("2", "10", "1", "0", "-1"),
        "--seed": ("0", "7", "-1", "x"),
        "--gtol": ("1e-3", "nan", "x"),
        "--no-progress": None,
    },
    "export": {
        "--format": ("prism", "drn", "x"),
        "--what": ("pomdp", "dtmc", "x"),
        "--unroll": None,
        "--arithmetic": ("exact", "float", "auto", "x"),
    },
    "dfa": {},
}


def generate_command_line(rng: random.Random) -> list[str]:
    command = rng.choice(tuple(_COMMAND_OPTIONS))
    if command == "dfa":
        text, secret, props = generate_formula(rng)
        argv = ["dfa", text]
        if secret is not None:
            argv += ["--secret", secret]
        if props is not None and rng.random() < 0.5:
            argv += ["--propositions", ",".join(props) or " , "]
        return argv + rng.choice(([], ["--json"], ["--dot"], ["--json", "--dot"]))
    argv = [command]
    if rng.random() < 0.4:
        argv += ["--model", rng.choice(("{d}/m.json", "{d}/t.json", "{d}/missing.json", "{d}/afile", "{d}/fifo"))]
    options = {**_OPTIONS, **_COMMAND_OPTIONS[command]}
    for option, values in options.items():
        if rng.random() < (0.6 if option == "--horizon" else 0.15):
            argv += [option] if values is None else [option, rng.choice(values)]
    if command == "export":
        for option in ("--format", "--what"):
            if option not in argv and rng.random() < 0.9:
                argv += [option, rng.choice(_COMMAND_OPTIONS["export"][option][:2])]
        if "--out" not in argv and rng.random() < 0.9:
            argv += ["--out", "{d}/export.txt"]
    if command == "optimize" and "--iterations" not in argv:
        argv += ["--iterations", "2"]
    if "--horizon" not in argv:
        argv += ["--horizon", rng.choice(("1", "2"))]
    return argv


def check_command_line(argv: list[str]) -> str:
    import os

    with tempfile.TemporaryDirectory() as folder:
        (Path(folder) / "m.json").write_text(json.dumps(doc_example()))
        (Path(folder) / "t.json").write_text(json.dumps(task_example()))
        (Path(folder) / "afile").write_text("x")
        os.mkfifo(Path(folder) / "fifo")
        return _cli([a.replace("{d}", folder) for a in argv])


SURFACES = {
    "model files (text)": Surface("model files (text)", generate_model_text, check_model_text),
    "model files (dict)": Surface("model files (dict)", generate_model_dict, check_model_dict),
    "LTLf formulas": Surface("LTLf formulas", generate_formula, check_formula),
    "DFA guards": Surface("DFA guards", generate_guard, check_guard),
    "engine arguments": Surface("engine arguments", generate_engine_arguments, check_engine_arguments),
    "theta files": Surface("theta files", generate_theta_file, check_theta_file),
    "command lines": Surface("command lines", generate_command_line, check_command_line),
}

__all__ = ["SURFACES", "Surface", "WrongResult", "doc_example", "task_example"]
