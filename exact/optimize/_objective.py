"""The exact objective the optimizers descend: theta -> one Evaluation, and the history of the thetas evaluated."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from ..engines.dispatch import compile_graph, evaluate, single_blas_thread, theta_dependent_message
from ..engines.graph.compiled import SequenceGraph
from ..engines.options import EngineOptions
from ..engines.percall import beliefs_depend_on_theta
from ..engines.result import Evaluation
from ..engines.sampled import SampledEvaluation
from ..errors import InvalidArgument
from ..model.controllers import FiniteStateController
from ..model.product import ProductPOMDP
from ..model.time import product_convention

#: The kinds of history row: the point an iteration accepted (the start is iteration 0), or a point the method
#: evaluated on the way (a line-search trial, a rejected step).
HISTORY_KINDS = ("iteration", "trial")

if TYPE_CHECKING:  # the distributed engine's graph, duck-typed like SequenceGraph
    from ..engines.distributed.graph import DistributedGraph


def history_entry(
    index: int, ev: Evaluation | SampledEvaluation, *, kind: str = "iteration", iteration: int | None = None
) -> dict:
    """One row of an optimisation history: the evaluation's index, its ``kind`` (:data:`HISTORY_KINDS`), the
    iteration it belongs to (an iteration's accepted point, or the iteration whose search tried it), and H, P and
    the objective; a sampled evaluation adds the standard errors of its estimates."""
    entry = {
        "evaluation": index,
        "kind": kind,
        "iteration": index if iteration is None else iteration,
        "entropy_bits": ev.entropy_bits,
        "entropy_nats": ev.entropy_nats,
        "success_probability": ev.success_probability,
        "objective": ev.objective,
    }
    if isinstance(ev, SampledEvaluation):
        entry.update(
            entropy_bits_se=ev.entropy_bits_se,
            success_probability_se=ev.success_probability_se,
            objective_se=ev.objective_se,
        )
    return entry


def check_optimizer_engine(options: EngineOptions, controller: FiniteStateController) -> None:
    """Refuse (:class:`~exact.errors.InvalidArgument`) the engine options an optimizer cannot descend: the
    distributed engine (it comes as a compiled graph), a bound (:func:`minimize_upper_bound` descends that), and
    the merged or tree engine where the observer's beliefs depend on theta."""
    if options.engine == "distributed":
        raise InvalidArgument(
            "the optimizers take the distributed engine as a compiled graph: pass "
            "graph=exact.engines.distributed.graph.compile_distributed_graph(...) (engine as default)"
        )
    if options.bound is not None:
        raise InvalidArgument(
            "the optimizers descend exact values; a bounded graph's upper bound is descended by "
            "exact.optimize.upper_bound.minimize_upper_bound"
        )
    if options.engine in ("merged", "tree") and beliefs_depend_on_theta(controller, options.observer):
        raise InvalidArgument(theta_dependent_message(options.engine, controller, options.observer))


class ExactObjective:
    """theta -> the exact :class:`~exact.engines.result.Evaluation` of one problem: on a graph compiled once
    (``engine="merged"``) or by the engine per call (``"tree"``, whose size is checked on the first call only,
    ``"per-call"``, ``"per-call-tree"``). Remembers the last evaluation (scipy asks for the value, the gradient and
    the constraints at one theta) and records every distinct theta evaluated in :attr:`history`."""

    def __init__(
        self,
        product: ProductPOMDP,
        controller: FiniteStateController,
        horizon: int,
        *,
        engine: EngineOptions,
        alpha: float,
        entropy_unit: str,
        gradient: str,
        graph: SequenceGraph | DistributedGraph | None = None,
    ):
        check_optimizer_engine(engine, controller)
        self.product, self.controller, self.horizon, self.engine = product, controller, horizon, engine
        self.objective: dict[str, Any] = dict(alpha=alpha, entropy_unit=entropy_unit, gradient=gradient)
        self.graph: SequenceGraph | DistributedGraph | None = None
        self._checked = dataclasses.replace(engine, max_sequences=None)  # after the first call
        if graph is not None:  # a graph compiled by the caller (one for all the solves of a front; a distributed one)
            if engine.engine != "merged":
                raise InvalidArgument(f"a compiled graph is the merged engine; engine is {engine.engine!r}")
            if graph.product is not product or graph.horizon != horizon:
                raise InvalidArgument("the graph was compiled for another product or horizon")
            self.graph = graph.with_controller(controller)
        elif engine.engine == "merged":
            with single_blas_thread():
                self.graph = cast(SequenceGraph, compile_graph(product, controller, horizon, engine=engine))
        self._last: tuple[bytes, Evaluation] | None = None
        self.new_run()

    def new_run(self, *, every_call_an_iteration: bool = False) -> None:
        """Start a new :attr:`history` (one per start of a multi-start): its first evaluation is iteration 0; later
        ones are trials until :meth:`mark_iteration` names them accepted (or, for the fixed step, every call is one
        iteration)."""
        self.history: list[dict] = []
        self._rows: dict[bytes, int] = {}
        self._iterations = 0
        self._every_call_an_iteration = every_call_an_iteration

    def __call__(self, theta: np.ndarray) -> Evaluation:
        theta = np.asarray(theta, dtype=float).reshape(self.controller.parameter_shape)
        key = theta.tobytes()
        if self._last is not None and self._last[0] == key:
            return self._last[1]
        ev = self._evaluate(self.controller, theta, self.graph, self.objective, self.engine)
        self.engine = self._checked  # the tree's size was checked; later calls run unchecked
        self._last = (key, ev)
        if key not in self._rows:
            index = len(self.history)
            accepted = index == 0 or self._every_call_an_iteration
            self._rows[key] = index
            self.history.append(
                history_entry(
                    index,
                    ev,
                    kind="iteration" if accepted else "trial",
                    iteration=index if self._every_call_an_iteration else self._iterations + (0 if index == 0 else 1),
                )
            )
        return ev

    def mark_iteration(self, theta: np.ndarray) -> Evaluation:
        """Record that the method accepted ``theta`` as its next iterate: its history row becomes that iteration's
        (evaluated first if it never was)."""
        theta = np.asarray(theta, dtype=float).reshape(self.controller.parameter_shape)
        ev = self(theta)
        self._iterations += 1
        row = self.history[self._rows[theta.tobytes()]]
        row.update(kind="iteration", iteration=self._iterations)
        return ev

    def evaluate_other(self, controller: FiniteStateController) -> Evaluation:
        """The same problem under another controller of the same memory structure (e.g. a rounded policy)."""
        graph = None if self.graph is None else self.graph.with_controller(controller)
        objective = dict(self.objective, gradient="true")
        return self._evaluate(controller, controller.zero_parameters(), graph, objective, self._checked)

    def _evaluate(
        self,
        controller: FiniteStateController,
        theta: np.ndarray,
        graph: SequenceGraph | DistributedGraph | None,
        objective: dict[str, Any],
        engine: EngineOptions,
    ) -> Evaluation:
        """On ``graph`` (compiled once), or by :func:`exact.engines.dispatch.evaluate` with ``engine`` (tree,
        per-call) and its budgets."""
        if graph is None:
            return cast(Evaluation, evaluate(self.product, controller, theta, self.horizon, engine=engine, **objective))
        with single_blas_thread():
            return graph.evaluate(theta, **objective)

    def reached_memory(self) -> np.ndarray:
        """Boolean mask of the memory states in which the controller acts with positive probability at some
        decision: from the graph's nodes; for the tree engine, the memory states reachable through the memory
        update within the horizon (an over-approximation; also for a distributed graph, whose nodes live on the
        workers)."""
        reached = np.zeros(self.controller.n_memory, dtype=bool)
        layers = getattr(self.graph, "layers", None)
        if layers is not None:
            for layer in layers:
                reached[layer.memory] = True
            return reached
        frontier = {int(self.controller.initial_memory)}
        update = self.controller.memory_update
        for _ in range(product_convention(self.product).decisions(self.horizon)):
            reached[list(frontier)] = True
            frontier = {int(x) for m in frontier for x in update[m]}
        return reached


__all__ = ["HISTORY_KINDS", "ExactObjective", "check_optimizer_engine", "history_entry"]
