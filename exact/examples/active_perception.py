"""Active perception of a target's initial type on a 6 x 6 grid (arXiv 2409.16439, the authors' second grid): which
of three start cells a moving target left from, H(S_0 | Y), an initial-state secret (docs/secrets.md).

Numbers and definitions ported from the authors' public experiment (``grid_world_2_obstacle.py``,
``finite_state_controller.py``, ``observable_operators.py`` of AronYoung414/Information-Theoretic-Active-Perception-
for-Human-Plan-Recognition, folder ``Active perception/``):

- Cells: (i, j), i, j in 0..5, except the obstacles (2, 1), (5, 1), (0, 2), (3, 3): 32 states named ``"s{i}{j}"``,
  in row-major order.
- Target moves m in {(1, 0), (-1, 0), (0, 1), (0, -1), (0, 0)}: a move goes to c + m with probability 0.8 and to
  each of the two perpendicular neighbours with 0.1 (``NOISE``); a destination off the grid or on an obstacle is
  replaced by staying; (0, 0) stays surely.
- Target policy: reward r(c) = 1 on the goal cells (0, 5), (5, 5) (one goal set, the same for every type), discount
  gamma = 0.8; V from Gauss-Seidel value iteration (cells updated in place in the order ``SWEEP_ORDER``, from V = 0,
  until a sweep changes no value by more than 0.01), Q(c, m) = sum_c' P(c' | c, m) (r(c) + gamma V(c')), and
  pi(m | c) = softmax_m(Q(c, m) / tau) with tau = 0.01. The target's chain is P(c' | c) = sum_m pi(m | c) P(c' | c, m),
  whatever the sensor does.
- Types: start cells (3, 0), (0, 3), (5, 2) with prior 0.1, 0.4, 0.5 (``types`` 1, 2, 3).
- Sensing actions ``1``..``5``, each watching 4 cells (``SENSORS``); observations ``1``..``5`` and ``n``: under
  action k a target in a watched cell shows ``k`` with probability 0.9 and ``n`` with 0.1 (``OBSERVATION_NOISE``),
  elsewhere ``n`` surely. No sensor watches a start cell, so o_0 = n surely.
- Controller: softmax on the last K = 2 observations (43 memories: (), 6 of length 1, 36 of length 2); no task
  (alpha = 0; the DFA has one state and no final state); secret: the type, ``initial_classes`` ``type1``..``type3``.
  The product has 96 states (32 cells x 3 types).

**Time.** The authors' loop draws (a_0, y_0) at s_0, then T times: move, draw a_t, observe y_t on the new state, so a
run of their ``T`` has T + 1 observations y_0..y_T emitted by s_0..s_T. That is the package's ``observe-last``
convention at the same T (docs/conventions.md: decisions t = 0..T, o_t emitted by v_t, no move after o_T). Their
training runs use T = 10 (11 observations, the first always n, so 10 informative ones): package T = 10. Their
per-step posterior plots use y_0..y_9 (T = 9). The default horizon here is T = 9 (10 observations).

**Floats only.** pi is a softmax of value-iteration floats (exponentials, not rational), so the model has no exact
numbers (``model.exact`` is None, ``Problem.exact_missing`` says why); every row sums to 1 within rounding.

Examples
--------
>>> from exact.examples import load_example
>>> problem = load_example("active-perception")
>>> problem.product.n_states, problem.model.n_actions, problem.model.n_observations
(96, 5, 6)
"""

from __future__ import annotations

import numpy as np

from ..logic.dfa import DFA
from ..model.pomdp import LabeledPOMDP
from ..model.problem import Problem
from ..model.product import build_product
from ..model.time import TimeConvention

