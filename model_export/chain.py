"""The Markov chain induced by closing the loop of a product POMDP with a finite-state controller, unrolled in time.

One DTMC step is one decision of :mod:`exact.engines.result` (the paper's time convention): in state (v, x) at step t the
controller draws a ~ psi(. | x), v emits o ~ E(. | v, a), the memory becomes x' = T(x, o), and the state moves to
v' ~ Delta(. | v, a), except at the last decision of the observe-last convention, which emits o_T and updates the
memory but does not move. So

    P((v', x') | (v, x)) = sum_a psi(a | x) sum_{o : T(x, o) = x'} E(o | v, a) Delta(v' | v, a)    (moving step)
    P((v,  x') | (v, x)) = sum_a psi(a | x) sum_{o : T(x, o) = x'} E(o | v, a)                     (observing step)

The chain's states are ``(v, x, t)``, t = the number of decisions taken, 0..D with D = ``convention.decisions(T)``
(T + 1 observe-last, T transition-last); the last layer t = D is absorbing. Step t moves when t < T. The state at
t = 0 is one start state ``(None, x_0, 0)``: v_0 ~ mu_0 is drawn inside its step, so its row is the mu_0-mixture of
the rows of (v_0, x_0) and the chain has one initial state. Only reachable states are kept, numbered layer by layer
(start = 0), within a layer by (v, x); every transition goes from layer t to layer t + 1, so the numbering is a
topological order. Labels: ``final`` (v in F), ``secret`` (v in F_sec), ``read`` (t = D), and for a categorical
secret (:mod:`exact.model.secret`, ``product.partition``) ``class0`` .. ``class{k-1}`` (v in the secret's class c, named
in ``class_names``; ``class0`` is ``secret``), so P(C = c) = P=? [F<=D ("read" & "classc")] too.

W_T and Z_T are read on v_T, which is the v of layer D under both conventions (observe-last does not move at its
last step), hence

    P(W_T = 1) = P=? [F<=D ("read" & "final")]    P(Z_T = 1) = P=? [F<=D ("read" & "secret")]

(equal to the unbounded ``F``, as "read" holds exactly at step D). The classic ``P=? [F<=D "final"]`` is the
probability of visiting F at some step, which equals P(W_T = 1) only when F is absorbing under the controller's
actions (:func:`is_absorbing`); the paper's F = S x {q3, q4} and the authors' {sink1, sink3} are, a general F
(and a general F_sec) is not.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from exact.engines.closed_loop import closed_loop_step
from exact.engines.operators import check_engine_arguments, controller_action_indices
from exact.engines.rational import exact_action_probabilities
from exact.errors import InvalidModel
from exact.model.controllers import FiniteStateController
from exact.model.product import ProductPOMDP
from exact.model.tables import tables_of
from exact.model.time import TimeConvention

from .errors import ExportError


@dataclass(frozen=True, eq=False)
class InducedDTMC:
    """The time-unrolled closed loop (module docstring).

    ``states[i] = (v, x, t)`` (``v`` None for the start state 0); ``rows[i] = ((j, p), ...)``, targets increasing,
    p a float or (``exact``) a Fraction; ``labels[name]`` = frozenset of state ids for ``final``, ``secret``,
    ``read`` (and ``class0``.. for a categorical secret, whose names are ``class_names``); ``decisions`` = D;
    ``state_names`` and ``memory_names`` name the v and x of ``states``.
    """

    states: tuple
    rows: tuple
    labels: dict
    horizon: int
    convention: TimeConvention
    decisions: int
    exact: bool
    state_names: tuple
    memory_names: tuple
    class_names: tuple = ()

    @property
    def n_states(self) -> int:
        return len(self.states)

    @property
    def n_transitions(self) -> int:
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


def label_atom(label: str, states) -> str:
    """A PCTL atom for a label: ``"label"``, or ``false`` when ``states`` is empty, since Storm reads no label from a
    DRN file that no state carries."""
    return f'"{label}"' if states else "false"


def induced_dtmc(
    product: ProductPOMDP,
    controller: FiniteStateController,
    theta,
    horizon: int,
    *,
    convention: TimeConvention | str | None = None,
    exact: bool = False,
) -> InducedDTMC:
    """The chain of the module docstring for ``controller`` at ``theta`` (as for the engines: the empty array, or
    None, for a :class:`~exact.model.controllers.TabularController`), in floats, or with ``exact`` in the product's exact
    numbers (``product.exact``, :mod:`exact.model.tables`); then psi must be exact too (a ``TabularController`` of
    Fractions, e.g. ``TabularController.uniform(c)`` for theta = 0), else :class:`~exact.model.tables.NotRational`. The
    time convention is the product's (``convention``, if given, must agree)."""
    convention, horizon = check_engine_arguments(product, convention, horizon, 1.0, "bits", "true")
    decisions = convention.decisions(horizon)
    actions = controller_action_indices(product, controller)
    tables = tables_of(product, exact)
    psi = exact_action_probabilities(controller) if exact else controller.action_probabilities(theta).tolist()
    one = Fraction(1) if exact else 1.0
    update = controller.memory_update
    steps: dict = {}

    def step(v: int, x: int, moves: bool) -> dict:
        """{(v', x'): probability} of one decision from (v, x) (module docstring)."""
        key = (v, x, moves)
        if key not in steps:
            out: dict = {}
            for _, o, v2, p in closed_loop_step(tables, actions, psi[x], v, moves, one):
                target = (v2, int(update[x, o]))
                out[target] = out.get(target, 0) + p
            steps[key] = out
        return steps[key]

    start: dict = {}
    for v0, mu in tables.initial:
        for target, p in step(v0, controller.initial_memory, convention.moves(0, decisions)).items():
            start[target] = start.get(target, 0) + mu * p
    states = [(None, controller.initial_memory, 0)]
    successors = [start]
    layer = sorted(start)
    for t in range(1, decisions + 1):
        first = len(states)
        states.extend((v, x, t) for v, x in layer)
        successors.extend(step(v, x, convention.moves(t, decisions)) if t < decisions else None for v, x in layer)
        layer = sorted({target for nxt in successors[first:] if nxt is not None for target in nxt})
    index = {state: i for i, state in enumerate(states)}
    rows = tuple(
        ((i, one),) if nxt is None else tuple(sorted((index[(v2, x2, t + 1)], p) for (v2, x2), p in nxt.items()))
        for i, ((_, _, t), nxt) in enumerate(zip(states, successors))
    )
    labels = {
        "final": frozenset(i for i, (v, _, _) in enumerate(states) if v is not None and product.final[v]),
        "secret": frozenset(i for i, (v, _, _) in enumerate(states) if v is not None and product.secret[v]),
        "read": frozenset(i for i, (_, _, t) in enumerate(states) if t == decisions),
    }
    partition = product.partition
    if partition is not None:
        for c in range(partition.k):
            labels[f"class{c}"] = frozenset(
                i for i, (v, _, _) in enumerate(states) if v is not None and partition.class_of[v] == c
            )
    return InducedDTMC(
        states=tuple(states),
        rows=rows,
        labels=labels,
        horizon=horizon,
        convention=convention,
        decisions=decisions,
        exact=exact,
        state_names=product.states,
        memory_names=tuple(getattr(controller, "memory_names", range(controller.n_memory))),
        class_names=() if partition is None else partition.names,
    )


