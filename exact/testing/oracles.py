"""Oracles for the test suite: second algorithms, independent of the engines they check.

- :func:`sequence_masses`: the brute force, every state path with every action and observation walked with the one
  closed-loop step, grouped by the observer's sequence y, in floats or Fractions (:class:`SequenceMass`);
- :func:`evaluation_of`: H(C | Y), P(C = c), P(W_T = 1) and both gradients from those sums, as an
  :class:`~exact.engines.result.Evaluation`; :func:`brute_force`: the two for a controller at theta;
- :func:`masses_by_sequence`: the grouping alone, for a test that walks another model (the arrival POMDP of
  :mod:`exact.io.arrival`, whose step is not the product's);
- :func:`softmax_score`: the score function of a softmax row, by hand (the oracle of
  :meth:`exact.model.controllers.SoftmaxController.score_gradient`); :func:`memory_after`: a controller's memory
  after a word;
- :func:`assert_same_values`: two evaluations equal to 1e-12;
- :func:`reachable_layer_sizes`: the number of induced-chain states per layer, from supports as Kronecker products.

The brute force over state paths (one algorithm, the oracle of every engine): every path (v_0..v_T, a_0.., o_0..) of
positive probability is enumerated under the product's time convention (``TimeConvention.decisions``: T + 1
decisions under observe-last, T under transition-last; ``TimeConvention.moves``: every decision moves except the
last under observe-last), and its probability is the product of mu_0(v_0) and the closed-loop steps
(:func:`exact.engines.closed_loop.closed_loop_step`),

    P(path) = mu_0(v_0) prod_t psi(a_t | r_t) E(o_t | v_t, a_t) Delta(v_{t+1} | v_t, a_t)

with the controller's row r_t = x_t, the memory of o_0..o_{t-1} (a finite-state controller), or r_t = v_t (a state
controller, ``controller.reads == "state"``). The observer's y is (o, a) (``observer="observations+actions"``) or o
alone (``"observations"``: the actions are summed over). With the secret's class c = class(v_T)
(:mod:`exact.model.secret`; the bit Z_T = 1[v_T in F_sec] is class 0 of two) and W_T = 1[v_T in F], per sequence y:

    P(y, c)   = sum over the paths of y with class(v_T) = c of P(path),     P(y) = sum_c P(y, c),
    P(y, W)   = sum over the paths of y with v_T in F of P(path),
    N_{y,c}[r, i] = sum over those paths of P(path) #{t : (r_t, a_t) = (r, i)}     (N_{y,W} likewise),

and from them, with S(N) = sum_{r,i} N[r, i] grad log psi(a_i | r) (the score function, linear in N),

    H(C | Y) = -sum_{y, c} P(y, c) log(P(y, c) / P(y)),      P(W_T = 1) = sum_y P(y, W),
    grad H   = -sum_{y, c} log(P(y, c) / P(y)) S(N_{y,c}),    grad P   = sum_y S(N_{y,W})

(grad P(y, c) = S(N_{y,c}); the terms of grad P(y) sum to 0 over c). On a product's exact numbers
(``product.exact``, Fractions) with an exact psi, the per-sequence sums are exact.
"""

from __future__ import annotations

import math
import numbers
from collections import defaultdict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from ..engines.closed_loop import closed_loop_step
from ..engines.result import Evaluation
from ..model.controllers import FiniteStateController
from ..model.pomdp import ROW_SUM_TOLERANCE
from ..model.product import ProductPOMDP
from ..model.secret import BINARY_CLASSES
from ..model.tables import tables_of
from ..model.tabular import controller_reads
from ..model.time import TimeConvention

OBSERVERS = ("observations+actions", "observations")
#: A probability: a float, or a Fraction on exact tables.
Number = float | Fraction
#: A visit (row r, action index i) of the controller.
Visit = tuple[int, int]

#: How many state paths :func:`sequence_masses` walks before it refuses (a guard against a test drawing too much).
MAX_PATHS = 200_000


