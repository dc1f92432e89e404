"""JSON model files, reading: a labeled POMDP and its DFA in one file, read into a :class:`~exact.model.problem.Problem`
(writing is :mod:`exact.io.write`, its functions re-exported here; the shipped example files are regenerated
by :mod:`exact.examples.files`).

The format, ``"exact-perception/1"``, is documented field by field in ``docs/model-format.md``. In short: names of
states, actions, observations and propositions; ``initial``, ``labels``; ``transitions[action][state][next]`` and
``emissions[action][state][observation]`` (``"*"`` stands for every action without its own entry); the DFA under
``automaton``, or an LTLf ``task`` formula and optionally a ``secret`` formula in its place (translated by
:func:`exact.logic.ltlf.task_secret_dfa`); optionally ``convention``, ``controller_actions`` and ``defaults``. The product is
:func:`exact.model.product.build_product` (the paper's Definition 4).

Probabilities are JSON numbers or strings holding a fraction or decimal (``"1/3"``, ``"0.25"``). Each is parsed to a
:class:`fractions.Fraction` (a JSON number by its shortest decimal form, so ``0.1`` is ``1/10``); the exact tables
stay in :class:`ModelSpec`, while the model itself is built with floats.

Every malformed file raises :class:`~exact.errors.InvalidModelFile`, whose message is ``"<source>: <JSON path>:
<what is wrong>"``, e.g. ``model.json: transitions.b.s1: row sums to 0.9 (must be 1 within 1e-09)``.

Public functions: :func:`load_problem`, :func:`read_model`, :func:`problem_from_dict`, :func:`parse_model`,
:func:`load_policy`, :func:`policy_from_dict`, :func:`memory_label` (read); re-exported from
:mod:`exact.io.write`: :func:`problem_to_dict`, :func:`dump_problem`, :func:`dumps`, :func:`automaton_to_dict`
(write).
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
import re
import stat
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

from .._validation import MAX_HORIZON, name_problem, shown
from ..errors import ExactError, InvalidAutomaton, InvalidModel, InvalidModelFile
from ..logic._grammar import PROPOSITION
from ..logic.dfa import DFA, parse_guard
from ..logic.ltlf import parse_formula, task_classes_dfa, task_secret_dfa
from ..logic.ltlf.syntax import RESERVED
from ..model.pomdp import ROW_SUM_TOLERANCE, LabeledPOMDP, model_from_rows, off_by_more_than_rounding
from ..model.problem import Problem
from ..model.product import build_product
from ..model.secret import partition_of
from ..model.tables import decimal_fraction, exact_tables_or_reason
from ..model.time import TimeConvention
from .file_format import DEFAULT_FIELDS, FORMAT, WILDCARD

# writing, re-exported: ``from exact.io.model_file import problem_to_dict`` keeps working
from .write import automaton_to_dict, dump_problem, dumps, problem_to_dict

_TOP_LEVEL = {
    "format": True,
    "name": False,
    "description": False,
    "states": True,
    "actions": True,
    "observations": True,
    "propositions": True,
    "initial": True,
    "labels": False,
    "transitions": True,
    "emissions": True,
    "automaton": False,
    "task": False,
    "secret": False,
    "convention": False,
    "controller_actions": False,
    "defaults": False,
    "available": False,
    "initial_observation": False,
    "secret_classes": False,
    "observer": False,
    "controller": False,
}  # key -> required; "automaton", or "task" (with an optional "secret") in its place, is checked on its own
_AUTOMATON = {"states": True, "initial": True, "final": True, "secret": True, "transitions": True}
_EDGE = {"guard": False, "labels": False, "to": True}
#: ``defaults`` keys (:data:`~exact.io.file_format.DEFAULT_FIELDS`), each with its Problem default.
_PROBLEM_DEFAULTS = {f.name: f.default for f in dataclasses.fields(Problem) if f.name in DEFAULT_FIELDS}
#: A probability written as a string: a decimal (``0.25``, ``1e-3``) or a fraction (``1/3``), ASCII digits only, no
#: underscores, no spaces, exponents of at most 4 digits.
_NUMBER_TEXT = re.compile(r"-?(?:[0-9]+/[0-9]+|(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]{1,4})?)")
#: Longest integer literal (in digits) and longest probability string a model file may hold.
MAX_INTEGER_DIGITS = 100
MAX_NUMBER_CHARACTERS = 400
#: Largest whole number a ``defaults`` field may hold (the horizon is bounded again, by the engines).
MAX_DEFAULT = MAX_HORIZON
_PLAIN_KEY = re.compile(r"[A-Za-z0-9_*\-]+")


@dataclass(frozen=True)
class AutomatonSpec:
    """The ``automaton`` field as read: ``transitions[q]`` is a tuple of ``(guard, target)`` pairs, in file order."""

    states: tuple[str, ...]
    initial: str
    final: tuple[str, ...]
    secret: tuple[str, ...]
    transitions: Mapping[str, tuple]
    #: a categorical secret on DFA states (``"secret"`` given as a list of DFA-state lists): {class: DFA states}
    secret_classes: Mapping[str, tuple[str, ...]] | None = None


@dataclass(frozen=True)
class ModelSpec:
    """A model file as read, before the product is built.

    ``model`` is the labeled POMDP of the file's probabilities (each read as the exact Fraction it is written as,
    ``"*"`` expanded so every action has its table, rounded once to floats); ``model.exact`` keeps those Fractions as
    the one table of probabilities (:mod:`exact.model.tables`) when every row sums to exactly 1, and ``exact_missing`` says
    why not otherwise. When
    the file gives LTLf formulas, ``task`` and ``secret`` hold them and ``automaton`` is their translation (a
    categorical secret's formulas: ``secret`` is their tuple). ``secret_classes`` = ``{class: DFA states}`` for a
    categorical secret (from a list of formulas, a list of DFA-state lists, or the ``secret_classes``
    field), None for the bit F_sec.
    ``renormalised`` lists the JSON paths of the rows whose exact sum is not 1 (but within the tolerance): ``model``
    holds them divided by their sum, and the model has no exact numbers (``exact_missing`` names the first such row),
    so exact arithmetic refuses it.
    """

    source: str
    name: str
    description: str
    states: tuple[str, ...]
    actions: tuple[str, ...]
    observations: tuple[str, ...]
    propositions: tuple[str, ...]
    labels: Mapping[str, frozenset]
    automaton: AutomatonSpec
    convention: TimeConvention
    controller_actions: tuple[str, ...]
    defaults: Mapping[str, Any]
    model: LabeledPOMDP
    dfa: DFA
    task: str | None = None
    secret: str | tuple[str, ...] | None = None
    secret_classes: Mapping[str, tuple[str, ...]] | None = None
    #: an initial-state secret ``{class: model states}`` (``"secret": {"initial": ...}``), see build_product
    initial_classes: Mapping[str, tuple[str, ...]] | None = None
    #: what the observer sees and what the controller reads (:class:`~exact.model.problem.Problem`)
    observer: str = "observations+actions"
    controller_reads: str = "observations"
    #: an observation known before the first action (Storm's models), see :attr:`Problem.initial_observation`
    initial_observation: str | None = None
    renormalised: tuple[str, ...] = ()
    #: why ``model.exact`` is None (the number that is not exact, or the row that does not sum to exactly 1)
    exact_missing: str = ""

    def problem(self) -> Problem:
        """The :class:`~exact.model.problem.Problem`: the product of ``model`` and ``dfa`` (paper semantics) with this
        file's convention, controller actions and defaults."""
        try:
            product = build_product(
                self.model, self.dfa, convention=self.convention, initial_classes=self.initial_classes
            )
            if self.secret_classes is not None:
                product = product.with_dfa_secret(self.dfa.states, self.secret_classes)
        except ExactError as err:
            raise InvalidModelFile(f"{self.source}: {err}") from err
        return Problem(
            exact_missing=self.exact_missing,
            name=self.name,
            product=product,
            controller_actions=self.controller_actions,
            model=self.model,
            dfa=self.dfa,
            description=self.description,
            initial_observation=self.initial_observation,
            renormalised=self.renormalised,
            observer=self.observer,
            controller_reads=self.controller_reads,
            **self.defaults,
        )


# ----------------------------------------------------------------------------------------------------- reading


def load_problem(path: str | Path) -> Problem:
    """Read the model file at ``path`` into a :class:`~exact.model.problem.Problem` (see the module docstring).

    Raises :class:`InvalidModelFile` naming the file and the field at fault; invalid JSON syntax is reported with
    its line and column.
    """
    return read_model(path).problem()


def read_model(path: str | Path) -> ModelSpec:
    """Read and validate the model file at ``path`` into a :class:`ModelSpec` (the exact tables and the model)."""
    path = Path(path)
    return parse_model(_json_file(path, "model file", nesting=6), source=str(path), default_name=path.stem)


def _json_file(path: Path, what: str, *, nesting: int):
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
            object_pairs_hook=_JSONObject.from_pairs,
            parse_constant=_reject_constant,
            parse_float=_JSONFloat.parse,
            parse_int=_parse_int,
        )
    except json.JSONDecodeError as err:
        raise InvalidModelFile(f"{path}:{err.lineno}:{err.colno}: invalid JSON: {err.msg}") from err
    except _NonFiniteNumber as err:
        raise InvalidModelFile(f"{path}: invalid JSON: {err} is not a JSON number") from err
    except RecursionError:
        raise InvalidModelFile(
            f"{path}: invalid JSON: arrays or objects nested too deeply for the JSON reader "
            f"(a {what} needs {nesting} levels)"
        ) from None