SIZE = 6
OBSTACLES = ((2, 1), (5, 1), (0, 2), (3, 3))
CELLS = tuple((i, j) for i in range(SIZE) for j in range(SIZE) if (i, j) not in OBSTACLES)
MOVES = ((1, 0), (-1, 0), (0, 1), (0, -1), (0, 0))
#: probability of slipping to each perpendicular neighbour
NOISE = 0.1
GOALS = ((0, 5), (5, 5))
DISCOUNT = 0.8
#: value iteration stops when a sweep raises no value by more than this
THRESHOLD = 0.01
#: softmax temperature of the target's policy
TEMPERATURE = 0.01
#: the order in which the authors' value iteration updates the cells in place (their state list)
SWEEP_ORDER = (
    (4, 0),
    (3, 4),
    (4, 3),
    (3, 1),
    (5, 4),
    (0, 5),
    (2, 2),
    (1, 0),
    (2, 5),
    (1, 3),
    (4, 2),
    (3, 0),
    (4, 5),
    (5, 0),
    (5, 3),
    (0, 1),
    (2, 4),
    (1, 2),
    (0, 4),
    (1, 5),
    (3, 2),
    (4, 1),
    (3, 5),
    (5, 2),
    (4, 4),
    (5, 5),
    (0, 0),
    (1, 1),
    (0, 3),
    (2, 0),
    (1, 4),
    (2, 3),
)
TYPES = ("type1", "type2", "type3")
STARTS = ((3, 0), (0, 3), (5, 2))
PRIOR = (0.1, 0.4, 0.5)
SENSORS = (
    ((1, 3), (1, 4), (2, 3), (2, 4)),
    ((4, 3), (4, 4), (5, 3), (5, 4)),
    ((3, 1), (3, 2), (4, 1), (4, 2)),
    ((1, 5), (2, 5), (3, 5), (4, 5)),
    ((0, 1), (1, 1), (1, 2), (2, 2)),
)
ACTIONS = ("1", "2", "3", "4", "5")
OBSERVATIONS = ("1", "2", "3", "4", "5", "n")
#: probability that a watched target is missed (shows n)
OBSERVATION_NOISE = 0.1
STATES = tuple(f"s{i}{j}" for i, j in CELLS)
_INDEX = {cell: k for k, cell in enumerate(CELLS)}
#: the default horizon, observe-last: 10 observations (the authors' training runs: T = 10); module docstring
HORIZON = 9


def move_distribution(cell: tuple[int, int], move: tuple[int, int]) -> dict[tuple[int, int], float]:
    """P(. | cell, move) of the target's grid MDP: 1 - 2 NOISE to cell + move, NOISE to each perpendicular
    neighbour, a blocked destination (off the grid or an obstacle) replaced by ``cell``; (0, 0) stays surely.

    Examples
    --------
    >>> move_distribution((0, 0), (1, 0))
    {(1, 0): 0.8, (0, 1): 0.1, (0, 0): 0.1}
    """
    if move == (0, 0):
        return {cell: 1.0}
    side = ((0, 1), (0, -1)) if move[1] == 0 else ((1, 0), (-1, 0))
    out: dict[tuple[int, int], float] = {}
    for (di, dj), p in [(move, 1 - 2 * NOISE), (side[0], NOISE), (side[1], NOISE)]:
        to = (cell[0] + di, cell[1] + dj)
        to = to if to in CELLS else cell
        out[to] = out.get(to, 0.0) + p
    return out


def _expected_next(values: np.ndarray, cell: tuple[int, int], move: tuple[int, int]) -> float:
    return sum(p * values[_INDEX[c]] for c, p in move_distribution(cell, move).items())


def goal_values() -> np.ndarray:
    """V in ``CELLS`` order: Gauss-Seidel value iteration of V(c) = max_m [r(c) + gamma sum_c' P(c'|c, m) V(c')]
    (r = 1 on ``GOALS``, gamma = ``DISCOUNT``), from V = 0, cells updated in place in ``SWEEP_ORDER``, stopping
    after the first sweep that raises no value by more than ``THRESHOLD``."""
    values = np.zeros(len(CELLS))
    while True:
        before = values.copy()
        for cell in SWEEP_ORDER:
            reward = 1.0 if cell in GOALS else 0.0
            values[_INDEX[cell]] = max(reward + DISCOUNT * _expected_next(values, cell, m) for m in MOVES)
        if np.max(values - before) <= THRESHOLD:
            return values


