"""Errors raised by the package.

Every error derives from :class:`ExactError` and from :class:`ValueError`, so callers may catch either
(:class:`InvalidArgument` also from :class:`TypeError`). Each message names the culprit (the state, action, row,
field, argument or proposition at fault; a position in a formula). The catalogue, with an example message of each,
is in ``docs/reliability.md``.
"""

from __future__ import annotations


class ExactError(ValueError):
    """Base class of every error this package raises on purpose."""


class InvalidArgument(ExactError, TypeError):
    """An argument of a library call is wrong (a horizon that is not a whole number, a theta holding strings, ...),
    as opposed to a malformed model; the message names the argument."""


class InvalidModel(ExactError):
    """A labeled POMDP, product or controller is malformed (a row does not sum to 1, shapes disagree, ...)."""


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
