"""The task and the secret of a model file: the DFA under ``automaton``, or LTLf formulas in ``task`` and
``secret`` in its place (translated by :mod:`exact.logic.ltlf`), and the categorical secrets (``docs/model-format.md``,
``docs/secrets.md``): a list of formulas or of DFA-state lists, ``secret_classes`` on DFA states, or the class of
the initial state (``"secret": {"initial": ...}``)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import NamedTuple

from ..errors import InvalidAutomaton, InvalidModel
from ..logic.dfa import DFA, parse_guard
from ..logic.ltlf import parse_formula, task_classes_dfa, task_secret_dfa
from ..model.secret import partition_of
from ._json import JSONReader, join

_AUTOMATON = {"states": True, "initial": True, "final": True, "secret": True, "transitions": True}
_EDGE = {"guard": False, "labels": False, "to": True}

#: A DFA guard as a model file writes it: a formula string, or a tuple of labels (each a set of propositions).
Guard = str | tuple[frozenset[str], ...]
#: The secret formulas: one (the bit F_sec), a tuple of them (a categorical secret, one a class), or none.
SecretFormulas = str | tuple[str, ...] | None


@dataclass(frozen=True)
class AutomatonSpec:
    """The ``automaton`` field as read: ``transitions[q]`` is a tuple of ``(guard, target)`` pairs, in file order."""

    states: tuple[str, ...]
    initial: str
    final: tuple[str, ...]
    secret: tuple[str, ...]
    transitions: Mapping[str, tuple[tuple[Guard, str], ...]]
    #: a categorical secret on DFA states (``"secret"`` given as a list of DFA-state lists): {class: DFA states}
    secret_classes: Mapping[str, tuple[str, ...]] | None = None


class TaskSecret(NamedTuple):
    """The task and secret section of a model file, under the names of :class:`~exact.io.model_file.ModelSpec`."""

    automaton: AutomatonSpec
    dfa: DFA
    task: str | None
    secret: SecretFormulas
    secret_classes: Mapping[str, tuple[str, ...]] | None
    initial_classes: Mapping[str, tuple[str, ...]] | None


class TaskReader(JSONReader):
    """The reader of the task and secret fields (:meth:`task_and_secret`)."""

    def task_and_secret(
        self,
        data: Mapping[str, object],
        states: Sequence[str],
        propositions: Sequence[str],
        initial: Mapping[str, Fraction],
    ) -> TaskSecret:
        """The DFA (given, or translated from the formulas) and the secret, checked against the model's
        ``states``, ``propositions`` and ``initial`` distribution."""
        initial_classes = None
        if isinstance(data.get("secret"), Mapping):  # an initial-state secret: {"initial": {class: states}}
            initial_classes = self.initial_classes(data["secret"], "secret", states, initial)
            data = {k: v for k, v in data.items() if k != "secret"}
        task, secret = self.formulas(data, propositions)
        if task is None:
            given = self.automaton(data["automaton"], "automaton", propositions)
            if initial_classes is not None and (given.secret or given.secret_classes):
                raise self.fail(
                    "secret",
                    "the secret is given twice: the initial-state secret replaces the automaton's "
                    "'secret' (leave it empty: [])",
                )
            self.product_names(states, given.states)
            dfa = self.built("automaton", lambda: dfa_of(given, propositions), given.states)
            automaton, secret_classes = given, given.secret_classes
        elif isinstance(secret, tuple):
            classes = secret
            dfa, secret_classes = self.built("secret", lambda: task_classes_dfa(task, classes, propositions))
            automaton = automaton_spec(dfa)
        else:
            single = secret
            dfa = self.built("task", lambda: task_secret_dfa(task, single, propositions))
            automaton, secret_classes = automaton_spec(dfa), None
        if "secret_classes" in data:
            secret_classes = self.secret_classes(data["secret_classes"], "secret_classes", automaton, task is not None)
        return TaskSecret(automaton, dfa, task, secret, secret_classes, initial_classes)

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
                        join("automaton.states", j),
                        f"DFA state {q!r} with model state {s!r} "
                        f"(states[{i}]) names the product state {s + '|' + q!r}, as DFA state "
                        f"{dfa_states[pair[1]]!r} does with model state {states[pair[0]]!r} "
                        f"(states[{pair[0]}]); rename one of them",
                    )

    def formulas(self, data: Mapping[str, object], propositions: Sequence[str]) -> tuple[str | None, SecretFormulas]:
        """``(task, secret)`` when the file gives LTLf formulas in place of ``automaton``, each parsed against
        ``propositions`` (a list of secret formulas as a tuple); ``(None, None)`` when it gives ``automaton``."""
        given = [key for key in ("task", "secret") if key in data]
        if "automaton" in data:
            if given:
                raise self.fail(
                    given[0],
                    "the DFA is given twice: use either 'automaton' or the LTLf formulas "
                    "'task' (and 'secret'), not both",
                )
            return None, None
        if "task" not in data:
            raise self.fail(
                "automaton",
                "required field is missing (or give the task as an LTLf formula in 'task', and the secret in 'secret')",
            )
        task = self.formula(data["task"], "task", propositions)
        written = data.get("secret")
        if written is None and "secret" not in data:
            return task, None
        if not isinstance(written, list):  # the bit F_sec
            return task, self.formula(written, "secret", propositions)
        texts = tuple(self.formula(f, join("secret", i), propositions) for i, f in enumerate(written))
        if len(texts) < 2:  # a categorical secret: one formula a class
            raise self.fail("secret", "a list of secret formulas needs at least two (one a class)")
        return task, texts

    def formula(self, value: object, path: str, propositions: Sequence[str]) -> str:
        """An LTLf formula over ``propositions``, as its text."""
        text = self.string(value, path)
        try:
            parse_formula(text, propositions)
        except InvalidAutomaton as err:
            raise self.fail(path, str(err)) from None
        return text

    def initial_classes(
        self, value: object, path: str, states: Sequence[str], initial: Mapping[str, Fraction]
    ) -> dict[str, tuple[str, ...]]:
        """``{"initial": {"class": ["model state", ...], ...}}``: the secret is the class of s_0; every state of
        positive initial probability in exactly one class (checked, naming the state)."""
        given = self.obj(value, path, {"initial": True})
        where = join(path, "initial")
        classes = self.obj(given["initial"], where)
        out = {}
        seen: dict[str, str] = {}
        for name in classes:
            out[name] = self.names(classes[name], join(where, name), "model state")
            for i, state in enumerate(out[name]):
                self.ref(state, join(join(where, name), i), states, "state")
                if seen.setdefault(state, name) != name:
                    raise self.fail(
                        join(where, name),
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

    def secret_classes(
        self, value: object, path: str, automaton: AutomatonSpec, from_formulas: bool
    ) -> dict[str, tuple[str, ...]]:
        """``{"class": ["DFA state", ...], ...}``: a categorical secret on the automaton's states, mutually exclusive
        and covering (checked, naming the state); only with ``automaton``, whose ``secret`` it replaces."""
        if from_formulas:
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
        classes = {name: self.names(given[name], join(path, name), "DFA state", allow_empty=True) for name in given}
        self.partition(automaton.states, classes, path)
        return classes

    def partition(self, states: tuple[str, ...], classes: Mapping[str, tuple[str, ...]], path: str) -> None:
        """Refuse ``classes`` unless they partition the DFA ``states``."""
        try:
            partition_of(states, classes, what="DFA state")
        except InvalidModel as err:
            raise self.fail(path, str(err)) from None

    def automaton(self, value: object, path: str, propositions: Sequence[str]) -> AutomatonSpec:
        given = self.obj(value, path, _AUTOMATON)
        states = self.names(given["states"], join(path, "states"), "DFA state")
        initial = self.ref(given["initial"], join(path, "initial"), states, "DFA state")
        sets, secret_classes = {}, None
        written = given["secret"]
        if isinstance(written, list) and written and all(isinstance(c, list) for c in written):
            where = join(path, "secret")  # a categorical secret: a list of DFA-state lists, one a class
            secret_classes = {}
            for i, c in enumerate(written):
                members = self.names(c, join(where, i), "DFA state")
                secret_classes["{" + ", ".join(members) + "}"] = members
            self.partition(states, secret_classes, where)
            given = {**given, "secret": written[0]}
        for field in ("final", "secret"):
            where = join(path, field)
            sets[field] = self.names(given[field], where, "DFA state", allow_empty=True)
            for i, q in enumerate(sets[field]):
                self.ref(q, join(where, i), states, "DFA state")
        return AutomatonSpec(
            states=states,
            initial=initial,
            final=sets["final"],
            secret=sets["secret"],
            transitions=self.edges(given["transitions"], join(path, "transitions"), states, propositions),
            secret_classes=secret_classes,
        )

    def edges(
        self, value: object, where: str, states: Sequence[str], propositions: Sequence[str]
    ) -> dict[str, tuple[tuple[Guard, str], ...]]:
        """The ``transitions`` of the automaton: every state's outgoing edges, at least one each."""
        rows = self.obj(value, where)
        self.keys(rows, where, states, "DFA state")
        transitions = {}
        for q in states:
            if q not in rows:
                raise self.fail(where, f"no entry for DFA state {q!r} (every state needs its outgoing edges)")
            edges = self.array(rows[q], join(where, q))
            if not edges:
                raise self.fail(join(where, q), "no outgoing edges (the DFA must be complete)")
            transitions[q] = tuple(
                self.edge(e, join(join(where, q), i), states, propositions) for i, e in enumerate(edges)
            )
        return transitions

    def edge(self, value: object, path: str, states: Sequence[str], propositions: Sequence[str]) -> tuple[Guard, str]:
        given = self.obj(value, path, _EDGE)
        if ("guard" in given) == ("labels" in given):
            raise self.fail(path, "an edge needs exactly one of 'guard' (a formula) and 'labels' (a list of labels)")
        target = self.ref(given["to"], join(path, "to"), states, "DFA state")
        if "guard" in given:
            where = join(path, "guard")
            guard = self.string(given["guard"], where)
            try:
                parse_guard(guard, propositions)
            except InvalidAutomaton as err:
                raise self.fail(where, str(err)) from None
            return guard, target
        where = join(path, "labels")
        labels = []
        for i, label in enumerate(self.array(given["labels"], where)):
            items = self.array(label, join(where, i))
            labels.append(
                frozenset(
                    self.ref(p, join(join(where, i), j), propositions, "proposition") for j, p in enumerate(items)
                )
            )
        if not labels:
            raise self.fail(where, "an empty list of labels matches nothing (the empty label is [[]])")
        return tuple(labels), target


def automaton_spec(dfa: DFA) -> AutomatonSpec:
    """The ``automaton`` field that describes ``dfa`` (built with formula-string guards, as the translator's)."""
    return AutomatonSpec(
        states=dfa.states,
        initial=dfa.initial,
        final=tuple(q for q in dfa.states if q in dfa.final),
        secret=tuple(q for q in dfa.states if q in dfa.secret),
        transitions={q: tuple((guard, target) for guard, target in dfa.transitions[q]) for q in dfa.states},
    )


def dfa_of(automaton: AutomatonSpec, propositions: Sequence[str]) -> DFA:
    """The :class:`~exact.logic.dfa.DFA` of the ``automaton`` field over the model's ``propositions``."""
    return DFA(
        states=automaton.states,
        initial=automaton.initial,
        transitions={q: list(edges) for q, edges in automaton.transitions.items()},
        final=frozenset(automaton.final),
        secret=frozenset(automaton.secret),
        propositions=tuple(propositions),
    )
