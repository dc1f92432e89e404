"""Labeled POMDP (paper, Definition 1).

M = <S, O, A, P, E, mu_0, AP, L>. Index order, stated once:

- ``transition[a]`` is a ``scipy.sparse.csr_array`` of shape (|S|, |S|) with ``transition[a][s, s2] = P(s2 | s, a)``;
- ``emission[a, s, o] = E(o | s, a)``: the observation emitted by the state ``s`` that is *left* at this step, under
  the action ``a`` of the same step (this is the paper's ``A_{o|a} = T^a diag(O^a_o)``, where the emitting state is
  the column of ``T^a``);
- ``initial[s] = mu_0(s)``;
- ``labels[s]`` is the set L(s) of atomic propositions true in ``s`` (a plain string is one proposition name).

Every row of P and E and the initial distribution must be finite, in [0, 1] entry by entry, and sum to 1 within
:data:`ROW_SUM_TOLERANCE`; a violation raises :class:`~exact.errors.InvalidModel` naming the state, action and row.
A row whose sum is off by more than float rounding (n entries * machine epsilon) but within the tolerance is
divided by its sum, and named in the model's ``renormalised`` (so no probability downstream exceeds 1 by more than
rounding). Rows are validated vectorised (sparse transitions through their CSR data, :mod:`exact.model._rows`),
so large sparse models stay cheap.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from .._validation import check_names
from ..errors import InvalidModel
from ._rows import (
    ROW_SUM_TOLERANCE,
    as_availability,
    as_emission,
    as_initial,
    as_transition_matrices,
    check_distribution,
    off_by_more_than_rounding,
)
from .tables import Tables, check_floats


def _label(lab: str | Iterable[object], state: str) -> frozenset[str]:
    if isinstance(lab, str):
        return frozenset({lab})
    try:
        return frozenset(str(p) for p in lab)
    except TypeError:
        raise InvalidModel(f"label of state {state!r} must be a set of proposition names; got {lab!r}") from None


@dataclass(frozen=True, eq=False)
class TabularPOMDP:
    """The tables a labeled POMDP and a product POMDP share, declared and checked once.

    ``transition[a][s, s2] = P(s2 | s, a)`` (one CSR matrix per action), ``emission[a, s, o] = E(o | s, a)``
    and ``initial[s] = mu_0(s)`` over named states, actions and observations (index order in the module
    docstring). :class:`LabeledPOMDP` and :class:`~exact.model.product.ProductPOMDP` add their own fields, and
    their constructors take these six as documented there.
    """

    states: tuple[str, ...]
    actions: tuple[str, ...]
    observations: tuple[str, ...]
    transition: tuple[sp.csr_array, ...]
    emission: NDArray[np.float64]
    initial: NDArray[np.float64]

    @property
    def n_states(self) -> int:
        """The number of states, :math:`|S|`."""
        return len(self.states)

    @property
    def n_actions(self) -> int:
        """The number of actions, :math:`|A|`."""
        return len(self.actions)

    @property
    def n_observations(self) -> int:
        """The number of observations, :math:`|O|`."""
        return len(self.observations)

    def dense_transition(self) -> NDArray[np.float64]:
        """The transition as one dense ``(A, S, S)`` array (for small models and tests)."""
        return np.stack([m.toarray() for m in self.transition])

    def _check_tables(
        self,
        available: Mapping[str, Sequence[str]] | None,
        exact: Tables | None,
        *,
        state_symbol: str = "s",
        transition_symbol: str = "P",
    ) -> tuple[str, ...]:
        """Check the six tables, ``available`` and ``exact`` against the floats, and store them in their checked
        form (names as tuples, CSR matrices, read-only arrays). Returns the names of the rows divided by their sum
        (module docstring)."""
        states = check_names("state", self.states)
        actions = check_names("action", self.actions)
        observations = check_names("observation", self.observations)
        renormalised: list[str] = []
        transition = as_transition_matrices(
            self.transition,
            len(actions),
            len(states),
            actions,
            states,
            state_symbol=state_symbol,
            renormalised=renormalised,
        )
        emission = as_emission(
            self.emission, actions, states, observations, state_symbol=state_symbol, renormalised=renormalised
        )
        initial = as_initial(self.initial, states, renormalised=renormalised)
        if exact is not None:
            check_floats(
                exact,
                transition,
                emission,
                initial,
                states,
                actions,
                observations,
                state_symbol=state_symbol,
                transition_symbol=transition_symbol,
            )
        for name, value in [
            ("states", states),
            ("actions", actions),
            ("observations", observations),
            ("transition", transition),
            ("emission", emission),
            ("initial", initial),
            ("available", as_availability(available, actions, observations)),
        ]:
            object.__setattr__(self, name, value)
        return tuple(renormalised)


@dataclass(frozen=True, eq=False)
class LabeledPOMDP(TabularPOMDP):
    """A labeled POMDP M = <S, O, A, P, E, mu_0, AP, L> (paper, Definition 1).

    ::

        transition[a][s, s2] = P(s2 | s, a),   emission[a, s, o] = E(o | s, a),   initial[s] = mu_0(s),
        labels[s] = L(s), a subset of AP

    The state ``s`` that is left at a step emits the observation of that step, under the action of the same step
    (the paper's ``A_{o|a} = T^a diag(O^a_o)``). Every row is checked at construction (:mod:`exact.model.pomdp`).

    Parameters
    ----------
    states, actions, observations : sequence of str
        Names, unique within each kind.
    transition : array_like or sequence of sparse matrices
        ``(A, S, S)`` array, or a sequence of ``A`` (sparse or dense) ``(S, S)`` matrices, P(s2 | s, a).
    emission : array_like
        ``(A, S, O)`` array, E(o | s, a).
    initial : array_like
        ``(S,)`` array, mu_0.
    propositions : sequence of str
        AP (may be empty).
    labels : sequence
        One iterable of proposition names per state, L(s) (a plain string is a single proposition).
    available : mapping, optional
        ``{observation: [actions]}``, the actions the controller may take right after that observation was
        emitted (observations not listed: every action; :func:`exact.model.memory.availability_mask`). The
        rows of unavailable actions are still present (importers fill them with self-loops) but carry no mass.
    exact : Tables, optional
        Exact :class:`~exact.model.tables.Tables` of the same numbers (a model file's fractions, the built-in
        example's), carried into the product (:func:`~exact.model.product.build_product`) for exact arithmetic;
        each float must be the nearest float to its Fraction (:func:`exact.model.tables.check_floats`).

    Attributes
    ----------
    renormalised : tuple of str
        The rows that were divided by their sum (off from 1 by more than rounding, within the tolerance).

    Raises
    ------
    InvalidModel
        If a row is not a distribution, a shape or a name is wrong, or a label uses an undeclared proposition.

    Examples
    --------
    A two-state model: a noisy sensor on a hidden bit that never changes.

    >>> import numpy as np
    >>> from exact import LabeledPOMDP
    >>> model = LabeledPOMDP(
    ...     states=("s0", "s1"),
    ...     actions=("look",),
    ...     observations=("o0", "o1"),
    ...     transition=np.eye(2)[None],
    ...     emission=np.array([[[0.9, 0.1], [0.2, 0.8]]]),
    ...     initial=np.array([0.5, 0.5]),
    ...     propositions=("p",),
    ...     labels=((), ("p",)),
    ... )
    >>> model.n_states, model.n_actions, model.n_observations
    (2, 1, 2)
    >>> model.labels[1]
    frozenset({'p'})
    >>> float(model.emission[0, 1, 1])
    0.8
    """

    propositions: tuple[str, ...]
    labels: tuple[frozenset[str], ...]
    available: Mapping[str, Sequence[str]] | None = None
    exact: Tables | None = None
    #: the rows that were divided by their sum (off from 1 by more than rounding, within the tolerance), by name
    renormalised: tuple[str, ...] = field(default=(), init=False)

    def __post_init__(self) -> None:
        renormalised = self._check_tables(self.available, self.exact)
        states = self.states
        propositions = check_names("proposition", self.propositions, allow_empty=True)
        if isinstance(self.labels, (str, Mapping)) or not hasattr(self.labels, "__iter__"):
            raise InvalidModel(
                f"labels must be a sequence of one label per state, in state order; got {type(self.labels).__name__}"
            )
        raw_labels = tuple(self.labels)
        if len(raw_labels) != len(states):
            raise InvalidModel(f"labels are given for {len(raw_labels)} states; the model has {len(states)}")
        labels = tuple(_label(lab, states[s]) for s, lab in enumerate(raw_labels))
        declared = set(propositions)
        for s, lab in enumerate(labels):
            unknown = sorted(lab - declared)
            if unknown:
                raise InvalidModel(
                    f"label of state {states[s]!r} uses unknown proposition {unknown[0]!r} "
                    f"(declared: {', '.join(propositions) or 'none'})"
                )
        object.__setattr__(self, "propositions", propositions)
        object.__setattr__(self, "labels", labels)
        object.__setattr__(self, "renormalised", renormalised)

    def index(self, kind: str, name: str) -> int:
        """Index of a state, action or observation by name; ``kind`` is 'state', 'action' or 'observation'.

        Raises :class:`~exact.errors.InvalidModel` for an unknown kind or name."""
        kinds = {"state": self.states, "action": self.actions, "observation": self.observations}
        if kind not in kinds:
            raise InvalidModel(f"unknown kind {kind!r} (known: {', '.join(kinds)})")
        names = kinds[kind]
        try:
            return names.index(name)
        except ValueError:
            raise InvalidModel(f"unknown {kind} {name!r} (known: {', '.join(names)})") from None


def normalised_row(row: Mapping[str, float | Fraction]) -> list[tuple[str, float]]:
    """The row's entries as floats; when their float sum is off from 1 by more than rounding, the row is divided by
    its sum first, in the entries' own arithmetic (exact for Fractions; :func:`off_by_more_than_rounding`)."""
    floats = [float(p) for p in row.values()]
    if not off_by_more_than_rounding(sum(floats), len(floats)):
        return list(zip(row, floats, strict=True))
    total = sum(row.values())
    return [(key, float(p / total)) for key, p in row.items()]


def model_from_rows(
    states: Sequence[str],
    actions: Sequence[str],
    observations: Sequence[str],
    propositions: Sequence[str],
    initial: Mapping[str, float | Fraction],
    labels: Mapping[str, Iterable[str]],
    transitions: Mapping[str, Mapping[str, Mapping[str, float | Fraction]]],
    emissions: Mapping[str, Mapping[str, Mapping[str, float | Fraction]]],
    available: Mapping[str, Sequence[str]] | None = None,
    exact: Tables | None = None,
) -> LabeledPOMDP:
    """The float :class:`LabeledPOMDP` from rows by name: ``transitions[a][s][s2]`` = P(s2|s,a),
    ``emissions[a][s][o]`` = E(o|s,a), ``initial[s]`` (entries not given are 0; values are anything ``float``
    accepts, e.g. Fractions); transition matrices are built sparse, rows in state order. A row whose sum is off
    from 1 by more than rounding (but within the tolerance the model checks) is divided by its sum in its own
    arithmetic (exactly, for Fractions) before it is rounded to floats (:func:`normalised_row`). ``exact``: the
    rows' exact tables (:func:`exact.model.tables.exact_tables_or_reason`), kept as the model's ``exact``."""
    s_index = {s: i for i, s in enumerate(states)}
    o_index = {o: i for i, o in enumerate(observations)}
    S = len(states)
    matrices = []
    emission = np.zeros((len(actions), S, len(observations)))
    for a_i, a in enumerate(actions):
        r, c, p = [], [], []
        for s in states:
            for s2, prob in normalised_row(transitions[a][s]):
                r.append(s_index[s])
                c.append(s_index[s2])
                p.append(prob)
            for o, prob in normalised_row(emissions[a][s]):
                emission[a_i, s_index[s], o_index[o]] = prob
        m = sp.csr_array((p, (r, c)), shape=(S, S))
        m.sort_indices()
        matrices.append(m)
    mu0 = np.zeros(S)
    for s, prob in normalised_row(initial):
        mu0[s_index[s]] = prob
    return LabeledPOMDP(
        states=tuple(states),
        actions=tuple(actions),
        observations=tuple(observations),
        transition=tuple(matrices),
        emission=emission,
        initial=mu0,
        propositions=tuple(propositions),
        labels=tuple(_label(labels.get(s, ()), s) for s in states),
        available=available,
        exact=exact,
    )


__all__ = [
    "ROW_SUM_TOLERANCE",
    "LabeledPOMDP",
    "TabularPOMDP",
    "as_availability",
    "check_distribution",
    "model_from_rows",
    "normalised_row",
    "off_by_more_than_rounding",
]