def memory_label(name) -> str:
    """A memory state's name as policy files write it: a tuple of observation names (a last-K memory) as
    ``"(o1, o2)"`` (``"()"`` for the empty one), any other name as ``str(name)``."""
    return "(" + ", ".join(map(str, name)) + ")" if isinstance(name, tuple) else str(name)


def load_policy(path: str | Path, controller, problem: Problem | None = None):
    """A fixed policy by names, read from the JSON file at ``path`` (:func:`policy_from_dict`)."""
    path = Path(path)
    return policy_from_dict(_json_file(path, "policy file", nesting=2), controller, problem, source=str(path))


def policy_from_dict(data: Mapping, controller, problem: Problem | None = None, *, source: str = "<dict>"):
    """The :class:`~exact.model.controllers.TabularController` on ``controller``'s memory given by names,
    ``{"memory or state name": {"action": probability, ...}, ...}`` (docs/model-format.md, "Policy files"):

    - keys are memory names as :func:`memory_label` writes them (``"()"``, ``"(green)"``, ``"(green, none)"`` for
      the last-K controller), or, for a :class:`~exact.model.controllers.StateController`, product state names (``"s|q"``)
      or model state names (the row then holds for every product state (s, q) of that s; needs ``problem``, whose
      model and product name them);
      ``"*"`` is the row of every memory or state not listed; a row not given (and no ``"*"``) is an error;
    - probabilities as in model files (numbers, or strings ``"1/3"``), each row summing to 1 within 1e-9 over the
      controller's actions (actions not listed have probability 0). Rows that sum to exactly 1 stay exact
      Fractions, so the rational engine can use the table.

    Raises :class:`InvalidModelFile` naming ``source`` and the key at fault."""
    from ..model.controllers import TabularController, controller_reads

    reader = _Reader(source)
    given = reader.obj(data, "")
    names = [memory_label(n) for n in getattr(controller, "memory_names", range(controller.n_memory))]
    by_state = controller_reads(controller) == "state"
    index = {name: [x] for x, name in enumerate(names)}
    if by_state and problem is not None and problem.model is not None:
        for x, pair in enumerate(problem.product.origin):
            model_state = problem.model.states[pair[0]] if pair is not None else None
            if model_state is not None and model_state not in names:  # a product state's own name wins
                index.setdefault(model_state, []).append(x)
    rows: dict[int, tuple] = {}
    default = None
    for key, value in given.items():
        row = reader.distribution(value, _join("", key), controller.actions, "action")
        entries = tuple(row.get(a, Fraction(0)) for a in controller.actions)
        if sum(entries) != 1:  # within the tolerance only: floats (the table then sums within it)
            entries = tuple(float(p) for p in entries)
        if key == WILDCARD:
            default = entries
            continue
        if key not in index:
            kind = "state" if by_state else "memory state"
            known = ", ".join(names[:8]) + (", ..." if len(names) > 8 else "")
            raise reader.fail(_join("", key), f"unknown {kind} {key!r} (the controller's: {known})")
        for x in index[key]:
            if x in rows:
                raise reader.fail(
                    _join("", key), f"the row of {names[x]!r} is given twice (by name and by its model state)"
                )
            rows[x] = entries
    missing = [names[x] for x in range(len(names)) if x not in rows]
    if missing and default is None:
        raise reader.fail(
            "",
            f"no row for {missing[0]!r}"
            + (f" and {len(missing) - 1} more" if len(missing) > 1 else "")
            + ' (give every row, or a default "*")',
        )
    table = [rows.get(x, default) for x in range(len(names))]
    try:
        return TabularController(controller, tuple(table))
    except InvalidModel as err:
        raise InvalidModelFile(f"{source}: {err}") from None


