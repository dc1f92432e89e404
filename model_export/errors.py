"""Errors raised by :mod:`model_export`; all derive from :class:`exact.errors.ExactError` (and so from ValueError)."""

from __future__ import annotations

from exact.errors import ExactError


class ExportError(ExactError):
    """Base class of the errors of :mod:`model_export`."""


class InvalidPolicy(ExportError):
    """A table of action probabilities psi(a | x) has the wrong shape, a negative or non-finite entry, or a row that
    does not sum to 1."""


class NotRational(ExportError):
    """Exact (rational) arithmetic was asked for, but a probability of the model or the policy is not a rational
    number that the export can recover (e.g. a row that does not sum to exactly 1 once read as decimals)."""


class StormFailure(ExportError):
    """Storm refused a model or a property, or did not finish; the message carries Storm's own message."""