def target_policy(values: np.ndarray | None = None) -> np.ndarray:
    """pi(m | c), ``(cells, moves)``: softmax over m of Q(c, m) / tau, Q(c, m) = r(c) + gamma sum_c' P(c'|c, m)
    V(c') with V = :func:`goal_values` unless given, tau = ``TEMPERATURE``."""
    values = goal_values() if values is None else values
    q = np.array(
        [[(1.0 if c in GOALS else 0.0) + DISCOUNT * _expected_next(values, c, m) for m in MOVES] for c in CELLS]
    )
    z = np.exp((q - q.max(axis=1, keepdims=True)) / TEMPERATURE)
    return z / z.sum(axis=1, keepdims=True)


def target_chain(policy: np.ndarray | None = None) -> np.ndarray:
    """P(c' | c) = sum_m pi(m | c) P(c' | c, m), ``(cells, cells)``, pi = :func:`target_policy` unless given."""
    policy = target_policy() if policy is None else policy
    chain = np.zeros((len(CELLS), len(CELLS)))
    for s, cell in enumerate(CELLS):
        for k, move in enumerate(MOVES):
            for to, p in move_distribution(cell, move).items():
                chain[s, _INDEX[to]] += policy[s, k] * p
    return chain


def sensor_emission() -> np.ndarray:
    """E(o | c, a), ``(actions, cells, observations)``: under sensing action k a target in ``SENSORS[k]`` shows k
    with probability 1 - ``OBSERVATION_NOISE`` and n otherwise; elsewhere n surely."""
    n = OBSERVATIONS.index("n")
    emission = np.zeros((len(ACTIONS), len(CELLS), len(OBSERVATIONS)))
    emission[:, :, n] = 1.0
    for k, watched in enumerate(SENSORS):
        for cell in watched:
            s = CELLS.index(cell)
            emission[k, s, k], emission[k, s, n] = 1 - OBSERVATION_NOISE, OBSERVATION_NOISE
    return emission


def labeled_pomdp() -> LabeledPOMDP:
    """The grid as a labeled POMDP (module docstring): 32 cells, the 5 sensing actions (the target's chain is the
    same under each), 6 observations, mu_0 = the prior on the start cells, no propositions."""
    chain = target_chain()
    initial = np.zeros(len(CELLS))
    for cell, p in zip(STARTS, PRIOR, strict=True):
        initial[CELLS.index(cell)] = p
    return LabeledPOMDP(
        states=STATES,
        actions=ACTIONS,
        observations=OBSERVATIONS,
        transition=(chain,) * len(ACTIONS),
        emission=sensor_emission(),
        initial=initial,
        propositions=(),
        labels=(frozenset(),) * len(CELLS),
    )


def active_perception(horizon: int = HORIZON) -> Problem:
    """The example of the module docstring, H(S_0 | Y) of the target's type under the last-2 controller.

    Parameters
    ----------
    horizon
        The problem's default horizon T (observe-last: T + 1 observations); default 9.

    Returns
    -------
    Problem
        Defaults T = ``horizon``, K = 2, alpha = 0, the authors' step 0.5 and 2,000 iterations; floats only
        (``model.exact`` is None, ``exact_missing`` says why).

    Examples
    --------
    >>> active_perception(horizon=3).controller().parameter_shape
    (43, 5)

    Raises
    ------
    InvalidArgument
        If ``horizon`` is not a whole number from 0 to :data:`exact._validation.MAX_HORIZON`.
    """
    horizon = TimeConvention.OBSERVE_LAST.check_horizon(horizon)
    model = labeled_pomdp()
    dfa = DFA(
        states=("q",),
        initial="q",
        transitions={"q": [("true", "q")]},
        final=frozenset(),
        secret=frozenset(),
        propositions=(),
    )
    classes = {t: [STATES[CELLS.index(cell)]] for t, cell in zip(TYPES, STARTS, strict=True)}
    product = build_product(model, dfa, convention=TimeConvention.OBSERVE_LAST, initial_classes=classes)
    return Problem(
        name="active-perception",
        product=product,
        controller_actions=ACTIONS,
        horizon=horizon,
        memory=2,
        alpha=0.0,
        step=0.5,
        iterations=2000,
        model=model,
        dfa=dfa,
        exact_missing="the target's policy is a softmax of value-iteration values (exponentials of "
        "floats), which has no exact rational form",
        description="a target's start cell among three (prior 0.1, 0.4, 0.5) on the authors' 6 x 6 grid, "
        "sensed by 5 sensors; secret = the start cell (arXiv 2409.16439)",
    )
