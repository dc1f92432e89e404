"""The Markov chain induced by closing the loop of a product POMDP with a finite-state controller, unrolled in time.

One DTMC step is one decision of the closed loop (:mod:`exact.engines.closed_loop`, the paper's time convention):
in state (v, x) at step t the controller draws a ~ psi(. | x), v emits o ~ E(. | v, a), the memory becomes
x' = T(x, o), and the state moves to v' ~ Delta(. | v, a), except at the last decision of the observe-last
convention, which emits o_T and updates the memory but does not move. So

    P((v', x') | (v, x)) = sum_a psi(a | x) sum_{o : T(x, o) = x'} E(o | v, a) Delta(v' | v, a)    (moving step)
    P((v,  x') | (v, x)) = sum_a psi(a | x) sum_{o : T(x, o) = x'} E(o | v, a)                     (observing step)

The chain's states are ``(v, x, t)``, t = the number of decisions taken, 0..D with D = ``convention.decisions(T)``
(T + 1 observe-last, T transition-last); the last layer t = D is absorbing. Step t moves when t < T. The state at
t = 0 is one start state ``(None, x_0, 0)``: v_0 ~ mu_0 is drawn inside its step, so its row is the mu_0-mixture of
the rows of (v_0, x_0) and the chain has one initial state. Only reachable states are kept, numbered layer by layer
(start = 0), within a layer by (v, x); every transition goes from layer t to layer t + 1, so the numbering is a
topological order. Labels: ``final`` (v in F), ``secret`` (v in F_sec), ``read`` (t = D), and for a categorical
secret (:mod:`exact.model.secret`, ``product.partition``) ``class0`` .. ``class{k-1}`` (v in the secret's class c,
named in ``class_names``; ``class0`` is ``secret``), so P(C = c) = P=? [F<=D ("read" & "classc")] too.

W_T and Z_T are read on v_T, which is the v of layer D under both conventions (observe-last does not move at its
last step), hence

    P(W_T = 1) = P=? [F<=D ("read" & "final")]    P(Z_T = 1) = P=? [F<=D ("read" & "secret")]

(equal to the unbounded ``F``, as "read" holds exactly at step D). The classic ``P=? [F<=D "final"]`` is the
probability of visiting F at some step, which equals P(W_T = 1) only when F is absorbing under the controller's
actions (:func:`is_absorbing`); the paper's F = S x {q3, q4} and the authors' {sink1, sink3} are, a general F
(and a general F_sec) is not.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from fractions import Fraction
from functools import cache

import numpy as np
from numpy.typing import NDArray

from exact.engines.closed_loop import closed_loop_step
from exact.engines.operators import controller_action_indices
from exact.engines.rational import exact_action_probabilities
from exact.model.controllers import FiniteStateController
from exact.model.product import ProductPOMDP
from exact.model.tables import Tables, tables_of
from exact.model.time import TimeConvention, product_convention

from ._product import action_indices, states_in
from .errors import ExportError
from .tables import Labels, Number, Row

#: A state of the chain: (product state v, None for the start state; memory x; decisions taken t).
ChainState = tuple[int | None, int, int]
#: One decision from (v, x): {(v', x'): probability}.
Successors = dict[tuple[int, int], Number]


@dataclass(frozen=True, eq=False)
class InducedDTMC:
    """The time-unrolled closed loop of a product POMDP and a finite-state controller (module docstring).

    One step is one decision, P((v', x') | (v, x)) = sum_a psi(a | x) sum_{o : T(x, o) = x'} E(o | v, a)
    Delta(v' | v, a) (Delta = 1 at the observe-last convention's last decision), on the states (v, x, t) reachable
    from the start state, t = 0..D. Built by :func:`induced_dtmc`.

    Attributes
    ----------
    states : tuple of (int or None, int, int)
        ``states[i] = (v, x, t)``: product state, memory state, decisions taken; ``v`` is None for the start
        state 0, whose step draws v_0 ~ mu_0. Numbered layer by layer (a topological order).
    rows : tuple of rows
        ``rows[i] = ((j, p), ...)``, targets increasing; p a float, or a Fraction when ``exact``.
    labels : dict of str to frozenset of int
        The ids of the states labelled ``final`` (v in F), ``secret`` (v in F_sec), ``read`` (t = D), and
        ``class0`` .. for a categorical secret.
    horizon, convention, decisions : int, TimeConvention, int
        T, the product's time convention, and D = ``convention.decisions(T)``.
    exact : bool
        Whether every probability is a Fraction.
    state_names, memory_names, class_names : tuple
        The names of the v and x of ``states``, and of a categorical secret's classes (empty for a bit).

    Examples
    --------
    The two-state drift model of the test kit, the uniform memoryless controller, T = 1 (observe-last, D = 2):

    >>> from exact.model.controllers import last_observations_controller
    >>> from exact.testing.models import drift_product
    >>> from model_export import induced_dtmc
    >>> product = drift_product()
    >>> controller = last_observations_controller(product.observations, product.actions, 0)
    >>> dtmc = induced_dtmc(product, controller, controller.zero_parameters(), 1)
    >>> dtmc.n_states, dtmc.n_transitions, dtmc.decisions
    (5, 6, 2)
    >>> dtmc.states[:3], dtmc.rows[0]
    (((None, 0, 0), (0, 0, 1), (1, 0, 1)), ((1, 0.75), (2, 0.25)))
    >>> dtmc.formula("final")
    'P=? [F<=2 ("read" & "final")]'
    """

    states: tuple[ChainState, ...]
    rows: tuple[Row, ...]
    labels: Labels
    horizon: int
    convention: TimeConvention
    decisions: int
    exact: bool
    state_names: tuple[str, ...]
    memory_names: tuple[object, ...]
    class_names: tuple[str, ...] = ()

    @property
    def n_states(self) -> int:
        """The number of states of the chain."""
        return len(self.states)

    @property
    def n_transitions(self) -> int:
        """The number of transitions (entries of the rows) of the chain."""
        return sum(len(row) for row in self.rows)

    def formula(self, label: str) -> str:
        """The PCTL formula of P(label holds at the read step), e.g. ``P=? [F<=6 ("read" & "final")]``."""
        return f'P=? [F<={self.decisions} ("read" & {self.atom(label)})]'

    def visit_formula(self, label: str) -> str:
        """The PCTL formula of P(label holds at some step <= D), ``P=? [F<=D "final"]``: the probability of W_T = 1
        only when the label's set is absorbing (module docstring)."""
        return f"P=? [F<={self.decisions} {self.atom(label)}]"

    def atom(self, label: str) -> str:
        """``"label"``, or ``false`` when no state has the label (a DRN file declares only the labels it uses)."""
        if label not in self.labels:
            raise ExportError(f"unknown label {label!r} (labels: {', '.join(self.labels)})")
        return label_atom(label, self.labels[label])


def label_atom(label: str, states: Collection[int]) -> str:
    """A PCTL atom for a label: ``"label"``, or ``false`` when ``states`` is empty, since Storm reads no label from a
    DRN file that no state carries."""
    return f'"{label}"' if states else "false"


def induced_dtmc(
    product: ProductPOMDP,
    controller: FiniteStateController,
    theta: NDArray[np.float64] | None,
    horizon: int,
    *,
    convention: TimeConvention | str | None = None,
    exact: bool = False,
) -> InducedDTMC:
    """The Markov chain induced by ``controller`` at ``theta`` on ``product``, unrolled to ``horizon``.

    One step of the chain is one decision of the closed loop (module docstring),

        P((v', x') | (v, x)) = sum_a psi(a | x) sum_{o : T(x, o) = x'} E(o | v, a) Delta(v' | v, a),

    with Delta = 1 at the last decision of the observe-last convention, so that v_T is read on the last layer
    and P(W_T = 1) = ``P=? [F<=D ("read" & "final")]`` (paper, Problem 2).

    Parameters
    ----------
    product : ProductPOMDP
        The product POMDP (paper, Definition 4); its time convention is the chain's.
    controller : FiniteStateController
        The finite-state controller psi; with ``exact``, one of Fractions (a
        :class:`~exact.model.tabular.TabularController`, e.g. ``TabularController.uniform(c)`` for theta = 0).
    theta : ndarray or None
        The controller's parameters, as for the engines (the empty array, or None, for a ``TabularController``).
    horizon : int
        T.
    convention : TimeConvention or str, optional
        A check only: it must agree with ``product.convention``.
    exact : bool, default False
        Compute in the product's exact numbers (``product.exact``, :mod:`exact.model.tables`) instead of floats.

    Returns
    -------
    InducedDTMC
        The reachable chain: its states, rows and labels.

    Raises
    ------
    exact.errors.InvalidArgument
        A horizon out of range, a ``convention`` other than the product's, ``exact`` for a product without exact
        numbers.
    exact.errors.InvalidModel
        A controller action the product lacks; with ``exact``, a controller that is not exact
        (:class:`~exact.model.tables.NotRational`).

    Examples
    --------
    The uniform policy on the two-state drift model of the test kit, memory = the last observation: from A,
    ``stay`` (1/2) shows x w.p. 3/4 and ``swap`` (1/2) moves to A or B showing x or y, 1/8 each; so the start
    state goes to (A, x) w.p. 3/8 + 1/8, (A, y) w.p. 1/8 + 1/8, (B, x) and (B, y) w.p. 1/8, and
    P(W_1 = 1) = P(v_1 = B) = 1/4:

    >>> import exact
    >>> from exact.model.controllers import last_observations_controller
    >>> from exact.model.tabular import TabularController
    >>> from exact.testing.models import drift_product
    >>> from model_export import forward_probabilities, induced_dtmc
    >>> product = exact.decimal_product(drift_product())
    >>> controller = last_observations_controller(product.observations, product.actions, 1)
    >>> dtmc = induced_dtmc(product, TabularController.uniform(controller), None, 1, exact=True)
    >>> dtmc.n_states, dtmc.rows[0]
    (9, ((1, Fraction(1, 2)), (2, Fraction(1, 4)), (3, Fraction(1, 8)), (4, Fraction(1, 8))))
    >>> forward_probabilities(dtmc)
    (Fraction(1, 4), Fraction(3, 4))
    """
    convention = product_convention(product, convention)
    horizon = convention.check_horizon(horizon)
    decisions = convention.decisions(horizon)
    tables = tables_of(product, exact)
    step = _decision(product, controller, theta, tables)
    states, successors = _unroll(step, tables, controller.initial_memory, convention, decisions)
    partition = product.partition
    return InducedDTMC(
        states=tuple(states),
        rows=_rows(states, successors, tables.one),
        labels=_labels(product, states, decisions),
        horizon=horizon,
        convention=convention,
        decisions=decisions,
        exact=exact,
        state_names=product.states,
        memory_names=tuple(getattr(controller, "memory_names", range(controller.n_memory))),
        class_names=() if partition is None else partition.names,
    )


def _decision(
    product: ProductPOMDP, controller: FiniteStateController, theta: NDArray[np.float64] | None, tables: Tables
) -> Callable[[int, int, bool], Successors]:
    """One decision from (v, x), moving or not: {(v', x'): probability} (module docstring), cached."""
    actions = controller_action_indices(product, controller).tolist()
    psi: Sequence[Sequence[Number]]
    if tables.exact:
        psi = exact_action_probabilities(controller)
    else:  # a TabularController takes the empty theta, None here
        psi = controller.action_probabilities(np.empty(0) if theta is None else theta).tolist()
    update = controller.memory_update

    @cache
    def step(v: int, x: int, moves: bool) -> Successors:
        out: Successors = {}
        for _, o, v2, p in closed_loop_step(tables, actions, psi[x], v, moves, tables.one):
            target = (v2, int(update[x, o]))
            out[target] = out.get(target, 0) + p
        return out

    return step


def _unroll(
    step: Callable[[int, int, bool], Successors], tables: Tables, x0: int, convention: TimeConvention, decisions: int
) -> tuple[list[ChainState], list[Successors | None]]:
    """The reachable states layer by layer, each with its successors (None in the absorbing read layer); the start
    state's successors are the mu_0-mixture of those of (v_0, x_0)."""
    start: Successors = {}
    for v0, mu in tables.initial:
        for target, p in step(v0, x0, convention.moves(0, decisions)).items():
            start[target] = start.get(target, 0) + mu * p
    states: list[ChainState] = [(None, x0, 0)]
    successors: list[Successors | None] = [start]
    layer = sorted(start)
    for t in range(1, decisions + 1):
        first = len(states)
        states.extend((v, x, t) for v, x in layer)
        successors.extend(step(v, x, convention.moves(t, decisions)) if t < decisions else None for v, x in layer)
        layer = sorted({target for nxt in successors[first:] if nxt is not None for target in nxt})
    return states, successors


def _rows(states: list[ChainState], successors: list[Successors | None], one: Number) -> tuple[Row, ...]:
    """The successors as sparse rows over the state ids; a read state loops on itself."""
    index = {state: i for i, state in enumerate(states)}
    return tuple(
        ((i, one),) if nxt is None else tuple(sorted((index[(v2, x2, t + 1)], p) for (v2, x2), p in nxt.items()))
        for i, ((_, _, t), nxt) in enumerate(zip(states, successors, strict=True))
    )


def _labels(product: ProductPOMDP, states: list[ChainState], decisions: int) -> Labels:
    """``final``, ``secret``, ``read`` and a categorical secret's ``class0`` .. (module docstring)."""
    labels = {
        "final": states_in(states, product.final),
        "secret": states_in(states, product.secret),
        "read": frozenset(i for i, (_, _, t) in enumerate(states) if t == decisions),
    }
    partition = product.partition
    if partition is not None:
        labels.update({f"class{c}": states_in(states, partition.class_of == c) for c in range(partition.k)})
    return labels


def forward_probabilities(dtmc: InducedDTMC, labels: tuple[str, ...] = ("final", "secret")) -> tuple[Number, ...]:
    """The probability of each label at the read step, by one forward pass over the chain in its own arithmetic.

    The mass of state j is m(j) = sum_i m(i) P(i, j), over the layers in order (the numbering is topological),
    from m(start) = 1; the probability of a label is the mass of the read layer's states that carry it.

    Parameters
    ----------
    dtmc : InducedDTMC
        The chain.
    labels : tuple of str, default ("final", "secret")
        The labels to read: by default P(W_T = 1) and P(Z_T = 1); ``class0`` .. give P(C = c) of a categorical
        secret.

    Returns
    -------
    tuple of float or Fraction
        One probability per label, Fractions for an exact chain.

    Raises
    ------
    ExportError
        A label the chain does not carry.

    Examples
    --------
    >>> from exact.model.controllers import last_observations_controller
    >>> from exact.testing.models import drift_product
    >>> from model_export import forward_probabilities, induced_dtmc
    >>> product = drift_product()
    >>> controller = last_observations_controller(product.observations, product.actions, 0)
    >>> dtmc = induced_dtmc(product, controller, controller.zero_parameters(), 2)
    >>> [round(p, 6) for p in forward_probabilities(dtmc)]
    [0.375, 0.625]
    """
    unknown = [name for name in labels if name not in dtmc.labels]
    if unknown:
        raise ExportError(f"unknown label {unknown[0]!r} (labels: {', '.join(dtmc.labels)})")
    zero: Number = Fraction(0) if dtmc.exact else 0.0
    mass = [zero] * dtmc.n_states
    mass[0] = Fraction(1) if dtmc.exact else 1.0
    read = dtmc.labels["read"]
    for i, row in enumerate(dtmc.rows):
        if i not in read:
            for j, p in row:
                mass[j] += mass[i] * p
    return tuple(sum((mass[i] for i in read & dtmc.labels[name]), start=zero) for name in labels)


def is_absorbing(product: ProductPOMDP, mask: NDArray[np.bool_], actions: tuple[str, ...] | None = None) -> bool:
    """Whether no transition under ``actions`` leaves the states of ``mask``.

    Absorbing means Delta(v' | v, a) = 0 for every v in the set, v' outside it and a among ``actions``; then
    "v_T in mask" and "mask visited by step T" are the same event, and ``F<=k`` formulas without a time layer
    read W_T (or Z_T).

    Parameters
    ----------
    product : ProductPOMDP
        The product POMDP.
    mask : ndarray of bool
        The set, over the product's states (e.g. ``product.final``).
    actions : tuple of str, optional
        The actions to follow (default: all the product's).

    Returns
    -------
    bool
        Whether the set is absorbing under these actions.

    Raises
    ------
    exact.errors.InvalidModel
        An action the product lacks.

    Examples
    --------
    The drift model's F = {B} is left by ``swap``, not by ``stay``:

    >>> from exact.testing.models import drift_product
    >>> from model_export import is_absorbing
    >>> product = drift_product()
    >>> is_absorbing(product, product.final), is_absorbing(product, product.final, ("stay",))
    (False, True)
    """
    mask = np.asarray(mask, dtype=bool)
    tables = tables_of(product, exact=False)
    inside = np.flatnonzero(mask)
    for a in action_indices(product, product.actions if actions is None else actions):
        rows = tables.transition[a]
        if any(not mask[v2] for v in inside for v2, _ in rows[v]):
            return False
    return True
