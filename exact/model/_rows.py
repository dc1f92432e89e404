"""The checks of a POMDP's probability rows, vectorised: transition matrices (CSR), emission and initial arrays.

Every row of P and E and the initial distribution must be finite, in [0, 1] entry by entry, and sum to 1 within
:data:`ROW_SUM_TOLERANCE`; a violation raises :class:`~exact.errors.InvalidModel` naming the state, action and row.
A row whose sum is off by more than float rounding (n entries * machine epsilon) but within the tolerance is divided
by its sum, and named (:func:`off_by_more_than_rounding`). Sparse transitions are checked through their CSR data,
never densified. The tables themselves: :mod:`exact.model.pomdp`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from types import MappingProxyType

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from .._validation import check_names
from ..errors import InvalidModel

#: Absolute tolerance on the sum of every probability row (P(.|s,a), E(.|s,a), mu_0).
ROW_SUM_TOLERANCE = 1e-9


def _float_array(value: object, what: str) -> NDArray[np.float64]:
    """``np.asarray(value, dtype=float)``, with a clear error for ragged or non-numeric input."""
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidModel(f"{what} must be an array of numbers ({exc})") from None


def _row_problem(
    values: NDArray[np.float64], columns: NDArray[np.intp], total: float, what: str, names: Sequence[str]
) -> str:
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
    return ""


def check_distribution(row: ArrayLike, what: str, names: Sequence[str]) -> None:
    """Raise :class:`InvalidModel` unless ``row`` is a probability vector; ``what`` names the row in the message."""
    values = np.asarray(row, dtype=float)
    problem = _row_problem(values, np.arange(values.size), float(values.sum()), what, names)
    if problem:
        raise InvalidModel(problem)


def off_by_more_than_rounding(sums: ArrayLike, entries: ArrayLike) -> NDArray[np.bool_]:
    """Rows whose (float) sum differs from 1 by more than the rounding of adding ``entries`` floats: those that
    are divided by their sum (module docstring). Works on arrays and on single numbers (a 0-d array)."""
    return np.asarray(np.abs(np.asarray(sums, dtype=float) - 1.0) > np.maximum(entries, 1) * np.finfo(float).eps)


def _check_dense_rows(rows: NDArray[np.float64], describe: Callable[[int], str], names: Sequence[str]) -> list[int]:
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


def _as_csr(mat: object, what: str) -> sp.csr_array:
    """One action's transition matrix (sparse or dense) as a new float CSR array."""
    if sp.issparse(mat):
        shape = tuple(getattr(mat, "shape", ()))
        if len(shape) != 2:
            raise InvalidModel(f"{what} must be 2-D; got a sparse array of shape {shape}")
        try:
            return sp.csr_array(mat, dtype=float, copy=True)  # sum_duplicates/eliminate_zeros work in place
        except (TypeError, ValueError) as exc:
            raise InvalidModel(f"{what} must hold numbers ({exc})") from None
    dense = _float_array(mat, what)
    if dense.ndim != 2:
        raise InvalidModel(f"{what} must be 2-D (states, states); got shape {dense.shape}")
    return sp.csr_array(dense)


def as_transition_matrices(
    transition: object,
    n_actions: int,
    n_states: int,
    action_names: Sequence[str],
    state_names: Sequence[str],
    *,
    state_symbol: str = "s",
    renormalised: list[str] | None = None,
) -> tuple[sp.csr_array, ...]:
    """Convert dense ``(A, S, S)`` input or a sequence of per-action (sparse or dense) matrices to CSR arrays,
    validating shapes and rows (vectorised over the CSR data: no matrix is densified); the names of the rows divided
    by their sum (module docstring) are appended to ``renormalised``."""
    if sp.issparse(transition):
        raise InvalidModel(
            f"transition is a single sparse matrix of shape {getattr(transition, 'shape', None)}; give a sequence of "
            f"one (states, states) matrix per action"
        )
    matrices: Sequence[object]
    if isinstance(transition, Sequence):
        matrices = transition
    else:
        dense = _float_array(transition, "transition")
        if dense.ndim != 3:
            raise InvalidModel(f"transition must have shape (actions, states, states); got shape {dense.shape}")
        matrices = list(dense)
    if len(matrices) != n_actions:
        raise InvalidModel(f"transition has {len(matrices)} action matrices; the model declares {n_actions} actions")
    out = []
    for a, mat in enumerate(matrices):
        what = f"transition matrix of action {action_names[a]!r}"
        m = _as_csr(mat, what)
        if m.shape != (n_states, n_states):
            raise InvalidModel(f"{what} has shape {m.shape}; expected {(n_states, n_states)}")
        m.sum_duplicates()
        describe = _transition_row(state_symbol, state_names, action_names[a])
        off = _check_sparse_rows(m, describe, state_names)
        if renormalised is not None:
            renormalised.extend(describe(s) for s in off)
        m.eliminate_zeros()
        out.append(m)
    return tuple(out)


def _transition_row(state_symbol: str, state_names: Sequence[str], action: str) -> Callable[[int], str]:
    """The name of transition row s of ``action`` in messages: ``P(.|s='x', a='y')``."""
    return lambda s: f"transition row P(.|{state_symbol}={state_names[s]!r}, a={action!r})"


def as_emission(
    emission: object,
    action_names: Sequence[str],
    state_names: Sequence[str],
    observation_names: Sequence[str],
    *,
    state_symbol: str = "s",
    renormalised: list[str] | None = None,
) -> NDArray[np.float64]:
    """The ``(A, S, O)`` emission array, read-only, every row E(.|s, a) checked to be a distribution (rows divided
    by their sum are named in ``renormalised``)."""
    shape = (len(action_names), len(state_names), len(observation_names))
    A, S = shape[:2]
    array = _float_array(emission, "emission")
    if array.shape != shape:
        raise InvalidModel(f"emission has shape {array.shape}; expected (actions, states, observations) = {shape}")
    array = array.copy()

    def describe(r: int) -> str:
        return f"emission row E(.|{state_symbol}={state_names[r % S]!r}, a={action_names[r // S]!r})"

    off = _check_dense_rows(array.reshape(A * S, shape[2]), describe, observation_names)
    if renormalised is not None:
        renormalised.extend(describe(r) for r in off)
    array.setflags(write=False)
    return array


def as_initial(
    initial: object, state_names: Sequence[str], *, renormalised: list[str] | None = None
) -> NDArray[np.float64]:
    """The ``(S,)`` initial distribution, read-only, checked to be a distribution (divided by its sum, and named in
    ``renormalised``, when it is off by more than rounding)."""
    S = len(state_names)
    array = _float_array(initial, "initial distribution")
    if array.shape != (S,):
        raise InvalidModel(f"initial distribution has shape {array.shape}; expected ({S},)")
    array = array.copy()
    off = _check_dense_rows(array[None, :], lambda r: "initial distribution mu_0", state_names)
    if off and renormalised is not None:
        renormalised.append("initial distribution mu_0")
    array.setflags(write=False)
    return array


def as_availability(
    available: Mapping[str, Sequence[str]] | None, actions: Sequence[str], observations: Sequence[str]
) -> Mapping[str, tuple[str, ...]] | None:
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


__all__ = [
    "ROW_SUM_TOLERANCE",
    "as_availability",
    "as_emission",
    "as_initial",
    "as_transition_matrices",
    "check_distribution",
    "off_by_more_than_rounding",
]