@dataclass
class SequenceMass:
    """The sums over the state paths of one observer's sequence y (module docstring): ``classes[c]`` = P(y, c),
    ``success`` = P(y, W), ``class_visits[c]`` = N_{y,c} and ``success_visits`` = N_{y,W} as ``{(row, action
    index): weight}`` (entries of positive weight only); floats, or Fractions from exact tables."""

    classes: list[Number]
    success: Number
    class_visits: list[dict[Visit, Number]]
    success_visits: dict[Visit, Number]

    @property
    def probability(self) -> Number:
        """P(y) = sum_c P(y, c)."""
        return sum(self.classes)


def masses_by_sequence(
    paths: Mapping[tuple[Any, tuple[Visit, ...], int, bool], Number], *, classes: int, zero: Number = 0.0
) -> dict[Any, SequenceMass]:
    """``{y: SequenceMass}`` from ``paths[(y, visits, c, final)]`` = the summed P(path) of the paths with observer
    sequence y, (row, action index) pairs ``visits`` (one per decision), class c of v_T and ``final`` = 1[v_T in F]
    (module docstring); ``classes`` = k, ``zero`` = the 0 of the numbers."""
    masses: dict[Any, SequenceMass] = {}
    for (y, visits, c, final), prob in paths.items():
        mass = masses.get(y)
        if mass is None:
            mass = masses[y] = SequenceMass([zero] * classes, zero, [{} for _ in range(classes)], {})
        mass.classes[c] += prob
        counts = mass.class_visits[c]
        for visit in visits:
            counts[visit] = counts.get(visit, zero) + prob
        if final:
            mass.success += prob
            counts = mass.success_visits
            for visit in visits:
                counts[visit] = counts.get(visit, zero) + prob
    return masses


def _psi_rows(psi: NDArray[np.float64] | Sequence[Sequence[Number]], exact: bool) -> list[list[Number]]:
    """psi as nested lists (Python numbers, fast to multiply), each row a distribution (summing to 1 within
    :data:`~exact.model.pomdp.ROW_SUM_TOLERANCE`, or exactly with exact tables, whose psi must be exact too); raises
    ValueError naming the first bad row."""
    rows = psi.tolist() if isinstance(psi, np.ndarray) else [list(row) for row in psi]
    for r, row in enumerate(rows):
        if exact and not all(isinstance(p, numbers.Rational) for p in row):
            raise ValueError(f"exact tables need exact psi; psi[{r}] is {row!r}")
        if (sum(row) != 1) if exact else not abs(sum(row) - 1.0) <= ROW_SUM_TOLERANCE:
            raise ValueError(f"psi[{r}] = {row!r} sums to {sum(row)}, not 1")
    return rows


