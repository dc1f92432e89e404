"""The reachable part of a product POMDP, explored breadth-first: the work of
:func:`exact.model.product.build_product`.

A product state is built as the key (c, s, q): the class c of its initial state (0 without initial-state classes),
the model state s and the DFA state q. States are numbered in breadth-first order from the initial states (taken in
model-state order), successors in (action, next-state) order.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Mapping

import numpy as np

from ..errors import InvalidArgument, InvalidModel
from ..logic.dfa import DFA
from .pomdp import LabeledPOMDP
from .secret import SecretPartition
from .tables import Tables

#: A state of the product as it is built: (class of the initial state, model state s, DFA state q).
Key = tuple[int, int, int]


def check_factors(model: LabeledPOMDP, dfa: DFA) -> None:
    """Refuse what is not a labeled POMDP and a DFA over its propositions (the product builder)."""
    if not isinstance(model, LabeledPOMDP):
        raise InvalidArgument(f"build_product needs a LabeledPOMDP as its model; got {type(model).__name__}")
    if not isinstance(dfa, DFA):
        raise InvalidArgument(f"build_product needs a DFA as its automaton; got {type(dfa).__name__}")
    unknown = sorted(set(dfa.propositions or ()) - set(model.propositions))
    if unknown:
        raise InvalidModel(
            f"the DFA uses proposition {unknown[0]!r}, which the model does not declare "
            f"(model propositions: {', '.join(model.propositions) or 'none'})"
        )


def start(model: LabeledPOMDP, dfa: DFA, class_of_initial: Mapping[int, int], s0: int) -> Key:
    """The product state of the initial model state ``s0``: (its class, s0, delta(iota, L(s0)))."""
    return (class_of_initial.get(s0, 0), s0, dfa.step(dfa.index(dfa.initial), model.labels[s0]))


def explore(
    model: LabeledPOMDP, dfa: DFA, class_of_initial: Mapping[int, int]
) -> tuple[dict[Key, int], list[Key], list[list[tuple[int, int, float]]]]:
    """``(index, keys, rows)``: the reachable product states breadth-first (``keys[index[key]] == key``) and,
    per action, the transition entries ``(v, v2, p)``."""
    index: dict[Key, int] = {}
    keys: list[Key] = []
    queue: deque[Key] = deque()

    def visit(key: Key) -> int:
        if key not in index:
            index[key] = len(keys)
            keys.append(key)
            queue.append(key)
        return index[key]

    for s0 in np.flatnonzero(model.initial > 0):
        visit(start(model, dfa, class_of_initial, int(s0)))
    rows: list[list[tuple[int, int, float]]] = [[] for _ in model.actions]
    while queue:
        c, s, q = queue.popleft()
        v = index[(c, s, q)]
        for a, mat in enumerate(model.transition):
            begin, end = mat.indptr[s], mat.indptr[s + 1]
            for s2, p in zip(mat.indices[begin:end], mat.data[begin:end], strict=True):
                v2 = visit((c, int(s2), dfa.step(q, model.labels[s2])))
                rows[a].append((v, v2, float(p)))
    return index, keys, rows


def state_names(model: LabeledPOMDP, dfa: DFA, keys: list[Key], class_names: tuple[str, ...]) -> tuple[str, ...]:
    """The product states' names, ``"s|q"`` (``"c:s|q"`` with initial classes), checked to be distinct."""
    names = tuple(f"{model.states[s]}|{dfa.states[q]}" for _, s, q in keys)
    if class_names:
        names = tuple(f"{class_names[c]}:{name}" for (c, _, _), name in zip(keys, names, strict=True))
    if len(set(names)) < len(names):
        first: dict[str, Key] = {}
        for name, key in zip(names, keys, strict=True):
            c0, s0, q0 = first.setdefault(name, key)
            if (c0, s0, q0) != key:
                raise InvalidModel(
                    f"model state {model.states[key[1]]!r} with DFA state {dfa.states[key[2]]!r} and model state "
                    f"{model.states[s0]!r} with DFA state {dfa.states[q0]!r} both name the product state {name!r}; "
                    f"rename one of them"
                )
    return names


def mapped_exact(
    model: LabeledPOMDP,
    dfa: DFA,
    mapped: Tables,
    index: Mapping[Key, int],
    keys: list[Key],
    class_of_initial: Mapping[int, int],
) -> Tables:
    """The model's exact rows ``mapped`` over the product states, by the same map as the floats."""
    return Tables(
        transition=tuple(
            tuple(
                tuple(sorted((index[(c, s2, dfa.step(q, model.labels[s2]))], p) for s2, p in mapped.transition[a][s]))
                for c, s, q in keys
            )
            for a in range(model.n_actions)
        ),
        emission=tuple(tuple(mapped.emission[a][s] for _, s, _ in keys) for a in range(model.n_actions)),
        initial=tuple(sorted((index[start(model, dfa, class_of_initial, s0)], p) for s0, p in mapped.initial)),
        exact=True,
    )


def initial_secret_classes(
    model: LabeledPOMDP, classes: Mapping[str, Iterable[str]] | None
) -> tuple[tuple[str, ...], dict[int, int]]:
    """The class names and ``{initial model state: class}`` of an initial-state secret (the product builder);
    every state with mu_0(s) > 0 in exactly one class, the classes named states of the model."""
    if classes is None:
        return (), {}
    if not isinstance(classes, Mapping) or len(classes) < 2:
        raise InvalidModel("an initial-state secret needs a mapping of at least two classes to model states")
    names = tuple(classes)
    class_of: dict[int, int] = {}
    for c, name in enumerate(names):
        members = classes[name]
        if isinstance(members, (str, bytes)) or not hasattr(members, "__iter__"):
            raise InvalidModel(f"initial secret class {name!r} must list model states; got {members!r}")
        for state in members:
            if state not in model.states:
                raise InvalidModel(f"initial secret class {name!r} names {state!r}, which is not a model state")
            s = model.states.index(state)
            if class_of.setdefault(s, c) != c:
                raise InvalidModel(
                    f"the initial secret classes are not mutually exclusive: model state {state!r} is "
                    f"in class {names[class_of[s]]!r} and in class {name!r}"
                )
    for s0 in np.flatnonzero(model.initial > 0):
        if int(s0) not in class_of:
            raise InvalidModel(
                f"the initial secret classes do not cover the initial states: {model.states[s0]!r} "
                f"(mu_0 = {model.initial[s0]:.6g}) is in none of {', '.join(map(repr, names))}"
            )
    SecretPartition(names, np.zeros(1, dtype=np.intp))  # the names' checks
    return names, class_of


__all__ = ["Key", "check_factors", "explore", "initial_secret_classes", "mapped_exact", "start", "state_names"]
