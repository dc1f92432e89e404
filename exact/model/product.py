"""Product POMDP (paper, Definition 4), the object every engine consumes.

M = (V, O, A, Delta, E, mu_0, F, F_sec) with, in the paper's semantics,

    Delta((s', q') | (s, q), a) = P(s' | s, a)  where  q' = delta(q, L(s')),
    v_0 = (s_0, delta(iota, L(s_0))),  s_0 ~ mu_0,
    E(o | (s, q), a) = E(o | s, a),   F = S x F_dfa,   F_sec = S x F_sec,dfa.

Index order, as in :mod:`exact.model.pomdp`: ``transition[a][v, v2] = Delta(v2 | v, a)`` (CSR), ``emission[a, v, o]``,
``initial[v]``; ``final[v]`` and ``secret[v]`` are boolean masks; ``partition`` (optional) makes the secret a
categorical one, a :class:`~exact.model.secret.SecretPartition` of the states into k named classes (its class 0 is
``secret``); without it the secret is the paper's bit, :attr:`ProductPOMDP.secret_classes` = (F_sec, not F_sec). :func:`build_product` keeps only the part reachable
from the initial states (``available``, the per-observation action sets, is the model's), and ``origin[v] = (s, q)`` maps each product state back to its model and DFA states
(``None`` for states that have no such pair, e.g. the sinks of the authors-code example).

A product may carry its probabilities' exact numbers, ``exact`` (:class:`~exact.model.tables.Tables` of Fractions, over
product states), for exact arithmetic (:mod:`exact.engines.rational`, :mod:`exact.engines.symbolic`, exact exports):
:func:`build_product` maps the model's exact rows (``model.exact``) with its floats, by the same state map, so they
are carried forward from the model's source; :func:`product_from_exact` builds a product from exact rows by name;
:func:`decimal_product` reads a float product's floats as decimals (:func:`exact.model.tables.decimal_tables`).

A product carries its time convention (``convention``, :class:`~exact.engines.result.TimeConvention`): which decisions a
horizon has and where W_T and Z_T are read. The paper's Definition 4 is read with ``observe-last`` (the default of
:func:`build_product`); the authors-code example and model files set their own. Engines read it from the product;
the same arrays under the other convention are another problem (:meth:`ProductPOMDP.with_convention`).
"""

from __future__ import annotations

import copy
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .._validation import check_names
from ..errors import InvalidArgument, InvalidModel
from ..logic.dfa import DFA
from .pomdp import LabeledPOMDP, TabularPOMDP, as_availability, as_emission, as_initial, as_transition_matrices
from .secret import SecretPartition, binary_partition, partition_of
from .tables import Tables, check_floats, decimal_tables, exact_tables, float_arrays
from .time import TimeConvention


