"""Errors raised by :mod:`model_export`; all derive from :class:`exact.errors.ExactError` (and so from ValueError).
A model or policy that is not rational where exact arithmetic is asked for raises :mod:`exact`'s own errors
(:class:`exact.engines.rational.NotRational`, :class:`exact.errors.InvalidModel`)."""

from __future__ import annotations

from exact.errors import ExactError


class ExportError(ExactError):
    """Base class of the errors of :mod:`model_export`: an export asked of inputs that do not fit together."""


class StormFailure(ExportError):
    """Storm refused a model or a property, or did not finish; the message carries Storm's own message."""
