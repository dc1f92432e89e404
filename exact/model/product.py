"""Product POMDP (paper, Definition 4), the object every engine consumes.

M = (V, O, A, Delta, E, mu_0, F, F_sec) with, in the paper's semantics,

    Delta((s', q') | (s, q), a) = P(s' | s, a)  where  q' = delta(q, L(s')),
    v_0 = (s_0, delta(iota, L(s_0))),  s_0 ~ mu_0,
    E(o | (s, q), a) = E(o | s, a),   F = S x F_dfa,   F_sec = S x F_sec,dfa.

Index order, as in :mod:`exact.model.pomdp`: ``transition[a][v, v2] = Delta(v2 | v, a)`` (CSR),
``emission[a, v, o]``, ``initial[v]``; ``final[v]`` and ``secret[v]`` are boolean masks; ``partition`` (optional)
makes the secret a categorical one, a :class:`~exact.model.secret.SecretPartition` of the states into k named
classes (its class 0 is ``secret``); without it the secret is the paper's bit, :attr:`ProductPOMDP.secret_classes`
= (F_sec, not F_sec). :func:`build_product` keeps only the part reachable from the initial states (``available``,
the per-observation action sets, is the model's), and ``origin[v] = (s, q)`` maps each product state back to its
model and DFA states (``None`` for states that have no such pair, e.g. the sinks of the authors-code example).

A product may carry its probabilities' exact numbers, ``exact`` (:class:`~exact.model.tables.Tables` of Fractions, over
product states), for exact arithmetic (:mod:`exact.engines.rational`, :mod:`exact.engines.symbolic`, exact exports):
:func:`build_product` maps the model's exact rows (``model.exact``) with its floats, by the same state map, so they
are carried forward from the model's source; :func:`product_from_exact` builds a product from exact rows by name;
:func:`decimal_product` reads a float product's floats as decimals (:func:`exact.model.tables.decimal_tables`).

A product carries its time convention (``convention``, :class:`~exact.model.time.TimeConvention`): which decisions a
horizon has and where W_T and Z_T are read. The paper's Definition 4 is read with ``observe-last`` (the default of
:func:`build_product`); the authors-code example and model files set their own. Engines read it from the product;
the same arrays under the other convention are another problem (:meth:`ProductPOMDP.with_convention`).
"""

from __future__ import annotations

import copy
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from .._validation import check_names
from ..errors import InvalidModel
from ..logic.dfa import DFA
from ._reachable import check_factors, explore, initial_secret_classes, mapped_exact, start, state_names
from .pomdp import LabeledPOMDP, TabularPOMDP
from .secret import SecretPartition, binary_partition, partition_of
from .tables import Tables, check_floats, decimal_tables, exact_tables, float_arrays
from .time import TimeConvention


@dataclass(frozen=True, eq=False)
class ProductPOMDP(TabularPOMDP):
    """A product POMDP M = (V, O, A, Delta, E, mu_0, F, F_sec): what the engines evaluate (paper, Definition 4).

    ::

        transition[a][v, v2] = Delta(v2 | v, a),   emission[a, v, o] = E(o | v, a),   initial[v] = mu_0(v),
        final[v] = [v in F],   secret[v] = [v in F_sec]

    Usually built by :func:`build_product` from a :class:`~exact.model.pomdp.LabeledPOMDP` and a
    :class:`~exact.logic.dfa.DFA`; the tables are checked as a labeled POMDP's are.

    Parameters
    ----------
    states, actions, observations, transition, emission, initial
        As for :class:`~exact.model.pomdp.LabeledPOMDP`, over the product states v: Delta(v2 | v, a) is
        ``transition[a][v, v2]``, E(o | v, a) is ``emission[a, v, o]``.
    final, secret : array_like of bool
        ``(V,)`` masks of F and F_sec.
    origin : tuple, optional
        ``origin[v] = (s, q)``, the model and DFA state indices of v (``None`` for a state without such a pair).
    convention : TimeConvention or str, optional
        The time convention the product is read under (default observe-last).
    available : mapping, optional
        ``{observation: [actions]}``, as for :class:`~exact.model.pomdp.LabeledPOMDP`.
    partition : SecretPartition, optional
        A categorical secret over the states; its class 0 must be ``secret``.
    exact : Tables, optional
        The exact numbers of the tables, checked against the floats (:func:`exact.model.tables.check_floats`).

    Raises
    ------
    InvalidModel
        If a table, mask, origin, convention or partition is malformed.

    Examples
    --------
    >>> import exact
    >>> product = exact.load_example("uav-ground-robot").product
    >>> product.n_states, product.n_actions, product.n_observations
    (59, 3, 7)
    >>> int(product.final.sum()), int(product.secret.sum())
    (25, 34)
    >>> product.convention.value
    'observe-last'
    """

    final: NDArray[np.bool_]
    secret: NDArray[np.bool_]
    origin: tuple[tuple[int, int] | None, ...] = ()
    convention: TimeConvention = TimeConvention.OBSERVE_LAST
    available: Mapping[str, Sequence[str]] | None = None
    partition: SecretPartition | None = None
    exact: Tables | None = None

    def __post_init__(self) -> None:
        self._check_tables(self.available, self.exact, state_symbol="v", transition_symbol="Delta")
        N = len(self.states)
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
            _check_partition(self.partition, masks["secret"], self.states)
        object.__setattr__(self, "final", masks["final"])
        object.__setattr__(self, "secret", masks["secret"])
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "convention", convention)

    @property
    def secret_classes(self) -> SecretPartition:
        """The secret as a partition of the states: ``partition``, or the binary (F_sec, not F_sec)."""
        return self.partition if self.partition is not None else binary_partition(self.secret)

    def with_secret(self, partition: SecretPartition | Mapping) -> ProductPOMDP:
        """The same product with the categorical secret ``partition`` (a
        :class:`~exact.model.secret.SecretPartition`, or ``{class name: product state names}``, checked mutually
        exclusive and covering); ``secret`` becomes its first class. A new object; this one is unchanged."""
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
            SecretPartition(
                by_dfa.names,
                np.array([by_dfa.class_of[pair[1]] for pair in self.origin if pair is not None], dtype=np.intp),
            )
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