def sequence_masses(
    product: ProductPOMDP,
    controller: FiniteStateController,
    psi: NDArray[np.float64] | Sequence[Sequence[Number]],
    horizon: int,
    *,
    exact: bool = False,
    observer: str = "observations+actions",
    max_paths: int = MAX_PATHS,
) -> dict[Any, SequenceMass]:
    """``{y: SequenceMass}`` over every sequence y of positive probability, by walking every state path with the
    closed-loop step (module docstring), on the product's floats, or on its exact numbers (``product.exact``,
    Fractions, with an exact ``psi``) when ``exact``; the product's convention and secret are used.
    ``controller`` gives the actions, the memory update and what its rows read; ``psi[r][i]`` = psi(a_i | r) (the
    controller's own ``action_probabilities(theta)``, a TabularController's ``probabilities``, or one a test derived
    by hand). y = ``(observations, actions)`` (actions as indices into ``controller.actions``) or ``observations``.
    Refuses (ValueError) to walk more than ``max_paths`` paths."""
    if observer not in OBSERVERS:
        raise ValueError(f"observer must be one of {OBSERVERS}; got {observer!r}")
    tables, partition = tables_of(product, exact), product.secret_classes
    one = tables.one
    rows = _psi_rows(psi, exact)
    convention = TimeConvention(product.convention)
    decisions = convention.decisions(int(horizon))
    acts = [product.actions.index(name) for name in controller.actions]
    by_state = controller_reads(controller) == "state"
    update = np.asarray(controller.memory_update).tolist()
    class_of, final = partition.class_of.tolist(), [bool(f) for f in product.final]
    with_actions = observer == "observations+actions"
    paths: dict[tuple[Any, tuple[Visit, ...], int, bool], Number] = defaultdict(lambda: 0 * one)
    walked = 0

    def walk(
        t: int,
        v: int,
        x: int,
        prob: Number,
        observations: tuple[int, ...],
        actions: tuple[int, ...],
        visits: tuple[Visit, ...],
    ) -> None:
        nonlocal walked
        if t == decisions:
            walked += 1
            if walked > max_paths:
                raise ValueError(f"sequence_masses: more than {max_paths:,} paths")
            y = (observations, actions) if with_actions else observations
            paths[(y, visits, class_of[v], final[v])] += prob
            return
        row = v if by_state else x
        for i, o, v2, p in closed_loop_step(tables, acts, rows[row], v, convention.moves(t, decisions), one):
            reached = prob * p
            if reached != 0:  # a float product can underflow: such a path has no positive probability
                walk(
                    t + 1,
                    v2,
                    x if by_state else update[x][o],
                    reached,
                    observations + (o,),
                    actions + (i,),
                    visits + ((row, i),),
                )

    start = 0 if by_state else controller.initial_memory
    for v0, p0 in tables.initial:
        walk(0, v0, start, p0, (), (), ())
    return masses_by_sequence(paths, classes=partition.k, zero=0 * one)


def evaluation_of(
    masses: Mapping[Any, SequenceMass],
    score: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    *,
    shape: tuple[int, ...],
    horizon: int,
    convention: TimeConvention | str,
    class_names: tuple[str, ...] = BINARY_CLASSES,
    observer: str = "observations+actions",
) -> Evaluation:
    """H(C | Y), P(C = c), P(W_T = 1) and the gradients grad H = -sum log(P(y, c) / P(y)) S(N_{y,c}), grad P =
    sum S(N_{y,W}) (module docstring) from float ``masses`` ``{y: SequenceMass}``, with ``score`` = S applied to
    weight arrays of psi's ``shape`` (rows, actions), as an :class:`~exact.engines.result.Evaluation` with
    ``engine="brute-force"``; ``sequences`` counts the y of positive probability."""
    entropy = success = total = 0.0
    classes = [0.0] * len(class_names)
    entropy_weights: dict[Visit, float] = defaultdict(float)
    success_weights: dict[Visit, float] = defaultdict(float)
    for mass in masses.values():
        p_y = mass.probability
        total += p_y
        success += mass.success
        for visit, weight in mass.success_visits.items():
            success_weights[visit] += weight
        for c, p in enumerate(mass.classes):
            classes[c] += p
            if p > 0:
                log_posterior = math.log(p / p_y)
                entropy -= p * log_posterior
                for visit, weight in mass.class_visits[c].items():
                    entropy_weights[visit] -= log_posterior * weight

    def array(weights: dict[Visit, float]) -> NDArray[np.float64]:
        out = np.zeros(shape)
        for visit, weight in weights.items():
            out[visit] = weight
        return out

    return Evaluation(
        entropy_nats=entropy,
        success_probability=success,
        secret_probability=classes[0],
        entropy_gradient_nats=score(array(entropy_weights)),
        success_gradient=score(array(success_weights)),
        sequences=sum(1 for mass in masses.values() if mass.probability > 0),
        total_probability=total,
        horizon=int(horizon),
        convention=TimeConvention(convention),
        alpha=1.0,
        engine="brute-force",
        class_probabilities=tuple(classes),
        class_names=tuple(class_names),
        observer=observer,
    )


