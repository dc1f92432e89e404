"""Strict JSON for the model and policy files, and the reader of its values by JSON path.

:func:`json_file` reads a file with the numbers remembered as written (:class:`JSONFloat`), repeated keys remembered
(:class:`JSONObject`), non-finite numbers and overly long integers refused. :class:`JSONReader` then reads one value
at a time, each at its JSON path (:func:`join`), and turns every fault into an
:class:`~exact.errors.InvalidModelFile` whose message is ``"<source>: <JSON path>: <what is wrong>"``.
"""

from __future__ import annotations

import difflib
import json
import math
import re
import stat
from collections.abc import Callable, Iterable, Mapping, Sequence
from fractions import Fraction
from pathlib import Path
from typing import TypeVar

from .._validation import name_problem, shown
from ..errors import InvalidAutomaton, InvalidModel, InvalidModelFile
from ..model.pomdp import ROW_SUM_TOLERANCE, off_by_more_than_rounding
from ..model.tables import decimal_fraction

#: A probability written as a string: a decimal (``0.25``, ``1e-3``) or a fraction (``1/3``), ASCII digits only, no
#: underscores, no spaces, exponents of at most 4 digits.
NUMBER_TEXT = re.compile(r"-?(?:[0-9]+/[0-9]+|(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]{1,4})?)")
#: Longest integer literal (in digits) and longest probability string a model file may hold.
MAX_INTEGER_DIGITS = 100
MAX_NUMBER_CHARACTERS = 400
#: An object key written plainly in a JSON path (``transitions.b.s1``); any other is quoted (``labels["a b"]``).
_PLAIN_KEY = re.compile(r"[A-Za-z0-9_*\-]+")

T = TypeVar("T")


class NonFiniteNumber(ValueError):
    """``NaN``, ``Infinity`` or ``-Infinity`` in a JSON text (which Python's reader accepts and JSON does not)."""


class JSONFloat(float):
    """A JSON number with a fraction or exponent, remembering how it was written (``1e-400`` reads as the float
    0.0, but is not 0)."""

    text: str = ""

    @classmethod
    def parse(cls, text: str) -> JSONFloat:
        number = cls(text)
        number.text = text
        return number


class HugeInteger:
    """A JSON integer literal too long to be any number of a model file (kept as text: Python refuses to convert
    integers of more than 4300 digits, and nothing in a model file needs more than :data:`MAX_INTEGER_DIGITS`)."""

    def __init__(self, text: str) -> None:
        self.text = text

    def __repr__(self) -> str:
        return f"an integer of {len(self.text.lstrip('-'))} digits"


def parse_int(text: str) -> int | HugeInteger:
    """A JSON integer literal as an int, or as a :class:`HugeInteger` beyond :data:`MAX_INTEGER_DIGITS` digits."""
    return HugeInteger(text) if len(text) > MAX_INTEGER_DIGITS else int(text)


def reject_constant(name: str) -> None:
    """Refuse ``NaN`` and the infinities (``json.loads``'s ``parse_constant``)."""
    raise NonFiniteNumber(name)


class JSONObject(dict[str, object]):
    """A JSON object that remembers the keys the file repeats (``json`` would silently keep the last value)."""

    repeated: tuple[str, ...] = ()

    @classmethod
    def from_pairs(cls, pairs: list[tuple[str, object]]) -> JSONObject:
        obj = cls(pairs)
        if len(obj) != len(pairs):
            seen: set[str] = set()
            repeated = []
            for key, _ in pairs:
                if key in seen:
                    repeated.append(key)
                seen.add(key)
            obj.repeated = tuple(repeated)
        return obj


