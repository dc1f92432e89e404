"""Errors raised by the package.

Every error derives from :class:`ExactError` and from :class:`ValueError`, so callers may catch either.
Each message names the culprit (the state, action, row, field or proposition at fault).
"""

from __future__ import annotations


class ExactError(ValueError):
    """Base class of every error this package raises on purpose."""


class InvalidModel(ExactError):
    """A labeled POMDP, product or controller is malformed (a row does not sum to 1, shapes disagree, ...)."""


class InvalidArgument(ExactError, TypeError):
    """An argument of a library call is malformed (a horizon that is not a whole number, an unknown option, a
    convention that contradicts the product's); distinct from :class:`InvalidModel`, which is about models."""


class InvalidAutomaton(ExactError):
    """A DFA is malformed: incomplete, non-deterministic, unknown state or proposition, bad guard syntax."""


class InvalidModelFile(ExactError):
    """A JSON model file is malformed; the message names the field (as a JSON path)."""


class EnumerationTooLarge(ExactError):
    """Exact enumeration would visit more sequences than the budget allows.

    Attributes
    ----------
    estimate: estimated number of observation-action sequences of positive probability.
    budget: the budget that was exceeded.
    """

    def __init__(self, message: str, *, estimate: float, budget: int):
        super().__init__(message)
        self.estimate = estimate
        self.budget = budget
