"""JSON model files, reading: a labeled POMDP and its DFA in one file, read into a :class:`~exact.model.problem.Problem`
(writing is :mod:`exact.io.write`, its functions re-exported here).

The format, ``"exact-perception/1"``, is documented field by field in ``docs/model-format.md``. In short: names of
states, actions, observations and propositions; ``initial``, ``labels``; ``transitions[action][state][next]`` and
``emissions[action][state][observation]`` (``"*"`` stands for every action without its own entry); the DFA under
``automaton``, or an LTLf ``task`` formula and optionally a ``secret`` formula in its place (translated by
:func:`exact.logic.ltlf.task_secret_dfa`); optionally ``convention``, ``controller_actions`` and ``defaults``. The
product is :func:`exact.model.product.build_product` (the paper's Definition 4).

Probabilities are JSON numbers or strings holding a fraction or decimal (``"1/3"``, ``"0.25"``). Each is parsed to a
:class:`fractions.Fraction` (a JSON number by its shortest decimal form, so ``0.1`` is ``1/10``); the exact tables
stay in :class:`ModelSpec`, while the model itself is built with floats.

Every malformed file raises :class:`~exact.errors.InvalidModelFile`, whose message is ``"<source>: <JSON path>:
<what is wrong>"``, e.g. ``model.json: transitions.b.s1: row sums to 0.9 (must be 1 within 1e-09)``.

Public functions: :func:`load_problem`, :func:`read_model`, :func:`problem_from_dict`, :func:`parse_model` (read);
re-exported from :mod:`exact.io.write`: :func:`problem_to_dict`, :func:`dump_problem`, :func:`dumps`,
:func:`automaton_to_dict` (write). The strict JSON and its reader by JSON path are :mod:`exact.io._json`, the task
and secret fields :mod:`exact.io._task_secret`; policy files are :mod:`exact.io.policy_file`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any, NamedTuple

from .._validation import MAX_HORIZON, shown
from ..errors import ExactError, InvalidModelFile
from ..logic._grammar import PROPOSITION
from ..logic.dfa import DFA
from ..logic.ltlf.syntax import RESERVED
from ..model.pomdp import LabeledPOMDP, model_from_rows
from ..model.problem import Problem
from ..model.product import build_product
from ..model.tables import exact_tables_or_reason
from ..model.time import TimeConvention
from ._json import join, json_file
from ._task_secret import AutomatonSpec, TaskReader
from .file_format import DEFAULT_FIELDS, FORMAT, WILDCARD

# writing, re-exported: ``from exact.io.model_file import problem_to_dict`` keeps working
from .write import automaton_to_dict, dump_problem, dumps, problem_to_dict

#: The top-level keys, each with whether it is required; "automaton", or "task" (with an optional "secret") in its
#: place, is checked on its own.
_TOP_LEVEL = {
    key: key in ("format", "states", "actions", "observations", "propositions", "initial", "transitions", "emissions")
    for key in (
        "format name description states actions observations propositions initial labels transitions emissions "
        "automaton task secret convention controller_actions defaults available initial_observation secret_classes "
        "observer controller"
    ).split()
}
#: ``defaults`` keys (:data:`~exact.io.file_format.DEFAULT_FIELDS`), each with its Problem default.
_PROBLEM_DEFAULTS = {f.name: f.default for f in dataclasses.fields(Problem) if f.name in DEFAULT_FIELDS}
#: Largest whole number a ``defaults`` field may hold (the horizon is bounded again, by the engines).
MAX_DEFAULT = MAX_HORIZON
#: A table of the file: ``{action: {state: {next state or observation: probability}}}``.
Table = dict[str, dict[str, dict[str, Fraction]]]


@dataclass(frozen=True)
class ModelSpec:
    """A model file as read, before the product is built.

    ``model`` is the labeled POMDP of the file's probabilities (each read as the exact Fraction it is written as,
    ``"*"`` expanded so every action has its table, rounded once to floats); ``model.exact`` keeps those Fractions
    as the one table of probabilities (:mod:`exact.model.tables`) when every row sums to exactly 1, and
    ``exact_missing`` says why not otherwise. When the file gives LTLf formulas, ``task`` and ``secret`` hold them
    and ``automaton`` is their translation (a categorical secret's formulas: ``secret`` is their tuple).
    ``secret_classes`` = ``{class: DFA states}`` for a categorical secret (from a list of formulas, a list of
    DFA-state lists, or the ``secret_classes`` field), None for the bit F_sec. ``renormalised`` lists the JSON
    paths of the rows whose exact sum is not 1 (but within the tolerance): ``model`` holds them divided by their
    sum, and the model has no exact numbers (``exact_missing`` names the first such row), so exact arithmetic
    refuses it.
    """

    source: str
    name: str
    description: str
    states: tuple[str, ...]
    actions: tuple[str, ...]
    observations: tuple[str, ...]
    propositions: tuple[str, ...]
    labels: Mapping[str, frozenset[str]]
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
        """The :class:`~exact.model.problem.Problem`: the product of ``model`` and ``dfa`` (paper semantics) with
        this file's convention, controller actions and defaults."""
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


def load_problem(path: str | Path) -> Problem:
    """Read the model file at ``path`` into a :class:`~exact.model.problem.Problem`.

    The file (format ``"exact-perception/1"``, ``docs/model-format.md``) holds a labeled POMDP and its DFA, or the
    LTLf formulas of the task and the secret in the DFA's place; the problem's product is the POMDP times the DFA
    (the paper's Definition 4, :func:`exact.model.product.build_product`).

    Parameters
    ----------
    path : str or pathlib.Path
        The JSON model file.

    Returns
    -------
    Problem
        The product with the file's convention, controller actions and defaults (horizon, memory, alpha, step,
        iterations); its exact numbers when every row of the file sums to exactly 1.

    Raises
    ------
    InvalidModelFile
        When the file cannot be read, is not valid JSON (reported with its line and column), or a field is
        malformed; the message is ``"<file>: <JSON path>: <what is wrong>"``.

    Examples
    --------
    >>> from importlib.resources import files
    >>> from exact import evaluate, load_problem
    >>> problem = load_problem(str(files("exact.examples") / "uav-ground-robot-overlapping.json"))
    >>> problem.name, problem.product.n_states, problem.horizon, problem.memory
    ('uav-ground-robot/overlapping/paper', 59, 5, 2)
    >>> controller = problem.controller(problem.memory)
    >>> ev = evaluate(problem.product, controller, controller.zero_parameters(), 3)
    >>> print(f"{ev.entropy_bits:.6f} {ev.success_probability:.6f}")
    0.843755 0.296296
    """
    return read_model(path).problem()


def read_model(path: str | Path) -> ModelSpec:
    """Read and validate the model file at ``path`` into a :class:`ModelSpec` (the exact tables and the model)."""
    path = Path(path)
    return parse_model(json_file(path, "model file", nesting=6), source=str(path), default_name=path.stem)


def problem_from_dict(data: object, *, source: str = "<dict>") -> Problem:
    """The :class:`~exact.model.problem.Problem` described by ``data``, the content of a model file as Python
    objects; ``source`` names it in error messages."""
    return parse_model(data, source=source).problem()


def parse_model(data: object, *, source: str = "<dict>", default_name: str = "model") -> ModelSpec:
    """Validate ``data`` (a model file's content) and build its :class:`ModelSpec`; ``default_name`` is used when
    the file has no ``name``. Raises :class:`InvalidModelFile` naming ``source`` and the JSON path at fault."""
    return _Reader(source).model(data, default_name)


class _Names(NamedTuple):
    """The names the file declares."""

    states: tuple[str, ...]
    actions: tuple[str, ...]
    observations: tuple[str, ...]
    propositions: tuple[str, ...]


class _Tables(NamedTuple):
    """The labeled POMDP of the file, and what goes with it."""

    labels: dict[str, frozenset[str]]
    model: LabeledPOMDP
    initial_observation: str | None
    exact_missing: str


class _Conventions(NamedTuple):
    """How the problem is read: time convention, controller actions, defaults, observer and controller."""

    convention: TimeConvention
    controller_actions: tuple[str, ...]
    defaults: dict[str, Any]
    observer: str
    controller_reads: str


class _Reader(TaskReader):
    """Validation of one model file, section by section (:meth:`model`); every method takes the JSON path of the
    value it reads."""

    def model(self, data: object, default_name: str) -> ModelSpec:
        """The sections in order: the header, the declared names, the POMDP's tables, the task and the secret
        (:class:`~exact.io._task_secret.TaskReader`), the conventions."""
        top = self.header(data)
        name = self.string(top.get("name", default_name), "name")
        description = self.string(top.get("description", ""), "description")
        names = self.declared(top)
        initial = self.distribution(top["initial"], "initial", names.states, "state")
        tables = self.pomdp(top, names, initial)
        task = self.task_and_secret(top, names.states, names.propositions, initial)
        conventions = self.conventions(top, names.actions)
        return ModelSpec(
            source=self.source,
            name=name,
            description=description,
            **names._asdict(),
            **tables._asdict(),
            **task._asdict(),
            **conventions._asdict(),
            renormalised=tuple(self.renormalised),
        )

    def header(self, data: object) -> Mapping[str, object]:
        """The top-level object, of this format and with only known keys."""
        if "format" not in self.obj(data, ""):  # checked first: a JSON file of another kind is told so
            raise self.fail("format", f'required field is missing (a model file has "format": "{FORMAT}")')
        top = self.obj(data, "", _TOP_LEVEL)
        fmt = self.string(top["format"], "format")
        if fmt != FORMAT:
            raise self.fail("format", f"unsupported format {fmt!r} (this version reads {FORMAT!r})")
        return top

    def declared(self, data: Mapping[str, object]) -> _Names:
        """The states, actions, observations and propositions; the wildcard is no action, a proposition can
        appear in a guard or a formula."""
        states = self.names(data["states"], "states", "state")
        actions = self.names(data["actions"], "actions", "action")
        if WILDCARD in actions:
            raise self.fail(
                join("actions", actions.index(WILDCARD)),
                f"{WILDCARD!r} is reserved (it means 'every other action'); rename the action",
            )
        observations = self.names(data["observations"], "observations", "observation")
        propositions = self.names(data["propositions"], "propositions", "proposition", allow_empty=True)
        for i, p in enumerate(propositions):
            if not PROPOSITION.fullmatch(p) or p in RESERVED:
                raise self.fail(
                    join("propositions", i),
                    f"proposition {p!r} cannot be used in a guard or a formula "
                    "(use letters, digits and '_', not starting with a digit; "
                    f"not one of the reserved words {', '.join(RESERVED)})",
                )
        return _Names(states, actions, observations, propositions)

    def pomdp(self, data: Mapping[str, object], names: _Names, initial: dict[str, Fraction]) -> _Tables:
        """The labels, the available actions and the tables, and the labeled POMDP they make (exact when every
        number is and every row sums to exactly 1, :mod:`exact.model.tables`)."""
        states, actions, observations, propositions = names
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
        if available is not None:
            self.complete_rows(transitions, emissions, initial, names, available, initial_observation)
        exact, exact_missing = exact_tables_or_reason(states, actions, observations, transitions, emissions, initial)
        model = self.built(
            "(model)",
            lambda: model_from_rows(
                states, actions, observations, propositions, initial, labels, transitions, emissions, available, exact
            ),
        )
        return _Tables(labels, model, initial_observation, exact_missing)

    def conventions(self, data: Mapping[str, object], actions: tuple[str, ...]) -> _Conventions:
        """The time convention, the controller's actions, the defaults, the observer and the controller."""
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
                self.ref(a, join("controller_actions", i), actions, "action")
        return _Conventions(
            convention=convention,
            controller_actions=controller_actions,
            defaults=self.defaults(data.get("defaults", {}), "defaults", convention),
            observer=self.choice(data, "observer", ("observations+actions", "observations")),
            controller_reads=self.choice(data, "controller", ("observations", "state")),
        )

    def choice(self, data: Mapping[str, object], key: str, known: tuple[str, ...]) -> str:
        """``data[key]``, one of ``known`` (default: the first)."""
        value = self.string(data.get(key, known[0]), key)
        if value not in known:
            raise self.fail(key, f"unknown {key} {shown(value)} (known: {', '.join(map(repr, known))})")
        return value

    def labels(
        self, value: object, path: str, states: Sequence[str], propositions: Sequence[str]
    ) -> dict[str, frozenset[str]]:
        """``{state: its propositions}``, every state listed (an empty set where the file gives none)."""
        given = self.obj(value, path)
        self.keys(given, path, states, "state")
        out: dict[str, frozenset[str]] = {}
        for s in states:
            if s not in given:
                out[s] = frozenset()
                continue
            where = join(path, s)
            items = self.array(given[s], where)
            props = [self.ref(p, join(where, i), propositions, "proposition") for i, p in enumerate(items)]
            for i, p in enumerate(props):
                if p in props[:i]:
                    raise self.fail(join(where, i), f"proposition {p!r} is listed twice")
            out[s] = frozenset(props)
        return out

    def available(
        self, value: object, path: str, actions: Sequence[str], observations: Sequence[str]
    ) -> dict[str, tuple[str, ...]]:
        """``{observation: [action, ...]}``: the actions available right after that observation."""
        given = self.obj(value, path)
        self.keys(given, path, observations, "observation")
        out = {}
        for o, acts in given.items():
            where = join(path, o)
            names = self.names(acts, where, "available action")
            for i, a in enumerate(names):
                self.ref(a, join(where, i), actions, "action")
            out[o] = names
        return out

    def complete_rows(
        self,
        transitions: Table,
        emissions: Table,
        initial: Mapping[str, Fraction],
        names: _Names,
        available: Mapping[str, tuple[str, ...]],
        initial_observation: str | None,
    ) -> None:
        """With ``available``, a state needs rows only for the actions available after an observation that can
        precede it (every action at the start, or those after ``initial_observation``): found by a fixpoint from
        the initial states; a missing needed row is an error naming why it is needed, the other missing rows
        become self-loops emitting the first observation (no controller honouring the mask takes them)."""
        states, actions, observations, _ = names
        after = {o: set(available.get(o, actions)) for o in observations}
        start = after[initial_observation] if initial_observation else set(actions)
        allowed: dict[str, set[str]] = {s: set() for s in states}
        queue = [(s, a, "at the start") for s in initial for a in sorted(start, key=actions.index)]
        while queue:
            s, a, reason = queue.pop()
            if a in allowed[s]:
                continue
            allowed[s].add(a)
            for table, path in ((transitions, "transitions"), (emissions, "emissions")):
                if s not in table[a]:
                    raise self.fail(
                        join(join(path, a), s), f"no row for state {s!r}: action {a!r} is available there ({reason})"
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
        value: object,
        path: str,
        actions: Sequence[str],
        states: Sequence[str],
        domain: Sequence[str],
        kind: str,
        partial: bool = False,
    ) -> Table:
        """``{action: {state: row}}`` with the ``"*"`` entry expanded; every state needs a row under every action
        (``partial``: rows may be missing, see :meth:`complete_rows`)."""
        given = self.obj(value, path)
        for key in given:
            if key != WILDCARD:
                self.ref(key, join(path, key), actions, "action")
        missing = [a for a in actions if a not in given]
        if missing and WILDCARD not in given:
            raise self.fail(
                path, f"no entry for action {missing[0]!r}, and no {WILDCARD!r} entry for the actions not listed"
            )
        if WILDCARD in given and not missing:
            raise self.fail(join(path, WILDCARD), "every action has its own entry, so this entry is never used")
        parsed = {}
        for key, written in given.items():
            where = join(path, key)
            rows = self.obj(written, where)
            self.keys(rows, where, states, "state")
            for s in states:
                if s not in rows and not partial:
                    needed = (
                        f" (it stands for action{'s' if len(missing) > 1 else ''} {', '.join(missing)})"
                        if key == WILDCARD
                        else ""
                    )
                    raise self.fail(where, f"no row for state {s!r}{needed}")
            parsed[key] = {s: self.distribution(rows[s], join(where, s), domain, kind) for s in states if s in rows}
        return {a: dict(parsed[a if a in given else WILDCARD]) for a in actions}

    def defaults(self, value: object, path: str, convention: TimeConvention) -> dict[str, Any]:
        """The ``defaults`` fields, each checked (a whole number in its range, or a finite number), over the
        Problem's own defaults."""
        given = self.obj(value, path, dict.fromkeys(DEFAULT_FIELDS, False))
        out = dict(_PROBLEM_DEFAULTS)
        least_horizon = convention.least_horizon
        wholes = {  # key -> (least value, the rule)
            "horizon": (least_horizon, f"a whole number >= {least_horizon} (for {convention.value})"),
            "memory": (0, "a whole number >= 0"),
            "iterations": (0, "a whole number >= 0"),
        }
        reals = {"alpha": (None, "a finite number"), "step": (0.0, "a finite number > 0")}  # key -> (bound, rule)
        for key, v in given.items():
            number = v if isinstance(v, int | float) and not isinstance(v, bool) else math.nan
            whole = key in wholes
            if whole:
                least, rule = wholes[key]
                ok = isinstance(number, int) and least <= number <= MAX_DEFAULT
            else:
                bound, rule = reals[key]
                try:
                    ok = math.isfinite(float(number)) and (bound is None or number > bound)
                except OverflowError:  # an integer beyond the floats
                    ok = False
            if not ok:
                raise self.fail(
                    join(path, key),
                    f"{shown(v)} is not valid: must be {rule}" + (f" (at most {MAX_DEFAULT:,})" if whole else ""),
                )
            out[key] = int(number) if whole else float(number)
        return out


__all__ = [
    "FORMAT",
    "WILDCARD",
    "AutomatonSpec",
    "ModelSpec",
    "load_problem",
    "read_model",
    "problem_from_dict",
    "parse_model",
    "problem_to_dict",
    "dump_problem",
    "dumps",
    "automaton_to_dict",
]
