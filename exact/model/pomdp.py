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
rounding). Rows are validated vectorised (sparse transitions through their CSR data), so large sparse models stay
cheap.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np
import scipy.sparse as sp

from .._validation import check_names
from ..errors import InvalidModel
from .tables import Tables, check_floats

#: Absolute tolerance on the sum of every probability row (P(.|s,a), E(.|s,a), mu_0).
ROW_SUM_TOLERANCE = 1e-9


def _float_array(value, what: str) -> np.ndarray:
    """``np.asarray(value, dtype=float)``, with a clear error for ragged or non-numeric input."""
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidModel(f"{what} must be an array of numbers ({exc})") from None


def _row_problem(values: np.ndarray, columns: np.ndarray, total: float, what: str, names: Sequence[str]) -> str | None:
    """The message for the first defect of one probability row (stored ``values`` at ``columns``), or None."""
    bad = ~np.isfinite(values)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        return f"{what}: entry for {names[columns[i]]!r} is {values[i]} (must be a finite number)"
    neg = values < 0
    if neg.any():
        i = int(np.flatnonzero(neg)[0])
        return f"{what}: entry for {names[columns[i]]!r} is {values[i]} (probabilities must be non-negative)"
    above = values > 1
    if above.any():
        i = int(np.flatnonzero(above)[0])
        return f"{what}: entry for {names[columns[i]]!r} is {float(values[i])!r} (a probability cannot exceed 1)"
    if not abs(total - 1.0) <= ROW_SUM_TOLERANCE:
        return f"{what} sums to {total:.12g} (must be 1 within {ROW_SUM_TOLERANCE})"
    return None


def check_distribution(row: np.ndarray, what: str, names: Sequence[str]) -> None:
    """Raise :class:`InvalidModel` unless ``row`` is a probability vector; ``what`` names the row in the message."""
    row = np.asarray(row, dtype=float)
    problem = _row_problem(row, np.arange(row.size), float(row.sum()), what, names)
    if problem:
        raise InvalidModel(problem)


def off_by_more_than_rounding(sums, entries):
    """Rows whose (float) sum differs from 1 by more than the rounding of adding ``entries`` floats: those that
    are divided by their sum (module docstring). Works on arrays and on single numbers."""
    return np.abs(sums - 1.0) > np.maximum(entries, 1) * np.finfo(float).eps


def _check_dense_rows(rows: np.ndarray, describe: Callable[[int], str], names: Sequence[str]) -> list[int]:
    """Validate every row of a 2-D array at once (on failure name the first bad row, ``describe(r)``); rows off by
    more than rounding are divided by their sum in place. Returns the indices of those rows."""
    sums = rows.sum(axis=1)
    bad = (~np.isfinite(rows) | (rows < 0) | (rows > 1)).any(axis=1) | ~(np.abs(sums - 1.0) <= ROW_SUM_TOLERANCE)
    if bad.any():
        r = int(np.flatnonzero(bad)[0])
        raise InvalidModel(_row_problem(rows[r], np.arange(rows.shape[1]), float(sums[r]), describe(r), names))
    off = np.flatnonzero(off_by_more_than_rounding(sums, np.count_nonzero(rows, axis=1)))
    rows[off] /= sums[off, None]
    return [int(r) for r in off]


def _check_sparse_rows(m: sp.csr_array, describe: Callable[[int], str], names: Sequence[str]) -> list[int]:
    """Validate every row of a CSR matrix from its data and row sums, without densifying it; rows off by more than
    rounding are divided by their sum in place. Returns the indices of those rows."""
    n = m.shape[0]
    data, indptr = m.data, m.indptr
    sums = np.asarray(m.sum(axis=1), dtype=float).ravel()
    bad = ~(np.abs(sums - 1.0) <= ROW_SUM_TOLERANCE)
    bad_entry = ~np.isfinite(data) | (data < 0) | (data > 1)
    if bad_entry.any():
        bad[np.repeat(np.arange(n), np.diff(indptr))[bad_entry]] = True
    if bad.any():
        r = int(np.flatnonzero(bad)[0])
        lo, hi = indptr[r], indptr[r + 1]
        raise InvalidModel(_row_problem(data[lo:hi], m.indices[lo:hi], float(sums[r]), describe(r), names))
    off = np.flatnonzero(off_by_more_than_rounding(sums, np.diff(indptr)))
    if off.size:
        data /= np.repeat(np.where(off_by_more_than_rounding(sums, np.diff(indptr)), sums, 1.0), np.diff(indptr))
    return [int(r) for r in off]