@dataclass(frozen=True, eq=False)
class ProductPOMDP(TabularPOMDP):
    """A POMDP with final and secret state sets: what the engines evaluate (see the module docstring)."""

    states: tuple[str, ...]
    actions: tuple[str, ...]
    observations: tuple[str, ...]
    transition: tuple
    emission: np.ndarray
    initial: np.ndarray
    final: np.ndarray
    secret: np.ndarray
    origin: tuple = ()
    convention: TimeConvention = TimeConvention.OBSERVE_LAST
    available: Mapping | None = None
    partition: SecretPartition | None = None
    exact: Tables | None = None

    def __post_init__(self) -> None:
        states = check_names("state", self.states)
        actions = check_names("action", self.actions)
        observations = check_names("observation", self.observations)
        N = len(states)
        transition = as_transition_matrices(self.transition, len(actions), N, actions, states, state_symbol="v")
        emission = as_emission(self.emission, actions, states, observations, state_symbol="v")
        initial = as_initial(self.initial, states)
        masks = {}
        for name in ("final", "secret"):
            mask = np.asarray(getattr(self, name))
            if mask.shape != (N,) or mask.dtype != bool:
                raise InvalidModel(f"{name} must be a boolean mask of shape ({N},); got {mask.dtype} {mask.shape}")
            masks[name] = mask.copy()
            masks[name].setflags(write=False)
        origin = tuple(self.origin) if self.origin is not None else ()
        origin = origin or (None,) * N
        if len(origin) != N:
            raise InvalidModel(f"origin has {len(origin)} entries; the product has {N} states")
        try:
            convention = TimeConvention(self.convention)
        except ValueError:
            raise InvalidModel(
                f"unknown time convention {self.convention!r} (known: {', '.join(c.value for c in TimeConvention)})"
            ) from None
        if self.partition is not None:
            if not isinstance(self.partition, SecretPartition):
                raise InvalidModel(f"partition must be a SecretPartition; got {type(self.partition).__name__}")
            if len(self.partition.class_of) != N:
                raise InvalidModel(
                    f"the secret partition classifies {len(self.partition.class_of)} states; the product has {N}"
                )
            wrong = np.flatnonzero((self.partition.class_of == 0) != masks["secret"])
            if wrong.size:
                raise InvalidModel(
                    f"secret must be the states of the partition's first class "
                    f"{self.partition.names[0]!r}; state {states[int(wrong[0])]!r} disagrees "
                    f"(ProductPOMDP.with_secret sets both)"
                )
        if self.exact is not None:
            check_floats(
                self.exact,
                transition,
                emission,
                initial,
                states,
                actions,
                observations,
                state_symbol="v",
                transition_symbol="Delta",
            )
        for name, value in [
            ("states", states),
            ("actions", actions),
            ("observations", observations),
            ("transition", transition),
            ("emission", emission),
            ("initial", initial),
            ("final", masks["final"]),
            ("secret", masks["secret"]),
            ("origin", origin),
            ("convention", convention),
            ("available", as_availability(self.available, actions, observations)),
        ]:
            object.__setattr__(self, name, value)

    @property
    def secret_classes(self) -> SecretPartition:
        """The secret as a partition of the states: ``partition``, or the binary (F_sec, not F_sec)."""
        return self.partition if self.partition is not None else binary_partition(self.secret)

    def with_secret(self, partition: SecretPartition | Mapping) -> ProductPOMDP:
        """The same product with the categorical secret ``partition`` (a :class:`~exact.model.secret.SecretPartition`, or
        ``{class name: product state names}``, checked mutually exclusive and covering); ``secret`` becomes its
        first class. A new object; this one is unchanged."""
        if not isinstance(partition, SecretPartition):
            partition = partition_of(self.states, partition, what="product state")
        return _replaced(self, secret=partition.class_of == 0, partition=partition)

    def with_dfa_secret(self, dfa_states: tuple, classes: Mapping) -> ProductPOMDP:
        """The categorical secret "which DFA state the run is in" (language-based opacity, H(q_T | Y)): ``classes``
        = ``{class name: DFA state names}``, mutually exclusive and covering ``dfa_states`` (the DFA's state names,
        in the DFA's order); product state v = (s, q) is in the class of q (``origin``)."""
        by_dfa = partition_of(tuple(dfa_states), classes, what="DFA state")
        if any(pair is None for pair in self.origin):
            raise InvalidModel(
                "a secret on DFA states needs every product state's (s, q) origin; this product has states without one"
            )
        return self.with_secret(
            SecretPartition(by_dfa.names, np.array([by_dfa.class_of[q] for _, q in self.origin], dtype=np.intp))
        )

    def with_convention(self, convention: TimeConvention | str) -> ProductPOMDP:
        """The same product under ``convention`` (a new object; this one is unchanged)."""
        convention = TimeConvention(convention)
        if convention is self.convention:
            return self
        return _replaced(self, convention=convention)

    def with_exact(self, tables: Tables) -> ProductPOMDP:
        """The same product with the exact numbers ``tables`` (checked against its floats, as at construction)."""
        check_floats(
            tables,
            self.transition,
            self.emission,
            self.initial,
            self.states,
            self.actions,
            self.observations,
            state_symbol="v",
            transition_symbol="Delta",
        )
        return _replaced(self, exact=tables)


def _replaced(product: ProductPOMDP, **fields) -> ProductPOMDP:
    """A copy of ``product`` with ``fields`` set (the arrays are read-only and already checked; the new values
    are the callers' checked ones)."""
    twin = copy.copy(product)
    for name, value in fields.items():
        if isinstance(value, np.ndarray):
            value = value.copy()
            value.setflags(write=False)
        object.__setattr__(twin, name, value)
    return twin