def problem_from_dict(data: Mapping, *, source: str = "<dict>") -> Problem:
    """The :class:`~exact.model.problem.Problem` described by ``data``, the content of a model file as Python objects;
    ``source`` names it in error messages."""
    return parse_model(data, source=source).problem()


def parse_model(data: Mapping, *, source: str = "<dict>", default_name: str = "model") -> ModelSpec:
    """Validate ``data`` (a model file's content) and build its :class:`ModelSpec`; ``default_name`` is used when
    the file has no ``name``. Raises :class:`InvalidModelFile` naming ``source`` and the JSON path at fault."""
    return _Reader(source).model(data, default_name)


class _NonFiniteNumber(ValueError):
    pass


class _JSONFloat(float):
    """A JSON number with a fraction or exponent, remembering how it was written (``1e-400`` reads as the float
    0.0, but is not 0)."""

    text: str = ""

    @classmethod
    def parse(cls, text: str) -> _JSONFloat:
        number = cls(text)
        number.text = text
        return number


class _HugeInteger:
    """A JSON integer literal too long to be any number of a model file (kept as text: Python refuses to convert
    integers of more than 4300 digits, and nothing in a model file needs more than :data:`MAX_INTEGER_DIGITS`)."""

    def __init__(self, text: str):
        self.text = text

    def __repr__(self) -> str:
        return f"an integer of {len(self.text.lstrip('-'))} digits"


def _parse_int(text: str) -> int | _HugeInteger:
    return _HugeInteger(text) if len(text) > MAX_INTEGER_DIGITS else int(text)


def _reject_constant(name: str):
    raise _NonFiniteNumber(name)


class _JSONObject(dict):
    """A JSON object that remembers the keys the file repeats (``json`` would silently keep the last value)."""

    repeated: tuple[str, ...] = ()

    @classmethod
    def from_pairs(cls, pairs: list[tuple[str, Any]]) -> _JSONObject:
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


def _join(path: str, key: str | int) -> str:
    """The JSON path of ``key`` (an object key or a list index) inside ``path``."""
    if isinstance(key, int):
        return f"{path}[{key}]"
    part = key if _PLAIN_KEY.fullmatch(key) else None
    if part is None:
        return f"{path}[{json.dumps(key)}]"
    return f"{path}.{part}" if path else part


