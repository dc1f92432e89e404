"""Hostile inputs for every surface of the package, and the check of one input.

A surface is a pair of functions: ``generate(rng)`` draws one input from a :class:`random.Random` (mutated model
files as text and as dicts, LTLf formulas, DFA guards, engine arguments, theta files, command lines), and
``check(item)`` runs it through the package and returns ``"accepted"`` or ``"refused"``. A refusal is an
:class:`~exact.errors.ExactError` (or, on the command line, exit status 2 with one ``exact-perception: error:``
line, or argparse's usage error); an accepted input is checked too (finite values, sum_y P(y) = 1, P in [0, 1], a
DFA that agrees with the direct LTLf semantics or with sympy on its guard), and a wrong result raises
:class:`WrongResult`. Any other exception escapes: it is a crash.

This module holds the surfaces of calls (engine arguments, command lines) and the registry :data:`SURFACES`;
the surfaces of files are in ``_fuzz_files``, those of the logic in ``_fuzz_logic``, and what all share (the
worked example they mutate, the checks, the refusal rule) in ``_fuzz_base``.
"""

from __future__ import annotations

import json
import random
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generic, TypeVar, cast

import numpy as np

from ..engines.result import Evaluation
from ..model.problem import Problem
from ._fuzz_base import WrongResult, check_evaluation, deep_list, doc_example, refusal, run_cli, task_example
from ._fuzz_files import (
    check_model_dict,
    check_model_text,
    check_theta_file,
    generate_model_dict,
    generate_model_text,
    generate_theta_file,
)
from ._fuzz_logic import check_formula, check_guard, generate_formula, generate_guard

Item = TypeVar("Item")


@dataclass(frozen=True)
class Surface(Generic[Item]):
    """A surface of the package: ``generate(rng)`` draws one input, ``check(item)`` runs it and returns
    ``"accepted"`` or ``"refused"`` (module docstring)."""

    name: str
    generate: Callable[[random.Random], Item]
    check: Callable[[Item], str]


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


def _theta(kind: str, shape: tuple[int, ...], seed: int) -> Any:
    """A theta of the kind ``kind`` for a controller of ``shape``: valid, or wrong in one way (of any type, on
    purpose)."""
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
        "deep": lambda: deep_list(3000),
    }[kind]()


_PROBLEMS: dict[str, Problem] = {}


def _doc_problem() -> Problem:
    """The worked example as a problem, read once."""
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
            check_evaluation(result.evaluation)
        else:
            ev = evaluate(product, controller, theta, args["horizon"], convention=stated, engine=engine, **common)
            check_evaluation(cast(Evaluation, ev))  # gradients (true or biased) and no bound: an Evaluation
        return "accepted"

    return refusal(run)


# ----------------------------------------------------------------------------------------------------- theta files


# ----------------------------------------------------------------------------------------------------- command lines

_OPTIONS: dict[str, tuple[str, ...] | None] = {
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
_COMMAND_OPTIONS: dict[str, dict[str, tuple[str, ...] | None]] = {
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
                argv += [option, rng.choice((_COMMAND_OPTIONS["export"][option] or ())[:2])]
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
        return run_cli([a.replace("{d}", folder) for a in argv])


SURFACES: dict[str, Surface[Any]] = {
    "model files (text)": Surface("model files (text)", generate_model_text, check_model_text),
    "model files (dict)": Surface("model files (dict)", generate_model_dict, check_model_dict),
    "LTLf formulas": Surface("LTLf formulas", generate_formula, check_formula),
    "DFA guards": Surface("DFA guards", generate_guard, check_guard),
    "engine arguments": Surface("engine arguments", generate_engine_arguments, check_engine_arguments),
    "theta files": Surface("theta files", generate_theta_file, check_theta_file),
    "command lines": Surface("command lines", generate_command_line, check_command_line),
}

__all__ = ["SURFACES", "Surface", "WrongResult", "doc_example", "task_example"]
