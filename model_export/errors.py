"""Errors raised by :mod:`model_export`; all derive from :class:`exact.errors.ExactError` (and so from ValueError).

A model or policy that is not rational where exact arithmetic is asked for raises :mod:`exact`'s own errors
(:class:`exact.model.tables.NotRational`, :class:`exact.errors.InvalidModel`).
"""

from __future__ import annotations

from exact.errors import ExactError


class ExportError(ExactError):
    """An export asked of inputs that do not fit together; the base class of the errors of :mod:`model_export`.

    Raised, for example, for an unknown model format, a label the exported object does not carry, or action names
    that give colliding PRISM identifiers. The message names the culprit and what is known.

    Examples
    --------
    >>> from model_export import ExportError, build_model
    >>> try:
    ...     build_model("dtmc", "json", exact=False)
    ... except ExportError as err:
    ...     print(err)
    unknown model format 'json' (known: prism, drn)
    """


class StormFailure(ExportError):
    """Storm refused a model or a property, or did not finish; the message carries Storm's own message.

    Examples
    --------
    An exact build refuses a row that does not sum to 1:

    >>> from model_export import StormFailure, build_model
    >>> text = "dtmc module m s : [0..1] init 0; [] s=0 -> 1/2:(s'=1); endmodule"
    >>> try:
    ...     build_model(text, "prism", exact=True)
    ... except StormFailure as err:
    ...     print(str(err).split(" for command")[0])
    Storm could not build the PRISM model: WrongFormatException: Probabilities do not sum to one
    """