def _describe_names(names: Iterable[str], limit: int = 8) -> str:
    names = list(names)
    shown = ", ".join(names[:limit])
    return shown + (f", ... ({len(names)} in all)" if len(names) > limit else "") if names else "none"


class _Reader:
    """Validation of one model file; every method takes the JSON path of the value it reads."""

    def __init__(self, source: str):
        self.source = source
        self.renormalised: list[str] = []  # JSON paths of the rows whose exact sum is not 1

    def fail(self, path: str, message: str) -> InvalidModelFile:
        return InvalidModelFile(f"{self.source}: {path or '(top level)'}: {message}")

    # --- generic values

    def obj(self, value: Any, path: str, fields: Mapping[str, bool] | None = None) -> Mapping:
        """``value`` as a JSON object; with ``fields`` (key -> required), unknown and missing keys are errors."""
        if not isinstance(value, Mapping):
            raise self.fail(path, f"must be a JSON object, not {_json_type(value)}")
        repeated = getattr(value, "repeated", ())
        if repeated:
            raise self.fail(_join(path, repeated[0]), "key appears twice in this object")
        for key in value:
            if not isinstance(key, str):
                raise self.fail(path, f"key {key!r} is not a string")
        if fields is not None:
            for key in value:
                if key not in fields:
                    close = difflib.get_close_matches(key, list(fields), n=1)
                    hint = f"did you mean {close[0]!r}? " if close else ""
                    raise self.fail(_join(path, key), f"unknown key ({hint}allowed: {', '.join(fields)})")
            for key, required in fields.items():
                if required and key not in value:
                    raise self.fail(_join(path, key), "required field is missing")
        return value

    def array(self, value: Any, path: str) -> list:
        if not isinstance(value, list):
            raise self.fail(path, f"must be a JSON array, not {_json_type(value)}")
        return value

    def string(self, value: Any, path: str) -> str:
        if not isinstance(value, str):
            raise self.fail(path, f"must be a string, not {_json_type(value)}")
        return value

    def names(self, value: Any, path: str, kind: str, *, allow_empty: bool = False) -> tuple[str, ...]:
        """A list of distinct names, each non-empty, printable and without leading or trailing whitespace."""
        items = self.array(value, path)
        if not items and not allow_empty:
            raise self.fail(path, f"the model needs at least one {kind}")
        out: dict[str, None] = {}
        for i, item in enumerate(items):
            name = self.string(item, _join(path, i))
            problem = name_problem(name)
            if problem:
                raise self.fail(_join(path, i), f"{kind} name {shown(name)} {problem}")
            if name in out:
                raise self.fail(_join(path, i), f"{kind} {name!r} is declared twice")
            out[name] = None
        return tuple(out)

    def ref(self, value: Any, path: str, known: Sequence[str], kind: str) -> str:
        """A name that must be one of ``known``."""
        name = self.string(value, path)
        if name not in known:
            raise self.fail(path, f"unknown {kind} {name!r} ({kind}s: {_describe_names(known)})")
        return name

    def keys(self, mapping: Mapping, path: str, known: Sequence[str], kind: str) -> None:
        for key in mapping:
            if key not in known:
                raise self.fail(_join(path, key), f"unknown {kind} {key!r} ({kind}s: {_describe_names(known)})")

    def probability(self, value: Any, path: str) -> Fraction:
        """A JSON number (by its shortest decimal form: ``0.1`` is 1/10), or a string holding a fraction or decimal,
        as an exact Fraction in [0, 1] that a float can hold: non-finite, huge, non-ASCII and underscored forms
        are refused, and so is a positive probability that underflows to 0.0 (``1e-400``)."""
        if isinstance(value, bool) or not isinstance(value, (int, float, str)):
            raise self.fail(path, f'a probability must be a number or a string such as "1/3", not {_json_type(value)}')
        text = (
            value
            if isinstance(value, str)
            else (getattr(value, "text", "") or repr(value))
            if isinstance(value, float)
            else None
        )
        if text is not None and (len(text) > MAX_NUMBER_CHARACTERS or not _NUMBER_TEXT.fullmatch(text)):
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

    def distribution(self, value: Any, path: str, domain: Sequence[str], kind: str) -> dict[str, Fraction]:
        """``{name: probability}`` over ``domain`` (names not listed have probability 0), summing to 1 within
        :data:`~exact.model.pomdp.ROW_SUM_TOLERANCE`; a row whose floats sum to 1 only within the tolerance, not within
        rounding, is recorded in ``renormalised`` (the float model divides it by its exact sum)."""
        row = {key: self.probability(p, _join(path, key)) for key, p in self.obj(value, path).items()}
        self.keys(row, path, domain, kind)
        if not row:
            raise self.fail(path, "row is empty (its probabilities must sum to 1)")
        total = sum(row.values())
        if not abs(total - 1) <= ROW_SUM_TOLERANCE:
            raise self.fail(path, f"row sums to {float(total):.12g} (must be 1 within {ROW_SUM_TOLERANCE})")
        if off_by_more_than_rounding(sum(float(p) for p in row.values()), len(row)):
            self.renormalised.append(path)
        return row

    # --- fields

    def model(self, data: Any, default_name: str) -> ModelSpec:
        if "format" not in self.obj(data, ""):  # checked first: a JSON file of another kind is told so
            raise self.fail("format", f'required field is missing (a model file has "format": "{FORMAT}")')
        fmt = self.string(data["format"], "format")
        if fmt != FORMAT:
            raise self.fail("format", f"unsupported format {fmt!r} (this version reads {FORMAT!r})")
        data = self.obj(data, "", _TOP_LEVEL)
        name = self.string(data.get("name", default_name), "name")
        description = self.string(data.get("description", ""), "description")
        states = self.names(data["states"], "states", "state")
        actions = self.names(data["actions"], "actions", "action")
        if WILDCARD in actions:
            raise self.fail(
                _join("actions", actions.index(WILDCARD)),
                f"{WILDCARD!r} is reserved (it means 'every other action'); rename the action",
            )
        observations = self.names(data["observations"], "observations", "observation")
        propositions = self.names(data["propositions"], "propositions", "proposition", allow_empty=True)
        for i, p in enumerate(propositions):
            if not PROPOSITION.fullmatch(p) or p in RESERVED:
                raise self.fail(
                    _join("propositions", i),
                    f"proposition {p!r} cannot be used in a guard or a formula "
                    "(use letters, digits and '_', not starting with a digit; "
                    f"not one of the reserved words {', '.join(RESERVED)})",
                )
        initial = self.distribution(data["initial"], "initial", states, "state")
        labels = self.labels(data.get("labels", {}), "labels", states, propositions)
        available = (
            self.available(data["available"], "available", actions, observations) if "available" in data else None
        )
        initial_observation = (
            self.ref(data["initial_observation"], "initial_observation", observations, "observation")
            if "initial_observation" in data
            else None
        )
        partial = available is not None
        transitions = self.table(data["transitions"], "transitions", actions, states, states, "state", partial)
        emissions = self.table(data["emissions"], "emissions", actions, states, observations, "observation", partial)
        if partial:
            self.complete_rows(
                transitions, emissions, initial, actions, states, observations, available, initial_observation
            )
        initial_classes = None
        if isinstance(data.get("secret"), Mapping):  # an initial-state secret: {"initial": {class: states}}
            initial_classes = self.initial_classes(data["secret"], "secret", states, initial)
            data = {k: v for k, v in data.items() if k != "secret"}
        formulas = self.formulas(data, propositions)
        automaton = None if formulas else self.automaton(data["automaton"], "automaton", propositions)
        if initial_classes is not None and automaton is not None and (automaton.secret or automaton.secret_classes):
            raise self.fail(
                "secret",
                "the secret is given twice: the initial-state secret replaces the automaton's "
                "'secret' (leave it empty: [])",
            )
        if automaton is not None:
            self.product_names(states, automaton.states)
        written = self.string(data.get("convention", TimeConvention.OBSERVE_LAST.value), "convention")
        try:
            convention = TimeConvention(written)
        except ValueError:
            raise self.fail(
                "convention",
                f"unknown convention {shown(written)} (known: {', '.join(c.value for c in TimeConvention)})",
            ) from None
        controller_actions = actions
        if "controller_actions" in data:
            controller_actions = self.names(data["controller_actions"], "controller_actions", "controller action")
            for i, a in enumerate(controller_actions):
                self.ref(a, _join("controller_actions", i), actions, "action")
        defaults = self.defaults(data.get("defaults", {}), "defaults", convention)

        # the file's own numbers, exact when every entry is and every row sums to exactly 1 (exact.model.tables)
        exact, exact_missing = exact_tables_or_reason(states, actions, observations, transitions, emissions, initial)
        model = self.build(
            "(model)",
            lambda: model_from_rows(
                states, actions, observations, propositions, initial, labels, transitions, emissions, available, exact
            ),
        )
        secret_classes = None
        if formulas and isinstance(formulas.get("secret"), tuple):
            dfa, secret_classes = self.build(
                "secret", lambda: task_classes_dfa(formulas["task"], formulas["secret"], propositions)
            )
            automaton = _automaton_spec(dfa)
        elif formulas:
            dfa = self.build("task", lambda: task_secret_dfa(formulas["task"], formulas.get("secret"), propositions))
            automaton = _automaton_spec(dfa)
        else:
            dfa = self.build("automaton", lambda: _dfa(automaton, propositions), automaton.states)
            secret_classes = automaton.secret_classes
        if "secret_classes" in data:
            secret_classes = self.secret_classes(data["secret_classes"], "secret_classes", automaton, formulas)
        return ModelSpec(
            source=self.source,
            name=name,
            description=description,
            states=states,
            actions=actions,
            observations=observations,
            propositions=propositions,
            labels=labels,
            automaton=automaton,
            convention=convention,
            controller_actions=controller_actions,
            defaults=defaults,
            model=model,
            dfa=dfa,
            task=formulas.get("task"),
            secret=formulas.get("secret"),
            initial_observation=initial_observation,
            renormalised=tuple(self.renormalised),
            secret_classes=secret_classes,
            initial_classes=initial_classes,
            exact_missing=exact_missing,
            observer=self.choice(data, "observer", ("observations+actions", "observations")),
            controller_reads=self.choice(data, "controller", ("observations", "state")),
        )

    def product_names(self, states: Sequence[str], dfa_states: Sequence[str]) -> None:
        """Refuse a model state and a DFA state whose product name ``"s|q"`` is another pair's (``"goal|x"`` with
        ``"qn"``, and ``"goal"`` with ``"x|qn"``)."""
        if not any("|" in q for q in dfa_states) or not any("|" in s for s in states):
            return  # a collision needs a '|' on both sides
        seen: dict[str, tuple[int, int]] = {}
        for i, s in enumerate(states):
            for j, q in enumerate(dfa_states):
                pair = seen.setdefault(f"{s}|{q}", (i, j))
                if pair != (i, j):
                    raise self.fail(
                        _join("automaton.states", j),
                        f"DFA state {q!r} with model state {s!r} "
                        f"(states[{i}]) names the product state {s + '|' + q!r}, as DFA state "
                        f"{dfa_states[pair[1]]!r} does with model state {states[pair[0]]!r} "
                        f"(states[{pair[0]}]); rename one of them",
                    )

    def build(self, path: str, make: Callable, dfa_states: Sequence[str] = ()):
        """Run a constructor, turning its InvalidModel / InvalidAutomaton into InvalidModelFile at ``path``.

        For the DFA, the completeness and determinism errors name a DFA state; the path then points at that
        state's transitions."""
        try:
            return make()
        except (InvalidModel, InvalidAutomaton) as err:
            message = str(err)
            for q in dfa_states:
                if f"DFA state {q!r} " in message:
                    path = _join(_join(path, "transitions"), q)
                    break
            raise self.fail(path, message) from err

    def formulas(self, data: Mapping, propositions: Sequence[str]) -> dict[str, str]:
        """``{"task": ..., "secret": ...}`` when the file gives LTLf formulas in place of ``automaton``, each
        parsed against ``propositions``; ``{}`` when it gives ``automaton``."""
        given = [key for key in ("task", "secret") if key in data]
        if "automaton" in data:
            if given:
                raise self.fail(
                    given[0],
                    "the DFA is given twice: use either 'automaton' or the LTLf formulas "
                    "'task' (and 'secret'), not both",
                )
            return {}
        if "task" not in data:
            raise self.fail(
                "automaton",
                "required field is missing (or give the task as an LTLf formula in 'task', and the secret in 'secret')",
            )
        out = {}
        for key in given:
            if key == "secret" and isinstance(data[key], list):  # a categorical secret: one formula a class
                texts = tuple(self.string(f, _join(key, i)) for i, f in enumerate(data[key]))
                for i, text in enumerate(texts):
                    self.formula(text, _join(key, i), propositions)
                if len(texts) < 2:
                    raise self.fail(key, "a list of secret formulas needs at least two (one a class)")
                out[key] = texts
                continue
            out[key] = self.string(data[key], key)
            self.formula(out[key], key, propositions)
        return out

    def formula(self, text: str, path: str, propositions: Sequence[str]) -> None:
        try:
            parse_formula(text, propositions)
        except InvalidAutomaton as err:
            raise self.fail(path, str(err)) from None

    def choice(self, data: Mapping, key: str, known: tuple[str, ...]) -> str:
        """``data[key]``, one of ``known`` (default: the first)."""
        value = self.string(data.get(key, known[0]), key)
        if value not in known:
            raise self.fail(key, f"unknown {key} {shown(value)} (known: {', '.join(map(repr, known))})")
        return value

    def initial_classes(self, value: Mapping, path: str, states: Sequence[str], initial: Mapping) -> dict:
        """``{"initial": {"class": ["model state", ...], ...}}``: the secret is the class of s_0; every state of
        positive initial probability in exactly one class (checked, naming the state)."""
        given = self.obj(value, path, {"initial": True})
        where = _join(path, "initial")
        classes = self.obj(given["initial"], where)
        out = {}
        seen: dict[str, str] = {}
        for name in classes:
            out[name] = self.names(classes[name], _join(where, name), "model state")
            for i, state in enumerate(out[name]):
                self.ref(state, _join(_join(where, name), i), states, "state")
                if seen.setdefault(state, name) != name:
                    raise self.fail(
                        _join(where, name),
                        f"the initial secret classes are not mutually exclusive: "
                        f"state {state!r} is in class {seen[state]!r} and in class "
                        f"{name!r}",
                    )
        if len(out) < 2:
            raise self.fail(where, "an initial-state secret needs at least two classes")
        for state in states:
            if initial.get(state, 0) > 0 and state not in seen:
                raise self.fail(
                    where,
                    f"the initial secret classes do not cover the initial states: {state!r} "
                    f"(initial probability {initial[state]}) is in none of "
                    f"{', '.join(map(repr, out))}",
                )
        return out

    def secret_classes(self, value: Any, path: str, automaton: AutomatonSpec, formulas: Mapping) -> dict:
        """``{"class": ["DFA state", ...], ...}``: a categorical secret on the automaton's states, mutually exclusive
        and covering (checked, naming the state); only with ``automaton``, whose ``secret`` it replaces."""
        if formulas:
            raise self.fail(
                path,
                "secret classes on DFA states need the DFA as 'automaton' (with LTLf formulas, "
                "give the classes as a list of formulas in 'secret')",
            )
        if automaton.secret_classes is not None or automaton.secret:
            raise self.fail(
                path,
                "the secret is given twice: 'secret_classes' replaces the automaton's 'secret' (leave it empty: [])",
            )
        given = self.obj(value, path)
        classes = {name: self.names(given[name], _join(path, name), "DFA state", allow_empty=True) for name in given}
        try:
            partition_of(automaton.states, classes, what="DFA state")
        except InvalidModel as err:
            raise self.fail(path, str(err)) from None
        return classes

    def labels(self, value: Any, path: str, states: Sequence[str], propositions: Sequence[str]) -> dict:
        given = self.obj(value, path)
        self.keys(given, path, states, "state")
        out = {}
        for s in states:
            if s not in given:
                out[s] = frozenset()
                continue
            where = _join(path, s)
            items = self.array(given[s], where)
            props = [self.ref(p, _join(where, i), propositions, "proposition") for i, p in enumerate(items)]
            for i, p in enumerate(props):
                if p in props[:i]:
                    raise self.fail(_join(where, i), f"proposition {p!r} is listed twice")
            out[s] = frozenset(props)
        return out

    def available(self, value: Any, path: str, actions: Sequence[str], observations: Sequence[str]) -> dict:
        """``{observation: [action, ...]}``: the actions available right after that observation."""
        given = self.obj(value, path)
        self.keys(given, path, observations, "observation")
        out = {}
        for o, acts in given.items():
            where = _join(path, o)
            names = self.names(acts, where, "available action")
            for i, a in enumerate(names):
                self.ref(a, _join(where, i), actions, "action")
            out[o] = names
        return out

    def complete_rows(
        self,
        transitions: dict,
        emissions: dict,
        initial: Mapping,
        actions: Sequence[str],
        states: Sequence[str],
        observations: Sequence[str],
        available: Mapping,
        initial_observation: str | None,
    ) -> None:
        """With ``available``, a state needs rows only for the actions available after an observation that can
        precede it (every action at the start, or those after ``initial_observation``): found by a fixpoint from
        the initial states; a missing needed row is an error naming why it is needed, the other missing rows
        become self-loops emitting the first observation (no controller honouring the mask takes them)."""
        after = {o: set(available.get(o, actions)) for o in observations}
        start = after[initial_observation] if initial_observation else set(actions)
        allowed: dict[str, set] = {s: set() for s in states}
        queue = [(s, a, "at the start") for s in initial for a in sorted(start, key=actions.index)]
        while queue:
            s, a, reason = queue.pop()
            if a in allowed[s]:
                continue
            allowed[s].add(a)
            for table, path in ((transitions, "transitions"), (emissions, "emissions")):
                if s not in table[a]:
                    raise self.fail(
                        _join(_join(path, a), s), f"no row for state {s!r}: action {a!r} is available there ({reason})"
                    )
            for o in emissions[a][s]:
                for s2 in transitions[a][s]:
                    queue += [(s2, b, f"after observation {o!r}") for b in after[o] if b not in allowed[s2]]
        for a in actions:
            for s in states:
                transitions[a].setdefault(s, {s: Fraction(1)})
                emissions[a].setdefault(s, {observations[0]: Fraction(1)})

    def table(
        self,
        value: Any,
        path: str,
        actions: Sequence[str],
        states: Sequence[str],
        domain: Sequence[str],
        kind: str,
        partial: bool = False,
    ) -> dict:
        """``{action: {state: row}}`` with the ``"*"`` entry expanded; every state needs a row under every action
        (``partial``: rows may be missing, see :meth:`complete_rows`)."""
        given = self.obj(value, path)
        for key in given:
            if key != WILDCARD:
                self.ref(key, _join(path, key), actions, "action")
        missing = [a for a in actions if a not in given]
        if missing and WILDCARD not in given:
            raise self.fail(
                path, f"no entry for action {missing[0]!r}, and no {WILDCARD!r} entry for the actions not listed"
            )
        if WILDCARD in given and not missing:
            raise self.fail(_join(path, WILDCARD), "every action has its own entry, so this entry is never used")
        parsed = {}
        for key, rows in given.items():
            where = _join(path, key)
            rows = self.obj(rows, where)
            self.keys(rows, where, states, "state")
            for s in states:
                if s not in rows and not partial:
                    needed = (
                        f" (it stands for action{'s' if len(missing) > 1 else ''} {', '.join(missing)})"
                        if key == WILDCARD
                        else ""
                    )
                    raise self.fail(where, f"no row for state {s!r}{needed}")
            parsed[key] = {s: self.distribution(rows[s], _join(where, s), domain, kind) for s in states if s in rows}
        return {a: dict(parsed[a if a in given else WILDCARD]) for a in actions}

    def automaton(self, value: Any, path: str, propositions: Sequence[str]) -> AutomatonSpec:
        given = self.obj(value, path, _AUTOMATON)
        states = self.names(given["states"], _join(path, "states"), "DFA state")
        initial = self.ref(given["initial"], _join(path, "initial"), states, "DFA state")
        sets, secret_classes = {}, None
        written = given["secret"]
        if isinstance(written, list) and written and all(isinstance(c, list) for c in written):
            where = _join(path, "secret")  # a categorical secret: a list of DFA-state lists, one a class
            classes = {
                "{" + ", ".join(self.names(c, _join(where, i), "DFA state")) + "}": tuple(c)
                for i, c in enumerate(written)
            }
            try:
                partition_of(states, classes, what="DFA state")
            except InvalidModel as err:
                raise self.fail(where, str(err)) from None
            secret_classes = classes
            given = {**given, "secret": written[0]}
        for field in ("final", "secret"):
            where = _join(path, field)
            sets[field] = self.names(given[field], where, "DFA state", allow_empty=True)
            for i, q in enumerate(sets[field]):
                self.ref(q, _join(where, i), states, "DFA state")
        where = _join(path, "transitions")
        rows = self.obj(given["transitions"], where)
        self.keys(rows, where, states, "DFA state")
        transitions = {}
        for q in states:
            if q not in rows:
                raise self.fail(where, f"no entry for DFA state {q!r} (every state needs its outgoing edges)")
            edges = self.array(rows[q], _join(where, q))
            if not edges:
                raise self.fail(_join(where, q), "no outgoing edges (the DFA must be complete)")
            transitions[q] = tuple(
                self.edge(e, _join(_join(where, q), i), states, propositions) for i, e in enumerate(edges)
            )
        return AutomatonSpec(
            states=states,
            initial=initial,
            final=sets["final"],
            secret=sets["secret"],
            transitions=transitions,
            secret_classes=secret_classes,
        )

    def edge(self, value: Any, path: str, states: Sequence[str], propositions: Sequence[str]) -> tuple:
        given = self.obj(value, path, _EDGE)
        if ("guard" in given) == ("labels" in given):
            raise self.fail(path, "an edge needs exactly one of 'guard' (a formula) and 'labels' (a list of labels)")
        target = self.ref(given["to"], _join(path, "to"), states, "DFA state")
        if "guard" in given:
            where = _join(path, "guard")
            guard = self.string(given["guard"], where)
            try:
                parse_guard(guard, propositions)
            except InvalidAutomaton as err:
                raise self.fail(where, str(err)) from None
            return guard, target
        where = _join(path, "labels")
        labels = []
        for i, label in enumerate(self.array(given["labels"], where)):
            items = self.array(label, _join(where, i))
            labels.append(
                frozenset(
                    self.ref(p, _join(_join(where, i), j), propositions, "proposition") for j, p in enumerate(items)
                )
            )
        if not labels:
            raise self.fail(where, "an empty list of labels matches nothing (the empty label is [[]])")
        return tuple(labels), target

    def defaults(self, value: Any, path: str, convention: TimeConvention) -> dict:
        given = self.obj(value, path, dict.fromkeys(DEFAULT_FIELDS, False))
        out = dict(_PROBLEM_DEFAULTS)
        least_horizon = convention.least_horizon
        checks = {
            "horizon": (True, least_horizon, f"a whole number >= {least_horizon} (for {convention.value})"),
            "memory": (True, 0, "a whole number >= 0"),
            "iterations": (True, 0, "a whole number >= 0"),
            "alpha": (False, None, "a finite number"),
            "step": (False, 0, "a finite number > 0"),
        }
        for key, v in given.items():
            whole, least, rule = checks[key]
            ok = isinstance(v, (int, float)) and not isinstance(v, bool)
            if ok and whole:
                ok = isinstance(v, int) and least <= v <= MAX_DEFAULT
            elif ok:
                try:
                    ok = math.isfinite(float(v)) and (least is None or v > least)
                except OverflowError:  # an integer beyond the floats
                    ok = False
            if not ok:
                raise self.fail(
                    _join(path, key),
                    f"{shown(v)} is not valid: must be {rule}" + (f" (at most {MAX_DEFAULT:,})" if whole else ""),
                )
            out[key] = int(v) if whole else float(v)
        return out