def json_file(path: Path, what: str, *, nesting: int) -> object:
    """The JSON content of the file at ``path`` read strictly (numbers remembered as written, duplicate keys,
    non-finite numbers and overly long integers refused); every failure an :class:`InvalidModelFile` naming the
    file (``what`` and ``nesting``, the levels such a file needs, for the messages)."""
    try:
        if not stat.S_ISREG(path.stat().st_mode):  # a FIFO or a device would block the read, a directory fail it
            raise InvalidModelFile(f"{path}: not a regular file")
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise InvalidModelFile(f"{path}: cannot read the {what} ({err.strerror or err})") from err
    except UnicodeDecodeError as err:
        raise InvalidModelFile(f"{path}: the {what} is not UTF-8 text ({err.reason} at byte {err.start})") from err
    try:
        return json.loads(
            text,
            object_pairs_hook=JSONObject.from_pairs,
            parse_constant=reject_constant,
            parse_float=JSONFloat.parse,
            parse_int=parse_int,
        )
    except json.JSONDecodeError as err:
        raise InvalidModelFile(f"{path}:{err.lineno}:{err.colno}: invalid JSON: {err.msg}") from err
    except NonFiniteNumber as err:
        raise InvalidModelFile(f"{path}: invalid JSON: {err} is not a JSON number") from err
    except RecursionError:
        raise InvalidModelFile(
            f"{path}: invalid JSON: arrays or objects nested too deeply for the JSON reader "
            f"(a {what} needs {nesting} levels)"
        ) from None


def join(path: str, key: str | int) -> str:
    """The JSON path of ``key`` (an object key or a list index) inside ``path``."""
    if isinstance(key, int):
        return f"{path}[{key}]"
    if not _PLAIN_KEY.fullmatch(key):
        return f"{path}[{json.dumps(key)}]"
    return f"{path}.{key}" if path else key