def _check_partition(partition: SecretPartition, secret: NDArray[np.bool_], states: tuple[str, ...]) -> None:
    """Refuse a ``partition`` that is not a :class:`SecretPartition` of the states whose class 0 is ``secret``."""
    if not isinstance(partition, SecretPartition):
        raise InvalidModel(f"partition must be a SecretPartition; got {type(partition).__name__}")
    if len(partition.class_of) != len(states):
        raise InvalidModel(
            f"the secret partition classifies {len(partition.class_of)} states; the product has {len(states)}"
        )
    wrong = np.flatnonzero((partition.class_of == 0) != secret)
    if wrong.size:
        raise InvalidModel(
            f"secret must be the states of the partition's first class "
            f"{partition.names[0]!r}; state {states[int(wrong[0])]!r} disagrees "
            f"(ProductPOMDP.with_secret sets both)"
        )


def _replaced(product: ProductPOMDP, **fields: object) -> ProductPOMDP:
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
    initial_classes: Mapping[str, Iterable[str]] | None = None,
) -> ProductPOMDP:
    """The reachable part of the product of a labeled POMDP and a DFA (paper, Definition 4).

    ::

        Delta((s', q') | (s, q), a) = P(s' | s, a)  where  q' = delta(q, L(s')),
        v_0 = (s_0, delta(iota, L(s_0))),   E(o | (s, q), a) = E(o | s, a),   F = S x F_dfa,   F_sec = S x F_sec,dfa

    States are numbered in breadth-first order from the initial states (taken in model-state order), successors in
    (action, next-state) order; names are ``"s|q"``. The model's exact numbers (``model.exact``) are mapped along
    with its floats, and its ``available`` is kept.

    Parameters
    ----------
    model : LabeledPOMDP
        The labeled POMDP.
    dfa : DFA
        The automaton; its propositions must be the model's.
    convention : TimeConvention or str, optional
        The time convention of the product (default observe-last, the paper's reading of Definition 4).
    initial_classes : mapping, optional
        ``{class: model states}`` makes the secret the class of the *initial* state, C = C(s_0) (H(C(s_0) | Y);
        docs/secrets.md): every initial state in exactly one class. The states are then the reachable (c, s, q),
        named ``"c:s|q"``, with c never changing, and the secret is the partition by c. The product has at most k
        times the states of the plain one.

    Returns
    -------
    ProductPOMDP
        The reachable product, with ``origin[v] = (s, q)``.

    Raises
    ------
    InvalidArgument
        If ``model`` or ``dfa`` has the wrong type.
    InvalidModel
        If the DFA reads a proposition the model does not declare, two product states get one name, or the
        initial classes are not mutually exclusive and covering.

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> product = exact.build_product(problem.model, problem.dfa)
    >>> product.n_states, product.states[0]
    (59, 'g0u5t0|q1')
    >>> product.origin[0]
    (10, 1)
    """
    check_factors(model, dfa)
    class_names, class_of_initial = initial_secret_classes(model, initial_classes)
    index, keys, rows = explore(model, dfa, class_of_initial)
    N = len(keys)
    transition = []
    for entries in rows:
        r, c, p = zip(*entries, strict=True)
        transition.append(sp.csr_array((p, (r, c)), shape=(N, N)))
    initial = np.zeros(N)
    for s0 in np.flatnonzero(model.initial > 0):
        initial[index[start(model, dfa, class_of_initial, int(s0))]] += model.initial[s0]
    final_q = {dfa.index(q) for q in dfa.final}
    secret_q = {dfa.index(q) for q in dfa.secret}
    partition = SecretPartition(class_names, np.array([c for c, _, _ in keys], dtype=np.intp)) if class_names else None
    return ProductPOMDP(
        states=state_names(model, dfa, keys, class_names),
        actions=model.actions,
        observations=model.observations,
        transition=tuple(transition),
        emission=model.emission[:, [s for _, s, _ in keys], :],
        initial=initial,
        final=np.array([q in final_q for _, _, q in keys], dtype=bool),
        secret=np.array([q in secret_q for _, _, q in keys], dtype=bool)
        if partition is None
        else partition.class_of == 0,
        origin=tuple((s, q) for _, s, q in keys),
        convention=TimeConvention(convention),
        partition=partition,
        available=model.available,
        exact=None if model.exact is None else mapped_exact(model, dfa, model.exact, index, keys, class_of_initial),
    )