def _as_csr(mat, what: str) -> sp.csr_array:
    if sp.issparse(mat):
        if mat.ndim != 2:
            raise InvalidModel(f"{what} must be 2-D; got a sparse array of shape {mat.shape}")
        try:
            return sp.csr_array(mat, dtype=float, copy=True)  # sum_duplicates/eliminate_zeros work in place
        except (TypeError, ValueError) as exc:
            raise InvalidModel(f"{what} must hold numbers ({exc})") from None
    dense = _float_array(mat, what)
    if dense.ndim != 2:
        raise InvalidModel(f"{what} must be 2-D (states, states); got shape {dense.shape}")
    return sp.csr_array(dense)


def as_transition_matrices(
    transition,
    n_actions: int,
    n_states: int,
    action_names,
    state_names,
    *,
    state_symbol: str = "s",
    renormalised: list | None = None,
) -> tuple:
    """Convert dense ``(A, S, S)`` input or a sequence of per-action (sparse or dense) matrices to CSR arrays,
    validating shapes and rows (vectorised over the CSR data: no matrix is densified); the names of the rows divided
    by their sum (module docstring) are appended to ``renormalised``."""
    if sp.issparse(transition):
        raise InvalidModel(
            f"transition is a single sparse matrix of shape {transition.shape}; give a sequence of one "
            f"(states, states) matrix per action"
        )
    if isinstance(transition, np.ndarray) or not hasattr(transition, "__len__"):
        transition = _float_array(transition, "transition")
        if transition.ndim != 3:
            raise InvalidModel(f"transition must have shape (actions, states, states); got shape {transition.shape}")
    if len(transition) != n_actions:
        raise InvalidModel(f"transition has {len(transition)} action matrices; the model declares {n_actions} actions")
    out = []
    for a, mat in enumerate(transition):
        what = f"transition matrix of action {action_names[a]!r}"
        m = _as_csr(mat, what)
        if m.shape != (n_states, n_states):
            raise InvalidModel(f"{what} has shape {m.shape}; expected {(n_states, n_states)}")
        m.sum_duplicates()
        describe = lambda s: f"transition row P(.|{state_symbol}={state_names[s]!r}, a={action_names[a]!r})"  # noqa: E731
        off = _check_sparse_rows(m, describe, state_names)
        if renormalised is not None:
            renormalised.extend(describe(s) for s in off)
        m.eliminate_zeros()
        out.append(m)
    return tuple(out)


def as_emission(
    emission, action_names, state_names, observation_names, *, state_symbol: str = "s", renormalised: list | None = None
) -> np.ndarray:
    """The ``(A, S, O)`` emission array, read-only, every row E(.|s, a) checked to be a distribution (rows divided
    by their sum are named in ``renormalised``)."""
    A, S, O = len(action_names), len(state_names), len(observation_names)
    emission = _float_array(emission, "emission")
    if emission.shape != (A, S, O):
        raise InvalidModel(
            f"emission has shape {emission.shape}; expected (actions, states, observations) = {(A, S, O)}"
        )
    emission = emission.copy()
    describe = lambda r: f"emission row E(.|{state_symbol}={state_names[r % S]!r}, a={action_names[r // S]!r})"  # noqa: E731
    off = _check_dense_rows(emission.reshape(A * S, O), describe, observation_names)
    if renormalised is not None:
        renormalised.extend(describe(r) for r in off)
    emission.setflags(write=False)
    return emission