def brute_force(
    product: ProductPOMDP,
    controller: FiniteStateController,
    theta: NDArray[np.float64],
    horizon: int,
    *,
    observer: str = "observations+actions",
    max_paths: int = MAX_PATHS,
) -> Evaluation:
    """The brute force's :class:`~exact.engines.result.Evaluation` of ``controller`` at ``theta`` on a float product:
    :func:`evaluation_of` the :func:`sequence_masses` of the controller's psi, with S its ``score_gradient``."""
    psi = controller.action_probabilities(theta)
    masses = sequence_masses(product, controller, psi, horizon, observer=observer, max_paths=max_paths)
    return evaluation_of(
        masses,
        lambda weights: controller.score_gradient(theta, weights),
        shape=psi.shape,
        horizon=horizon,
        convention=product.convention,
        class_names=product.secret_classes.names,
        observer=observer,
    )


def softmax_score(psi: NDArray[np.float64], weights: NDArray[np.float64]) -> NDArray[np.float64]:
    """S(N) for a softmax psi(a | r) = exp(theta[r, a]) / sum_b exp(theta[r, b]) (over the available actions, psi
    0 elsewhere): d log psi(a_i | r) / d theta[r, b] = 1[i = b] - psi(b | r), so S(N)[r, b] = N[r, b] - psi(b | r)
    sum_i N[r, i]. Derived here by hand, the oracle of
    :meth:`exact.model.controllers.SoftmaxController.score_gradient`."""
    return weights - psi * weights.sum(axis=1, keepdims=True)


def memory_after(controller: FiniteStateController, observations: tuple[int, ...]) -> int:
    """The memory of ``controller`` after ``observations`` (its update applied from the initial memory)."""
    x = controller.initial_memory
    for o in observations:
        x = int(controller.memory_update[x, o])
    return x


def reachable_layer_sizes(
    product: ProductPOMDP, controller: FiniteStateController, horizon: int, convention: TimeConvention | str
) -> list[int]:
    """Oracle: the number of chain states per layer (start first), from the supports of one decision as Kronecker
    products over (v, x) and vector-matrix products of supports, independent of model_export's search.
    Every controller action has positive probability (softmax)."""
    N, X = product.n_states, controller.n_memory
    move = look = sp.csr_array((N * X, N * X), dtype=float)
    for name in controller.actions:
        a = product.actions.index(name)
        support = product.transition[a].toarray() > 0
        for o in range(product.n_observations):
            emits = product.emission[a, :, o] > 0
            update = sp.csr_array((np.ones(X), (np.arange(X), controller.memory_update[:, o])), shape=(X, X))
            move = move + sp.kron(sp.csr_array((emits[:, None] & support).astype(float)), update)
            look = look + sp.kron(sp.diags_array(emits.astype(float)), update)
    layer = np.zeros(N * X)
    layer[np.flatnonzero(product.initial > 0) * X + controller.initial_memory] = 1.0
    sizes = [1]
    convention = TimeConvention(convention)
    decisions = convention.decisions(horizon)
    for t in range(decisions):
        layer = ((move if convention.moves(t, decisions) else look).T @ layer > 0).astype(float)
        sizes.append(int(layer.sum()))
    return sizes


def assert_same_values(got: Evaluation, want: Evaluation, *, atol: float = 1e-12) -> None:
    """Raise AssertionError unless ``got`` and ``want`` agree to ``atol`` (absolute) on H, P(W_T = 1), P(C = c),
    sum_y P(y) and both gradients, and exactly on the class names and the number of sequences."""
    for name in ("entropy_nats", "success_probability", "secret_probability", "total_probability"):
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=0.0, atol=atol, err_msg=name)
    np.testing.assert_allclose(got.class_probabilities, want.class_probabilities, rtol=0.0, atol=atol)
    np.testing.assert_allclose(got.entropy_gradient_nats, want.entropy_gradient_nats, rtol=0.0, atol=atol)
    np.testing.assert_allclose(got.success_gradient, want.success_gradient, rtol=0.0, atol=atol)
    assert got.class_names == want.class_names, (got.class_names, want.class_names)
    assert got.sequences == want.sequences, (got.sequences, want.sequences)