def product_from_exact(
    states: Sequence[str],
    actions: Sequence[str],
    observations: Sequence[str],
    transition: object,
    emission: object,
    initial: object,
    final: ArrayLike,
    secret: ArrayLike,
    *,
    origin: tuple[tuple[int, int] | None, ...] = (),
    convention: TimeConvention | str = TimeConvention.OBSERVE_LAST,
    available: Mapping[str, Sequence[str]] | None = None,
) -> ProductPOMDP:
    """A product POMDP from exact rows: ``exact`` holds the numbers, the floats are the nearest floats to them.

    ::

        product.transition[a][v, v2] = float(Delta(v2 | v, a)),   product.exact = exact_tables(...)

    Parameters
    ----------
    states, actions, observations : sequence of str
        The product's names.
    transition, emission, initial
        Rows as :func:`exact.model.tables.exact_tables` takes them (mappings by name or index, or sequences in
        order) of exact numbers summing to exactly 1.
    final, secret : array_like of bool
        The masks of F and F_sec.
    origin, convention, available
        As for :class:`ProductPOMDP`.

    Returns
    -------
    ProductPOMDP

    Raises
    ------
    NotRational
        If a number is not exact.
    InvalidModel
        If a row does not sum to exactly 1, or the product is malformed.

    Examples
    --------
    >>> from fractions import Fraction
    >>> from exact import product_from_exact
    >>> delta = [[{"v0": Fraction(1, 3), "v1": Fraction(2, 3)}, {"v1": 1}]]
    >>> emit, final, secret = [[{"o": 1}, {"o": 1}]], [False, True], [False, False]
    >>> product = product_from_exact(["v0", "v1"], ["a"], ["o"], delta, emit, {"v0": 1}, final, secret)
    >>> product.exact.transition[0][0]
    ((0, Fraction(1, 3)), (1, Fraction(2, 3)))
    >>> round(float(product.transition[0][0, 1]), 6)
    0.666667
    """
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
        final=np.asarray(final, dtype=bool) if _booleans(final) else np.asarray(final),
        secret=np.asarray(secret, dtype=bool) if _booleans(secret) else np.asarray(secret),
        origin=origin,
        convention=TimeConvention(convention),
        available=available,
        exact=tables,
    )


def _booleans(mask: object) -> bool:
    """Whether ``mask`` is a sequence of booleans (then it becomes a boolean array; anything else is left to the
    product's own check, which names it)."""
    return isinstance(mask, Iterable) and all(isinstance(m, (bool, np.bool_)) for m in mask)


def decimal_product(product: ProductPOMDP) -> ProductPOMDP:
    """The product with exact numbers read from its floats as decimals (0.1 is 1/10).

    ::

        decimal_product(product).exact = decimal_tables(product),   each p read as decimal_fraction(p)

    For a product whose exact numbers are not known (:func:`exact.model.tables.decimal_tables`); one that has them
    (``exact``) is returned as it is.

    Parameters
    ----------
    product : ProductPOMDP

    Returns
    -------
    ProductPOMDP
        A new product (this one is unchanged) whose ``exact`` holds the decimals.

    Raises
    ------
    InvalidModel
        If a row of decimals does not sum to exactly 1 (naming it).

    Examples
    --------
    >>> import exact
    >>> model = exact.LabeledPOMDP(("s",), ("a",), ("o0", "o1"), [[[1.0]]], [[[0.3, 0.7]]], [1.0], (), [()])
    >>> dfa = exact.DFA(("q0",), "q0", {"q0": [("true", "q0")]}, final=("q0",), secret=())
    >>> product = exact.build_product(model, dfa)
    >>> product.exact is None
    True
    >>> exact.decimal_product(product).exact.emission[0][0]
    ((0, Fraction(3, 10)), (1, Fraction(7, 10)))
    """
    if product.exact is not None:
        return product
    return _replaced(product, exact=decimal_tables(product))