def as_initial(initial, state_names, *, renormalised: list | None = None) -> np.ndarray:
    """The ``(S,)`` initial distribution, read-only, checked to be a distribution (divided by its sum, and named in
    ``renormalised``, when it is off by more than rounding)."""
    S = len(state_names)
    initial = _float_array(initial, "initial distribution")
    if initial.shape != (S,):
        raise InvalidModel(f"initial distribution has shape {initial.shape}; expected ({S},)")
    initial = initial.copy()
    if _check_dense_rows(initial[None, :], lambda r: "initial distribution mu_0", state_names):
        if renormalised is not None:
            renormalised.append("initial distribution mu_0")
    initial.setflags(write=False)
    return initial


def as_availability(available, actions: Sequence[str], observations: Sequence[str]):
    """``available`` (observation -> actions available right after it was emitted) validated: known observations,
    non-empty lists of known actions, each once; returned as a read-only mapping of tuples in action order (None
    stays None: every action everywhere)."""
    if available is None:
        return None
    if not isinstance(available, Mapping):
        raise InvalidModel(f"available must map observations to lists of actions; got {type(available).__name__}")
    out = {}
    for o, acts in available.items():
        if o not in observations:
            raise InvalidModel(f"available: unknown observation {o!r} (observations: {', '.join(observations)})")
        names = check_names(f"available action after observation {o!r}", acts)
        for a in names:
            if a not in actions:
                raise InvalidModel(
                    f"available: unknown action {a!r} after observation {o!r} (actions: {', '.join(actions)})"
                )
        out[o] = tuple(a for a in actions if a in names)
    return MappingProxyType(out)


def _label(lab, state: str) -> frozenset:
    if isinstance(lab, str):
        return frozenset({lab})
    try:
        return frozenset(str(p) for p in lab)
    except TypeError:
        raise InvalidModel(f"label of state {state!r} must be a set of proposition names; got {lab!r}") from None


class TabularPOMDP:
    """What labeled POMDPs and products share: sizes and a dense view of the transition (arrays as documented in
    the module docstring)."""

    states: tuple[str, ...]
    actions: tuple[str, ...]
    observations: tuple[str, ...]
    transition: tuple

    @property
    def n_states(self) -> int:
        return len(self.states)

    @property
    def n_actions(self) -> int:
        return len(self.actions)

    @property
    def n_observations(self) -> int:
        return len(self.observations)

    def dense_transition(self) -> np.ndarray:
        """The transition as one dense ``(A, S, S)`` array (for small models and tests)."""
        return np.stack([m.toarray() for m in self.transition])


