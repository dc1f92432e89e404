"""Product POMDP (paper, Definition 4), the object every engine consumes.

M = (V, O, A, Delta, E, mu_0, F, F_sec) with, in the paper's semantics,

    Delta((s', q') | (s, q), a) = P(s' | s, a)  where  q' = delta(q, L(s')),
    v_0 = (s_0, delta(iota, L(s_0))),  s_0 ~ mu_0,
    E(o | (s, q), a) = E(o | s, a),   F = S x F_dfa,   F_sec = S x F_sec,dfa.

Index order, as in :mod:`exact.model`: ``transition[a][v, v2] = Delta(v2 | v, a)`` (CSR), ``emission[a, v, o]``,
``initial[v]``; ``final[v]`` and ``secret[v]`` are boolean masks. :func:`build_product` keeps only the part reachable
from the initial states (``available``, the per-observation action sets, is the model's), and ``origin[v] = (s, q)`` maps each product state back to its model and DFA states
(``None`` for states that have no such pair, e.g. the sinks of the authors-code example).

A product carries its time convention (``convention``, :class:`~exact.result.TimeConvention`): which decisions a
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

from .automaton import DFA
from .errors import InvalidArgument, InvalidModel
from .model import (LabeledPOMDP, TabularPOMDP, as_availability, as_emission, as_initial,
                    as_transition_matrices)
from .result import TimeConvention
from .validation import check_names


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
            raise InvalidModel(f"unknown time convention {self.convention!r} (known: "
                               f"{', '.join(c.value for c in TimeConvention)})") from None
        for name, value in [
            ("states", states), ("actions", actions), ("observations", observations), ("transition", transition),
            ("emission", emission), ("initial", initial), ("final", masks["final"]), ("secret", masks["secret"]),
            ("origin", origin), ("convention", convention),
            ("available", as_availability(self.available, actions, observations)),
        ]:
            object.__setattr__(self, name, value)


    def with_convention(self, convention: TimeConvention | str) -> "ProductPOMDP":
        """The same product under ``convention`` (a new object; this one is unchanged)."""
        convention = TimeConvention(convention)
        if convention is self.convention:
            return self
        twin = copy.copy(self)  # the arrays are read-only and already checked
        object.__setattr__(twin, "convention", convention)
        return twin


def build_product(
    model: LabeledPOMDP, dfa: DFA, *, convention: TimeConvention | str = TimeConvention.OBSERVE_LAST
) -> ProductPOMDP:
    """The reachable part of the product of ``model`` and ``dfa`` (paper, Definition 4; see the module docstring),
    under ``convention`` (default observe-last, the paper's reading of Definition 4).

    States are numbered in breadth-first order from the initial states (taken in model-state order), successors in
    (action, next-state) order; names are ``"s|q"``.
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
    iota = dfa.index(dfa.initial)
    index: dict[tuple[int, int], int] = {}
    pairs: list[tuple[int, int]] = []
    queue: deque[tuple[int, int]] = deque()

    def visit(pair: tuple[int, int]) -> int:
        if pair not in index:
            index[pair] = len(pairs)
            pairs.append(pair)
            queue.append(pair)
        return index[pair]

    for s0 in np.flatnonzero(model.initial > 0):
        visit((int(s0), dfa.step(iota, model.labels[s0])))
    rows: list[list[tuple[int, int, float]]] = [[] for _ in model.actions]
    while queue:
        s, q = queue.popleft()
        v = index[(s, q)]
        for a, mat in enumerate(model.transition):
            start, end = mat.indptr[s], mat.indptr[s + 1]
            for s2, p in zip(mat.indices[start:end], mat.data[start:end]):
                v2 = visit((int(s2), dfa.step(q, model.labels[s2])))
                rows[a].append((v, v2, float(p)))
    N = len(pairs)
    transition = []
    for entries in rows:
        r, c, p = zip(*entries)
        transition.append(sp.csr_array((p, (r, c)), shape=(N, N)))
    s_of = np.array([s for s, _ in pairs])
    q_of = [q for _, q in pairs]
    initial = np.zeros(N)
    for s0 in np.flatnonzero(model.initial > 0):
        initial[index[(int(s0), dfa.step(iota, model.labels[s0]))]] += model.initial[s0]
    final_q = {dfa.index(q) for q in dfa.final}
    secret_q = {dfa.index(q) for q in dfa.secret}
    names = tuple(f"{model.states[s]}|{dfa.states[q]}" for s, q in pairs)
    if len(set(names)) < len(names):
        first: dict[str, tuple[int, int]] = {}
        for name, (s, q) in zip(names, pairs):
            s0, q0 = first.setdefault(name, (s, q))
            if (s0, q0) != (s, q):
                raise InvalidModel(
                    f"model state {model.states[s]!r} with DFA state {dfa.states[q]!r} and model state "
                    f"{model.states[s0]!r} with DFA state {dfa.states[q0]!r} both name the product state {name!r}; "
                    f"rename one of them"
                )
    return ProductPOMDP(
        states=names,
        actions=model.actions,
        observations=model.observations,
        transition=tuple(transition),
        emission=model.emission[:, s_of, :],
        initial=initial,
        final=np.array([q in final_q for q in q_of], dtype=bool),
        secret=np.array([q in secret_q for q in q_of], dtype=bool),
        origin=tuple(pairs),
        convention=convention,
        available=model.available,
    )
