"""What every fuzz surface shares: the worked example it mutates, the check of an accepted result, and the rule
that tells a refusal from a crash (:mod:`exact.testing.fuzz`)."""

from __future__ import annotations

import contextlib
import io as stdio
import math
from collections.abc import Callable
from typing import cast

import numpy as np

from ..engines.result import Evaluation
from ..errors import ExactError
from ..model.problem import Problem


class WrongResult(AssertionError):
    """An accepted input gave a result that fails its check."""


def deep_list(depth: int) -> list:
    value: list = []
    for _ in range(depth):
        value = [value]
    return value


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


def check_problem(problem: Problem) -> str:
    """Evaluate an accepted problem at T = 1 with K = 1 (both engines) and check the numbers."""
    from ..engines.dispatch import evaluate

    controller = problem.controller(1)
    theta = controller.zero_parameters()
    # gradients and no bound asked: each result is an Evaluation
    results = [
        cast(Evaluation, evaluate(problem.product, controller, theta, 1, engine=engine))
        for engine in ("merged", "tree")
    ]
    check_evaluation(results[0])
    if (
        abs(results[0].entropy_nats - results[1].entropy_nats) > 1e-9
        or abs(results[0].success_probability - results[1].success_probability) > 1e-9
    ):
        raise WrongResult(f"the engines disagree: {results[0].to_dict()} vs {results[1].to_dict()}")
    return "accepted"


def check_evaluation(ev: Evaluation) -> None:
    """Raise :class:`WrongResult` unless every value is finite, sum_y P(y) = 1 and P(W) is in [0, 1]."""
    numbers = [ev.entropy_nats, ev.success_probability, ev.secret_probability, ev.total_probability, ev.objective]
    if (
        not all(math.isfinite(x) for x in numbers)
        or not np.isfinite(ev.entropy_gradient_nats).all()
        or not np.isfinite(ev.success_gradient).all()
    ):
        raise WrongResult(f"a value is not finite: {numbers}")
    if not abs(ev.total_probability - 1) <= 1e-9 or not -1e-12 <= ev.success_probability <= 1 + 1e-12:
        raise WrongResult(f"sum_y P(y) = {ev.total_probability}, P(W) = {ev.success_probability}")


def refusal(call: Callable[[], str]) -> str:
    """``call()``, or ``"refused"`` when it raises an :class:`~exact.errors.ExactError`."""
    try:
        return call()
    except ExactError:
        return "refused"


def run_cli(argv: list[str]) -> str:
    """Run the command line in-process: exit 0 (or 1, a failed comparison) is accepted, 2 refused; a traceback
    printed by an internal error is re-raised as a crash."""
    from ..cli import REPORT, main

    out, err = stdio.StringIO(), stdio.StringIO()
    status: int | str | None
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