def _json_type(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, _HugeInteger):
        return repr(value)
    if isinstance(value, (int, float)):
        return f"the number {shown(value)}"
    if isinstance(value, str):
        return f"the string {shown(value)}"
    if isinstance(value, list):
        return "an array"
    return "an object" if isinstance(value, Mapping) else type(value).__name__


def _automaton_spec(dfa: DFA) -> AutomatonSpec:
    """The ``automaton`` field that describes ``dfa`` (built with formula-string guards, as the translator's)."""
    return AutomatonSpec(
        states=dfa.states,
        initial=dfa.initial,
        final=tuple(q for q in dfa.states if q in dfa.final),
        secret=tuple(q for q in dfa.states if q in dfa.secret),
        transitions={q: tuple(tuple(edge) for edge in dfa.transitions[q]) for q in dfa.states},
    )


def _dfa(automaton: AutomatonSpec, propositions: Sequence[str]) -> DFA:
    return DFA(
        states=automaton.states,
        initial=automaton.initial,
        transitions={q: list(edges) for q, edges in automaton.transitions.items()},
        final=frozenset(automaton.final),
        secret=frozenset(automaton.secret),
        propositions=tuple(propositions),
    )


__all__ = [
    "FORMAT",
    "WILDCARD",
    "AutomatonSpec",
    "ModelSpec",
    "load_problem",
    "read_model",
    "problem_from_dict",
    "parse_model",
    "load_policy",
    "policy_from_dict",
    "memory_label",
    "problem_to_dict",
    "dump_problem",
    "dumps",
    "automaton_to_dict",
]
