"""The argument checks the library shares: horizons, real numbers, choices among named options, parameter arrays
and names.

Each check returns the value in its canonical type (``int``, ``float``, a float array, ``str``) or raises
:class:`~exact.errors.InvalidArgument` (a ``ValueError`` and a ``TypeError``) naming the argument, with the value
shown shortened (a 5000-digit integer is not printed whole). Messages never mention command-line flags: the CLI
adds its own flag names when it reports an error.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Mapping

import numpy as np
from numpy.typing import NDArray

from .errors import ExactError, InvalidArgument, InvalidModel

#: Largest horizon any engine accepts (the size budgets refuse far smaller ones on most models).
MAX_HORIZON = 100_000
#: Deepest nesting a DFA guard or an LTLf formula may have (prefix operators and operands of binary operators,
#: counted as the depth of the syntax tree; parentheses alone add nothing). Deeper input is refused when it is read.
MAX_NESTING = 100
#: Longest value shown in a message; longer ones are cut in the middle.
SHOWN_CHARACTERS = 60
#: The units of H(Z_T | Y): bits (log base 2) or nats (natural log).
ENTROPY_UNITS = ("bits", "nats")


def shown(value: object) -> str:
    """``repr(value)``, shortened to about :data:`SHOWN_CHARACTERS` characters; a huge integer is described by
    its number of digits (Python refuses to print integers of more than 4300 digits)."""
    if isinstance(value, numbers.Integral) and not isinstance(value, bool) and abs(int(value)) > 10**40:
        return f"an integer of about {int(math.log10(abs(int(value)))) + 1} digits"
    try:
        text = repr(value)
    except Exception:  # a repr that fails (numpy huge arrays do not, a user's object might)
        text = f"<{type(value).__name__}>"
    if len(text) > SHOWN_CHARACTERS:
        half = SHOWN_CHARACTERS // 2
        text = f"{text[:half]}...{text[-half:]}"
    return text


def whole_number(value: object, name: str, *, least: int = 0, most: int | None = None, where: str = "") -> int:
    """``value`` as an int: an integer (or an integral float) between ``least`` and ``most``, not a bool;
    ``where`` follows the rule in the message (e.g. "for transition-last")."""
    rule = f"{name} must be a whole number >= {least}{' ' + where if where else ''}"
    if most is not None:
        rule += f" (at most {most:,})"
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InvalidArgument(f"{rule}; got {shown(value)} ({type(value).__name__})")
    if isinstance(value, numbers.Integral):
        number = int(value)
    else:
        real = float(value)
        if not math.isfinite(real) or not real.is_integer():
            raise InvalidArgument(f"{rule}; got {shown(value)}")
        number = int(real)
    if number < least or (most is not None and number > most):
        raise InvalidArgument(f"{rule}; got {shown(value)}")
    return number


def horizon(value: object, *, least: int = 0, convention: str = "") -> int:
    """A horizon T: a whole number between ``least`` (1 for transition-last, 0 for observe-last) and
    :data:`MAX_HORIZON`."""
    return whole_number(
        value, "horizon", least=least, most=MAX_HORIZON, where=f"for {convention}" if convention else ""
    )


def real_number(value: object, name: str, *, positive: bool = False) -> float:
    """``value`` as a finite float (a real number, not a bool or a string); ``positive`` asks for > 0."""
    rule = f"{name} must be a finite number{' > 0' if positive else ''}"
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InvalidArgument(f"{rule}; got {shown(value)} ({type(value).__name__})")
    try:
        number = float(value)
    except OverflowError:
        number = math.inf
    if not math.isfinite(number) or (positive and not number > 0):
        raise InvalidArgument(f"{rule}; got {shown(value)}")
    return number


def choice(value: object, name: str, known: Iterable[str | None]) -> str | None:
    """``value`` checked to be one of ``known`` (names of options, e.g. engines or methods, and possibly None);
    returns it."""
    options = tuple(known)
    if not (value is None or isinstance(value, str)) or value not in options:
        raise InvalidArgument(f"{name} must be one of {', '.join(repr(k) for k in options)}; got {shown(value)}")
    return value


def entropy_unit(value: object, name: str = "entropy_unit") -> str:
    """``value`` checked to be one of :data:`ENTROPY_UNITS`."""
    return str(choice(value, name, ENTROPY_UNITS))


def parameter_array(value: object, name: str = "theta") -> NDArray[np.float64]:
    """``value`` as a float array: numbers only (no strings, mappings, complex or boolean entries, no ragged
    nesting). Finiteness is left to the caller, which names the entry."""
    if isinstance(value, (str, bytes, Mapping, set, frozenset)) or value is None:
        raise InvalidArgument(f"{name} must be an array of numbers; got {type(value).__name__} {shown(value)}")
    try:
        array = np.asarray(value)
    except (TypeError, ValueError, OverflowError, RecursionError) as err:
        raise InvalidArgument(f"{name} must be an array of numbers ({shown(str(err))})") from None
    if array.dtype.kind == "O":
        try:
            array = np.asarray(value, dtype=float)
        except (TypeError, ValueError, OverflowError, RecursionError) as err:
            raise InvalidArgument(f"{name} must be an array of numbers ({shown(str(err))})") from None
    if array.dtype.kind not in "iuf":
        kind = {"c": "complex numbers", "b": "booleans", "U": "strings", "S": "bytes"}.get(
            array.dtype.kind, str(array.dtype)
        )
        raise InvalidArgument(f"{name} must be an array of numbers; it holds {kind}")
    with np.errstate(over="ignore"):
        return array.astype(float)


def name(value: object, kind: str, *, error: type[ExactError] = InvalidArgument) -> str:
    """A name of one ``kind`` ('state', 'action', ...): a non-empty printable string without leading or trailing
    whitespace (no NUL, control characters or lone surrogates); raises ``error`` naming it."""
    if not isinstance(value, str):
        raise error(f"{kind} name {shown(value)} is not a string")
    problem = name_problem(value)
    if problem:
        raise error(f"{kind} name {shown(value)} {problem}")
    return value


def check_names(
    kind: str, values: Iterable[object], *, allow_empty: bool = False, error: type[ExactError] = InvalidModel
) -> tuple[str, ...]:
    """Names of one kind ('state', 'action', ...) as a tuple of strings, checked unique, non-empty, printable and
    without leading or trailing whitespace (:func:`name_problem`); a violation raises ``error`` (by default
    :class:`~exact.errors.InvalidModel`: the names a model declares)."""
    if isinstance(values, str):
        raise error(f"{kind} names must be a sequence of names, not the single string {values!r}")
    try:
        out = tuple(str(n) for n in values)
    except TypeError:
        raise error(f"{kind} names must be a sequence of names; got {type(values).__name__}") from None
    if not out and not allow_empty:
        raise error(f"at least one {kind} is needed; none is declared")
    seen: set[str] = set()
    for n in out:
        if n in seen:
            raise error(f"{kind} name {n!r} is declared twice")
        problem = name_problem(n)
        if problem:
            raise error(f"{kind} name {shown(n)} {problem}")
        seen.add(n)
    return out


def name_problem(value: str) -> str | None:
    """Why the string ``value`` is not a valid name, or None."""
    if not value:
        return "is empty"
    if value != value.strip():
        return "has leading or trailing whitespace"
    if not value.isprintable():
        bad = next(c for c in value if not c.isprintable())
        return f"holds the non-printable character U+{ord(bad):04X}"
    return None


__all__ = [
    "ENTROPY_UNITS",
    "MAX_HORIZON",
    "MAX_NESTING",
    "check_names",
    "choice",
    "entropy_unit",
    "horizon",
    "name",
    "name_problem",
    "parameter_array",
    "real_number",
    "shown",
    "whole_number",
]