def build_product(
    model: LabeledPOMDP,
    dfa: DFA,
    *,
    convention: TimeConvention | str = TimeConvention.OBSERVE_LAST,
    initial_classes: Mapping | None = None,
) -> ProductPOMDP:
    """The reachable part of the product of ``model`` and ``dfa`` (paper, Definition 4; see the module docstring),
    under ``convention`` (default observe-last, the paper's reading of Definition 4).

    States are numbered in breadth-first order from the initial states (taken in model-state order), successors in
    (action, next-state) order; names are ``"s|q"``.

    ``initial_classes`` = ``{class: model states}`` makes the secret the class of the *initial* state, C = C(s_0)
    (an initial-state secret, H(C(s_0) | Y); docs/secrets.md): every initial state must be in exactly one class.
    The product then records the class: its states are the reachable (c, s, q), named ``"c:s|q"``, with the moves
    of (s, q) and c never changing, and the secret is the partition by c, so every engine reads C on v_T unchanged.
    Cost: (s, q) is duplicated once per class whose initial states reach it, so the product has at most k times the
    states of the plain one (exactly as many when the classes reach disjoint parts, e.g. a type kept in the state).
    """
    if not isinstance(model, LabeledPOMDP):
        raise InvalidArgument(f"build_product needs a LabeledPOMDP as its model; got {type(model).__name__}")
    if not isinstance(dfa, DFA):
        raise InvalidArgument(f"build_product needs a DFA as its automaton; got {type(dfa).__name__}")
    unknown = sorted(set(dfa.propositions) - set(model.propositions))
    if unknown:
        raise InvalidModel(
            f"the DFA uses proposition {unknown[0]!r}, which the model does not declare "
            f"(model propositions: {', '.join(model.propositions) or 'none'})"
        )
    class_names, class_of_initial = _initial_classes(model, initial_classes)
    iota = dfa.index(dfa.initial)
    index: dict[tuple[int, int, int], int] = {}
    keys: list[tuple[int, int, int]] = []  # (class of the initial state, s, q); class 0 without initial_classes
    queue: deque[tuple[int, int, int]] = deque()

    def visit(key: tuple[int, int, int]) -> int:
        if key not in index:
            index[key] = len(keys)
            keys.append(key)
            queue.append(key)
        return index[key]

    def start(s0: int) -> tuple[int, int, int]:
        return (class_of_initial.get(s0, 0), s0, dfa.step(iota, model.labels[s0]))

    for s0 in np.flatnonzero(model.initial > 0):
        visit(start(int(s0)))
    rows: list[list[tuple[int, int, float]]] = [[] for _ in model.actions]
    while queue:
        c, s, q = queue.popleft()
        v = index[(c, s, q)]
        for a, mat in enumerate(model.transition):
            begin, end = mat.indptr[s], mat.indptr[s + 1]
            for s2, p in zip(mat.indices[begin:end], mat.data[begin:end]):
                v2 = visit((c, int(s2), dfa.step(q, model.labels[s2])))
                rows[a].append((v, v2, float(p)))
    pairs = [(s, q) for _, s, q in keys]
    N = len(pairs)
    transition = []
    for entries in rows:
        r, c, p = zip(*entries)
        transition.append(sp.csr_array((p, (r, c)), shape=(N, N)))
    s_of = np.array([s for s, _ in pairs])
    q_of = [q for _, q in pairs]
    initial = np.zeros(N)
    for s0 in np.flatnonzero(model.initial > 0):
        initial[index[start(int(s0))]] += model.initial[s0]
    final_q = {dfa.index(q) for q in dfa.final}
    secret_q = {dfa.index(q) for q in dfa.secret}
    names = tuple(f"{model.states[s]}|{dfa.states[q]}" for s, q in pairs)
    if class_names:
        names = tuple(f"{class_names[c]}:{name}" for (c, _, _), name in zip(keys, names))
    if len(set(names)) < len(names):
        first: dict[str, tuple[int, int, int]] = {}
        for name, key in zip(names, keys):
            c0, s0, q0 = first.setdefault(name, key)
            if (c0, s0, q0) != key:
                raise InvalidModel(
                    f"model state {model.states[key[1]]!r} with DFA state {dfa.states[key[2]]!r} and model state "
                    f"{model.states[s0]!r} with DFA state {dfa.states[q0]!r} both name the product state {name!r}; "
                    f"rename one of them"
                )
    partition = SecretPartition(class_names, np.array([c for c, _, _ in keys], dtype=np.intp)) if class_names else None
    exact = None
    if model.exact is not None:  # the model's exact rows, by the same map as the floats
        mapped = model.exact
        exact = Tables(
            transition=tuple(
                tuple(
                    tuple(
                        sorted((index[(c, s2, dfa.step(q, model.labels[s2]))], p) for s2, p in mapped.transition[a][s])
                    )
                    for c, s, q in keys
                )
                for a in range(model.n_actions)
            ),
            emission=tuple(tuple(mapped.emission[a][s] for _, s, _ in keys) for a in range(model.n_actions)),
            initial=tuple(sorted((index[start(s0)], p) for s0, p in mapped.initial)),
            exact=True,
        )
    return ProductPOMDP(
        states=names,
        actions=model.actions,
        observations=model.observations,
        transition=tuple(transition),
        emission=model.emission[:, s_of, :],
        initial=initial,
        final=np.array([q in final_q for q in q_of], dtype=bool),
        secret=np.array([q in secret_q for q in q_of], dtype=bool) if partition is None else partition.class_of == 0,
        origin=tuple(pairs),
        convention=convention,
        partition=partition,
        available=model.available,
        exact=exact,
    )