def forward_probabilities(dtmc: InducedDTMC, labels: tuple[str, ...] = ("final", "secret")) -> tuple:
    """(P(W_T = 1), P(Z_T = 1)) by one forward pass over the chain in its own arithmetic: the mass of state j is
    sum_i mass(i) P(i, j) over the layers in order (the numbering is topological), read on the ``read`` layer;
    ``labels``: the probability of each of these labels at the read step instead (e.g. ``class0``.. : P(C = c))."""
    mass = [0] * dtmc.n_states
    mass[0] = Fraction(1) if dtmc.exact else 1.0
    read = dtmc.labels["read"]
    for i, row in enumerate(dtmc.rows):
        if i not in read:
            for j, p in row:
                mass[j] += mass[i] * p
    return tuple(sum((mass[i] for i in read & dtmc.labels[name]), start=0 * mass[0]) for name in labels)


def is_absorbing(product: ProductPOMDP, mask: np.ndarray, actions: tuple[str, ...] | None = None) -> bool:
    """Whether no transition under ``actions`` (default: all) leaves the states of ``mask``: then "v_T in mask" and
    "mask visited by step T" are the same event, and ``F<=k`` formulas without a time layer read W_T (or Z_T)."""
    mask = np.asarray(mask, dtype=bool)
    tables = tables_of(product, exact=False)
    inside = np.flatnonzero(mask)
    for name in product.actions if actions is None else actions:
        if name not in product.actions:
            raise InvalidModel(f"unknown action {name!r} (product actions: {', '.join(product.actions)})")
        rows = tables.transition[product.actions.index(name)]
        if any(not mask[v2] for v in inside for v2, _ in rows[v]):
            return False
    return True