@dataclass(frozen=True, eq=False)
class LabeledPOMDP(TabularPOMDP):
    """A labeled POMDP (paper, Definition 1); see the module docstring for the index order of every array.

    Parameters
    ----------
    states, actions, observations, propositions: names, unique within each kind.
    transition: ``(A, S, S)`` array, or a sequence of ``A`` (sparse or dense) ``(S, S)`` matrices, P(s'|s,a).
    emission: ``(A, S, O)`` array, E(o|s,a).
    initial: ``(S,)`` array, mu_0.
    labels: one iterable of proposition names per state, L(s) (a plain string is a single proposition).
    available: optional ``{observation: [actions]}``, the actions the controller may take right after that
        observation was emitted (observations not listed: every action); see :func:`exact.model.controllers.availability_mask`.
        The rows of unavailable actions are still present (importers fill them with self-loops) but carry no mass.
    exact: optional exact :class:`~exact.model.tables.Tables` of the same numbers (a model file's fractions, the built-in
        example's), carried forward into the product (:func:`~exact.model.product.build_product`) for exact arithmetic;
        checked against the floats (each float the nearest float to its Fraction, :func:`exact.model.tables.check_floats`).
    """

    states: tuple[str, ...]
    actions: tuple[str, ...]
    observations: tuple[str, ...]
    transition: tuple
    emission: np.ndarray
    initial: np.ndarray
    propositions: tuple[str, ...]
    labels: tuple[frozenset, ...]
    available: Mapping | None = None
    exact: Tables | None = None
    #: the rows that were divided by their sum (off from 1 by more than rounding, within the tolerance), by name
    renormalised: tuple[str, ...] = field(default=(), init=False)

    def __post_init__(self) -> None:
        states = check_names("state", self.states)
        actions = check_names("action", self.actions)
        observations = check_names("observation", self.observations)
        propositions = check_names("proposition", self.propositions, allow_empty=True)
        S = len(states)
        renormalised: list[str] = []
        transition = as_transition_matrices(
            self.transition, len(actions), S, actions, states, renormalised=renormalised
        )
        emission = as_emission(self.emission, actions, states, observations, renormalised=renormalised)
        initial = as_initial(self.initial, states, renormalised=renormalised)

        if isinstance(self.labels, (str, Mapping)) or not hasattr(self.labels, "__iter__"):
            raise InvalidModel(
                f"labels must be a sequence of one label per state, in state order; got {type(self.labels).__name__}"
            )
        raw_labels = tuple(self.labels)
        if len(raw_labels) != S:
            raise InvalidModel(f"labels are given for {len(raw_labels)} states; the model has {S}")
        labels = tuple(_label(lab, states[s]) for s, lab in enumerate(raw_labels))
        declared = set(propositions)
        for s, lab in enumerate(labels):
            unknown = sorted(lab - declared)
            if unknown:
                raise InvalidModel(
                    f"label of state {states[s]!r} uses unknown proposition {unknown[0]!r} "
                    f"(declared: {', '.join(propositions) or 'none'})"
                )
        if self.exact is not None:
            check_floats(self.exact, transition, emission, initial, states, actions, observations)
        for name, value in [
            ("states", states),
            ("actions", actions),
            ("observations", observations),
            ("transition", transition),
            ("emission", emission),
            ("initial", initial),
            ("propositions", propositions),
            ("labels", labels),
            ("available", as_availability(self.available, actions, observations)),
            ("renormalised", tuple(renormalised)),
        ]:
            object.__setattr__(self, name, value)

    def index(self, kind: str, name: str) -> int:
        """Index of a state, action or observation by name; ``kind`` is 'state', 'action' or 'observation'."""
        kinds = {"state": self.states, "action": self.actions, "observation": self.observations}
        if kind not in kinds:
            raise InvalidModel(f"unknown kind {kind!r} (known: {', '.join(kinds)})")
        names = kinds[kind]
        try:
            return names.index(name)
        except ValueError:
            raise InvalidModel(f"unknown {kind} {name!r} (known: {', '.join(names)})") from None


def normalised_row(row: Mapping[str, object]) -> list[tuple[str, float]]:
    """The row's entries as floats; when their float sum is off from 1 by more than rounding, the row is divided by
    its sum first, in the entries' own arithmetic (exact for Fractions; :func:`off_by_more_than_rounding`)."""
    floats = [float(p) for p in row.values()]
    if not off_by_more_than_rounding(sum(floats), len(floats)):
        return list(zip(row, floats))
    total = sum(row.values())
    return [(key, float(p / total)) for key, p in row.items()]


def model_from_rows(
    states: Sequence[str],
    actions: Sequence[str],
    observations: Sequence[str],
    propositions: Sequence[str],
    initial: Mapping[str, object],
    labels: Mapping[str, Iterable[str]],
    transitions: Mapping[str, Mapping[str, Mapping[str, object]]],
    emissions: Mapping[str, Mapping[str, Mapping[str, object]]],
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
        labels=tuple(labels.get(s, frozenset()) for s in states),
        available=available,
        exact=exact,
    )