def product_from_exact(
    states,
    actions,
    observations,
    transition,
    emission,
    initial,
    final,
    secret,
    *,
    origin: tuple = (),
    convention: TimeConvention | str = TimeConvention.OBSERVE_LAST,
    available: Mapping | None = None,
) -> ProductPOMDP:
    """A product from exact rows (as :func:`exact.model.tables.exact_tables` takes them: mappings by name or index, or
    sequences in order, of Fractions summing to exactly 1), with ``final`` and ``secret`` as boolean masks; its
    floats are the nearest floats to those numbers, and ``exact`` holds the numbers themselves."""
    states = check_names("state", states)
    tables = exact_tables(
        states, actions, observations, transition, emission, initial, state_symbol="v", transition_symbol="Delta"
    )
    delta, emit, mu = float_arrays(tables, len(states), len(tuple(observations)))
    return ProductPOMDP(
        states=states,
        actions=tuple(actions),
        observations=tuple(observations),
        transition=delta,
        emission=emit,
        initial=mu,
        final=np.asarray(final, dtype=bool) if _booleans(final) else final,
        secret=np.asarray(secret, dtype=bool) if _booleans(secret) else secret,
        origin=origin,
        convention=convention,
        available=available,
        exact=tables,
    )


def _booleans(mask) -> bool:
    """Whether ``mask`` is a sequence of booleans (then it becomes a boolean array; anything else is left to the
    product's own check, which names it)."""
    values = list(mask) if hasattr(mask, "__iter__") else None
    return values is not None and all(isinstance(m, (bool, np.bool_)) for m in values)


def decimal_product(product: ProductPOMDP) -> ProductPOMDP:
    """``product`` with exact numbers read from its floats as decimals (:func:`exact.model.tables.decimal_tables`: 0.1 is
    1/10); a row that then does not sum to exactly 1 raises :class:`~exact.errors.InvalidModel` naming it. For a
    product whose exact numbers are not known; one that has them (``exact``) is returned as it is."""
    if product.exact is not None:
        return product
    return _replaced(product, exact=decimal_tables(product))


def _initial_classes(model: LabeledPOMDP, classes: Mapping | None) -> tuple[tuple[str, ...], dict[int, int]]:
    """The class names and ``{initial model state: class}`` of an initial-state secret (:func:`build_product`);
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
    for s in np.flatnonzero(model.initial > 0):
        if int(s) not in class_of:
            raise InvalidModel(
                f"the initial secret classes do not cover the initial states: {model.states[s]!r} "
                f"(mu_0 = {model.initial[s]:.6g}) is in none of {', '.join(map(repr, names))}"
            )
    SecretPartition(names, np.zeros(1, dtype=np.intp))  # the names' checks
    return names, class_of