def json_type(value: object) -> str:
    """What ``value`` is, for a message: ``null``, ``a boolean``, ``the number 3``, ``an array``, ..."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, HugeInteger):
        return repr(value)
    if isinstance(value, int | float):
        return f"the number {shown(value)}"
    if isinstance(value, str):
        return f"the string {shown(value)}"
    if isinstance(value, list):
        return "an array"
    return "an object" if isinstance(value, Mapping) else type(value).__name__


def describe_names(names: Iterable[str], limit: int = 8) -> str:
    """The first ``limit`` names, and how many there are in all when there are more."""
    names = list(names)
    listed = ", ".join(names[:limit])
    return listed + (f", ... ({len(names)} in all)" if len(names) > limit else "") if names else "none"


class JSONReader:
    """Validation of the values of one JSON file; every method takes the JSON path of the value it reads."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.renormalised: list[str] = []  # JSON paths of the rows whose exact sum is not 1

    def fail(self, path: str, message: str) -> InvalidModelFile:
        return InvalidModelFile(f"{self.source}: {path or '(top level)'}: {message}")

    def obj(self, value: object, path: str, fields: Mapping[str, bool] | None = None) -> Mapping[str, object]:
        """``value`` as a JSON object; with ``fields`` (key -> required), unknown and missing keys are errors."""
        if not isinstance(value, Mapping):
            raise self.fail(path, f"must be a JSON object, not {json_type(value)}")
        repeated = getattr(value, "repeated", ())
        if repeated:
            raise self.fail(join(path, repeated[0]), "key appears twice in this object")
        for key in value:
            if not isinstance(key, str):
                raise self.fail(path, f"key {key!r} is not a string")
        if fields is not None:
            for key in value:
                if key not in fields:
                    close = difflib.get_close_matches(key, list(fields), n=1)
                    hint = f"did you mean {close[0]!r}? " if close else ""
                    raise self.fail(join(path, key), f"unknown key ({hint}allowed: {', '.join(fields)})")
            for key, required in fields.items():
                if required and key not in value:
                    raise self.fail(join(path, key), "required field is missing")
        return value

    def array(self, value: object, path: str) -> list[object]:
        if not isinstance(value, list):
            raise self.fail(path, f"must be a JSON array, not {json_type(value)}")
        return value

    def string(self, value: object, path: str) -> str:
        if not isinstance(value, str):
            raise self.fail(path, f"must be a string, not {json_type(value)}")
        return value

    def names(self, value: object, path: str, kind: str, *, allow_empty: bool = False) -> tuple[str, ...]:
        """A list of distinct names, each non-empty, printable and without leading or trailing whitespace."""
        items = self.array(value, path)
        if not items and not allow_empty:
            raise self.fail(path, f"the model needs at least one {kind}")
        out: dict[str, None] = {}
        for i, item in enumerate(items):
            name = self.string(item, join(path, i))
            problem = name_problem(name)
            if problem:
                raise self.fail(join(path, i), f"{kind} name {shown(name)} {problem}")
            if name in out:
                raise self.fail(join(path, i), f"{kind} {name!r} is declared twice")
            out[name] = None
        return tuple(out)

    def ref(self, value: object, path: str, known: Sequence[str], kind: str) -> str:
        """A name that must be one of ``known``."""
        name = self.string(value, path)
        if name not in known:
            raise self.fail(path, f"unknown {kind} {name!r} ({kind}s: {describe_names(known)})")
        return name

    def keys(self, mapping: Mapping[str, object], path: str, known: Sequence[str], kind: str) -> None:
        for key in mapping:
            if key not in known:
                raise self.fail(join(path, key), f"unknown {kind} {key!r} ({kind}s: {describe_names(known)})")

    def probability(self, value: object, path: str) -> Fraction:
        """A JSON number (by its shortest decimal form: ``0.1`` is 1/10), or a string holding a fraction or decimal,
        as an exact Fraction in [0, 1] that a float can hold: non-finite, huge, non-ASCII and underscored forms
        are refused, and so is a positive probability that underflows to 0.0 (``1e-400``)."""
        if isinstance(value, bool) or not isinstance(value, int | float | str):
            raise self.fail(path, f'a probability must be a number or a string such as "1/3", not {json_type(value)}')
        text: str | None = None  # how the number is written; None for an integer (always a valid form)
        if isinstance(value, str):
            text = value
        elif isinstance(value, float):
            text = getattr(value, "text", "") or repr(value)
        if text is not None and (len(text) > MAX_NUMBER_CHARACTERS or not NUMBER_TEXT.fullmatch(text)):
            raise self.fail(
                path,
                f'{shown(text)} is not a probability (write a number, or a string such as "1/3" '
                f'or "0.25", in ASCII digits without spaces or underscores)',
            )
        try:
            if isinstance(value, float) and value != 0 and math.isfinite(value):
                p = decimal_fraction(value)
            else:
                p = Fraction(text if text is not None else value)
        except ZeroDivisionError:
            raise self.fail(path, f"{shown(text)} is not a probability (division by zero)") from None
        except ValueError:  # a form the pattern lets through but Fraction does not read
            raise self.fail(
                path, f'{shown(text)} is not a probability (write a number, or a string such as "1/3" or "0.25")'
            ) from None
        written = shown(value) if isinstance(value, str) else getattr(value, "text", "") or shown(value)
        if p < 0:
            raise self.fail(path, f"probability {written} is negative")
        if p > 1:
            raise self.fail(path, f"probability {written} is above 1")
        if p > 0 and float(p) == 0.0:
            raise self.fail(
                path,
                f"probability {written} is positive but below the smallest float (about 5e-324): it would become 0",
            )
        return p

    def distribution(self, value: object, path: str, domain: Sequence[str], kind: str) -> dict[str, Fraction]:
        """``{name: probability}`` over ``domain`` (names not listed have probability 0), summing to 1 within
        :data:`~exact.model.pomdp.ROW_SUM_TOLERANCE`; a row whose floats sum to 1 only within the tolerance, not
        within rounding, is recorded in ``renormalised`` (the float model divides it by its exact sum)."""
        row = {key: self.probability(p, join(path, key)) for key, p in self.obj(value, path).items()}
        self.keys(row, path, domain, kind)
        if not row:
            raise self.fail(path, "row is empty (its probabilities must sum to 1)")
        total = sum(row.values(), Fraction(0))
        if not abs(total - 1) <= ROW_SUM_TOLERANCE:
            raise self.fail(path, f"row sums to {float(total):.12g} (must be 1 within {ROW_SUM_TOLERANCE})")
        if off_by_more_than_rounding(sum(float(p) for p in row.values()), len(row)):
            self.renormalised.append(path)
        return row

    def built(self, path: str, make: Callable[[], T], dfa_states: Sequence[str] = ()) -> T:
        """Run a constructor, turning its InvalidModel / InvalidAutomaton into InvalidModelFile at ``path``.

        For the DFA, the completeness and determinism errors name a DFA state; the path then points at that
        state's transitions."""
        try:
            return make()
        except (InvalidModel, InvalidAutomaton) as err:
            message = str(err)
            for q in dfa_states:
                if f"DFA state {q!r} " in message:
                    path = join(join(path, "transitions"), q)
                    break
            raise self.fail(path, message) from err
