"""Labeled POMDP (paper, Definition 1).

M = <S, O, A, P, E, mu_0, AP, L>. Index order, stated once:

- ``transition[a]`` is a ``scipy.sparse.csr_array`` of shape (|S|, |S|) with ``transition[a][s, s2] = P(s2 | s, a)``;
- ``emission[a, s, o] = E(o | s, a)``: the observation emitted by the state ``s`` that is *left* at this step, under
  the action ``a`` of the same step (this is the paper's ``A_{o|a} = T^a diag(O^a_o)``, where the emitting state is
  the column of ``T^a``);
- ``initial[s] = mu_0(s)``;
- ``labels[s]`` is the set L(s) of atomic propositions true in ``s``.

Every row of P and E and the initial distribution must be non-negative, finite and sum to 1 within
:data:`ROW_SUM_TOLERANCE`; a violation raises :class:`~exact.errors.InvalidModel` naming the state, action and row.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np
import scipy.sparse as sp

from .errors import InvalidModel

#: Absolute tolerance on the sum of every probability row (P(.|s,a), E(.|s,a), mu_0).
ROW_SUM_TOLERANCE = 1e-9


def _names(kind: str, names: Iterable[str]) -> tuple[str, ...]:
    out = tuple(str(n) for n in names)
    if not out:
        raise InvalidModel(f"the model needs at least one {kind}")
    seen: set[str] = set()
    for n in out:
        if n in seen:
            raise InvalidModel(f"{kind} name {n!r} is declared twice")
        seen.add(n)
    return out


def check_distribution(row: np.ndarray, what: str, names: Sequence[str]) -> None:
    """Raise :class:`InvalidModel` unless ``row`` is a probability vector; ``what`` names the row in the message."""
    bad = ~np.isfinite(row)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InvalidModel(f"{what}: entry for {names[i]!r} is {row[i]} (must be a finite number)")
    neg = row < 0
    if neg.any():
        i = int(np.flatnonzero(neg)[0])
        raise InvalidModel(f"{what}: entry for {names[i]!r} is {row[i]} (probabilities must be non-negative)")
    total = float(row.sum())
    if abs(total - 1.0) > ROW_SUM_TOLERANCE:
        raise InvalidModel(f"{what} sums to {total!r} (must be 1 within {ROW_SUM_TOLERANCE})")


def as_transition_matrices(transition, n_actions: int, n_states: int, action_names, state_names) -> tuple:
    """Convert dense ``(A, S, S)`` input or a sequence of per-action (sparse or dense) matrices to CSR arrays,
    validating shapes and rows."""
    if isinstance(transition, np.ndarray) or not hasattr(transition, "__len__"):
        transition = np.asarray(transition, dtype=float)
        if transition.ndim != 3:
            raise InvalidModel(f"transition must have shape (actions, states, states); got shape {transition.shape}")
    if len(transition) != n_actions:
        raise InvalidModel(f"transition has {len(transition)} action matrices; the model declares {n_actions} actions")
    out = []
    for a, mat in enumerate(transition):
        m = sp.csr_array(mat, dtype=float) if sp.issparse(mat) else sp.csr_array(np.asarray(mat, dtype=float))
        if m.shape != (n_states, n_states):
            raise InvalidModel(
                f"transition matrix of action {action_names[a]!r} has shape {m.shape}; expected {(n_states, n_states)}"
            )
        m.sum_duplicates()
        dense_rows = m.toarray() if n_states <= 2048 else None
        for s in range(n_states):
            row = dense_rows[s] if dense_rows is not None else m[[s], :].toarray()[0]
            check_distribution(
                row, f"transition row P(.|s={state_names[s]!r}, a={action_names[a]!r})", state_names
            )
        m.eliminate_zeros()
        out.append(m)
    return tuple(out)


@dataclass(frozen=True, eq=False)
class LabeledPOMDP:
    """A labeled POMDP (paper, Definition 1); see the module docstring for the index order of every array.

    Parameters
    ----------
    states, actions, observations, propositions: names, unique within each kind.
    transition: ``(A, S, S)`` array, or a sequence of ``A`` (sparse or dense) ``(S, S)`` matrices, P(s'|s,a).
    emission: ``(A, S, O)`` array, E(o|s,a).
    initial: ``(S,)`` array, mu_0.
    labels: one iterable of proposition names per state, L(s).
    """

    states: tuple[str, ...]
    actions: tuple[str, ...]
    observations: tuple[str, ...]
    transition: tuple
    emission: np.ndarray
    initial: np.ndarray
    propositions: tuple[str, ...]
    labels: tuple[frozenset, ...]

    def __post_init__(self) -> None:
        states = _names("state", self.states)
        actions = _names("action", self.actions)
        observations = _names("observation", self.observations)
        propositions = tuple(str(p) for p in self.propositions)
        if len(set(propositions)) != len(propositions):
            raise InvalidModel(f"propositions contain a duplicate: {propositions}")
        S, A, O = len(states), len(actions), len(observations)
        transition = as_transition_matrices(self.transition, A, S, actions, states)

        emission = np.asarray(self.emission, dtype=float)
        if emission.shape != (A, S, O):
            raise InvalidModel(f"emission has shape {emission.shape}; expected (actions, states, observations) = {(A, S, O)}")
        for a in range(A):
            for s in range(S):
                check_distribution(
                    emission[a, s], f"emission row E(.|s={states[s]!r}, a={actions[a]!r})", observations
                )

        initial = np.asarray(self.initial, dtype=float)
        if initial.shape != (S,):
            raise InvalidModel(f"initial distribution has shape {initial.shape}; expected ({S},)")
        check_distribution(initial, "initial distribution mu_0", states)

        labels = tuple(frozenset(str(p) for p in lab) for lab in self.labels)
        if len(labels) != S:
            raise InvalidModel(f"labels are given for {len(labels)} states; the model has {S}")
        declared = set(propositions)
        for s, lab in enumerate(labels):
            unknown = sorted(lab - declared)
            if unknown:
                raise InvalidModel(
                    f"label of state {states[s]!r} uses unknown proposition {unknown[0]!r} "
                    f"(declared: {', '.join(propositions) or 'none'})"
                )
        emission.setflags(write=False)
        initial.setflags(write=False)
        for name, value in [
            ("states", states), ("actions", actions), ("observations", observations), ("transition", transition),
            ("emission", emission), ("initial", initial), ("propositions", propositions), ("labels", labels),
        ]:
            object.__setattr__(self, name, value)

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

    def index(self, kind: str, name: str) -> int:
        """Index of a state, action or observation by name; ``kind`` is 'state', 'action' or 'observation'."""
        names = {"state": self.states, "action": self.actions, "observation": self.observations}[kind]
        try:
            return names.index(name)
        except ValueError:
            raise InvalidModel(f"unknown {kind} {name!r} (known: {', '.join(names)})") from None
