"""The options of an engine and of a sampled estimate, each given as one argument (as scipy's ``options=``).

Every function that runs an exact engine (:func:`exact.evaluate`, :func:`exact.compile_graph`, the optimizers,
:func:`exact.trace_front`) takes ``engine``: an engine's name, shorthand for ``EngineOptions(engine=name)``, or an
:class:`EngineOptions` that adds the budgets, the observer, the progress report, the cluster and the bound. The
optimizers also take ``sampling``: None for exact values, or a :class:`SamplingOptions` for the paper's sampled
estimator (:mod:`exact.engines.sampled`). Both are frozen and checked when they are made, so a wrong value is
refused before any work starts, with the field named.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validation import choice, shown, whole_number
from ..errors import InvalidArgument
from .bounds.cut import CUT_RULES, DEFAULT_CUT_RULE
from .graph.budgets import DEFAULT_MAX_NODES, memory_budget
from .percall import DEFAULT_OBSERVER, check_observer
from .sampled import BASELINES, MAX_SAMPLES, SUCCESS_ESTIMATORS, generator
from .tree import DEFAULT_MAX_SEQUENCES

#: The engines that run in this process (what the optimizers accept).
SINGLE_PROCESS_ENGINES = ("merged", "tree", "per-call", "per-call-tree")
ENGINES = SINGLE_PROCESS_ENGINES + ("distributed",)
DEFAULT_ENGINE = "merged"
#: Samples per estimate of the sampled estimator when not given (the paper's M).
DEFAULT_SAMPLES = 1000


@dataclass(frozen=True)
class EngineOptions:
    """Which exact engine runs, and its budgets, observer, progress report, cluster and bound.

    Parameters
    ----------
    engine : {"merged", "tree", "per-call", "per-call-tree", "distributed"}
        ``"merged"``: the graph of merged (memory, belief) nodes (:func:`exact.engines.graph.compiled.compile_graph`);
        ``"tree"``: one leaf per observation-action sequence (the oracle); ``"per-call"`` / ``"per-call-tree"``:
        the forward and reverse passes at each theta, where the observer's beliefs depend on theta;
        ``"distributed"``: the merged graph sharded over a Ray cluster.
    max_nodes : int or None
        Most nodes of a merged graph over all layers (None: no bound).
    max_memory : int, "auto" or None
        Most bytes a graph build and one evaluation may need (``"auto"``: a fraction of the memory available;
        for the distributed engine, per worker).
    max_sequences : int or None
        Most sequences the tree engine enumerates.
    observer : {"observations+actions", "observations"}
        What Y holds: the paper's observer, or one from whom the actions are hidden.
    progress : callable or None
        Called after each layer of a build: ``progress(layer, nodes)`` by the merged engine, with a
        :class:`~exact.engines.distributed.graph.LayerReport` by the distributed one.
    workers, address : int or None, str or None
        The distributed engine's cluster: a local one of ``workers`` processes, or the one at ``address``.
    bound : int or None
        At most this many nodes a layer (the merged engine): a certified interval for H, P exact
        (:func:`exact.engines.bounds.build.compile_bounded`).
    bound_rule : {"width", "mass"}
        Which nodes a bounded layer keeps.

    Raises
    ------
    InvalidArgument
        A field of the wrong type or range, or one that does not go with ``engine`` (``workers`` and
        ``address`` need ``"distributed"``, ``bound`` needs ``"merged"``); the message names the field.

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> controller = problem.controller(1)
    >>> theta = controller.zero_parameters()
    >>> options = exact.EngineOptions(engine="tree", max_sequences=10_000)
    >>> ev = exact.evaluate(problem.product, controller, theta, 3, engine=options)
    >>> print(ev.engine, f"{ev.entropy_bits:.6f}", f"{ev.success_probability:.6f}", ev.sequences)
    tree 0.843755 0.296296 294
    >>> exact.EngineOptions(max_nodes=-1)
    Traceback (most recent call last):
    ...
    exact.errors.InvalidArgument: max_nodes must be a whole number >= 0; got -1
    """

    engine: str = DEFAULT_ENGINE
    max_nodes: int | None = DEFAULT_MAX_NODES
    max_memory: int | str | None = "auto"
    max_sequences: int | None = DEFAULT_MAX_SEQUENCES
    observer: str = DEFAULT_OBSERVER
    progress: Callable[..., None] | None = None
    workers: int | None = None
    address: str | None = None
    bound: int | None = None
    bound_rule: str = DEFAULT_CUT_RULE

    def __post_init__(self) -> None:
        choice(self.engine, "engine", ENGINES)
        for name in ("max_nodes", "max_sequences"):
            if getattr(self, name) is not None:
                whole_number(getattr(self, name), name, least=0)
        if self.max_memory != "auto":
            memory_budget(self.max_memory)
        check_observer(self.observer)
        if self.progress is not None and not callable(self.progress):
            raise InvalidArgument(f"progress must be callable or None; got {shown(self.progress)}")
        self._check_cluster()
        if self.bound is not None:
            whole_number(self.bound, "bound", least=1)
            if self.engine != "merged":
                raise InvalidArgument(
                    f"bound=N is built on the merged engine's graph; engine is {shown(self.engine)} "
                    f"(drop engine or bound)"
                )
        choice(self.bound_rule, "bound_rule", CUT_RULES)

    def _check_cluster(self) -> None:
        """``workers`` (>= 1) and ``address`` (a string) belong to the distributed engine."""
        if self.workers is None and self.address is None:
            return
        if self.engine != "distributed":
            raise InvalidArgument(
                f"workers and address are options of engine='distributed'; engine is {shown(self.engine)}"
            )
        if self.workers is not None:
            whole_number(self.workers, "workers", least=1)
        if self.address is not None and not isinstance(self.address, str):
            raise InvalidArgument(f"address must be a string HOST:PORT or None; got {shown(self.address)}")


def as_engine_options(engine: str | EngineOptions) -> EngineOptions:
    """``engine`` as :class:`EngineOptions`: a name is ``EngineOptions(engine=name)``; anything else but an
    EngineOptions raises :class:`~exact.errors.InvalidArgument`."""
    if isinstance(engine, EngineOptions):
        return engine
    if isinstance(engine, str):
        return EngineOptions(engine=engine)
    raise InvalidArgument(f"engine must be an engine's name or an EngineOptions; got {shown(engine)}")


@dataclass(frozen=True)
class SamplingOptions:
    """The sampled estimator's settings: M sequences an estimate, their random source and the estimator's form.

    Parameters
    ----------
    samples : int
        M, the sequences drawn for each estimate (default :data:`DEFAULT_SAMPLES`, the paper's).
    rng : numpy.random.Generator, int or None
        The random source: a Generator (used as is), a seed >= 0, or None (fresh entropy).
    baseline : {None, "leave-one-out"}
        None (the paper's score-function estimator) or the leave-one-out mean of the other samples.
    success_estimator : {"posterior", "indicator"}
        w_k = P(W_T = 1 | y_k) (Rao-Blackwellised, the default) or the indicator 1[v_T in F].

    Raises
    ------
    InvalidArgument
        A field of the wrong type or range; the message names the field.

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> controller = problem.controller(1)
    >>> sampling = exact.SamplingOptions(samples=200, rng=0)
    >>> result = exact.minimize_objective(
    ...     problem.product, controller, 3, method="fixed-step", options={"maxiter": 3}, sampling=sampling
    ... )
    >>> result.estimator, result.nit, result.samples
    ('sampled', 3, 200)
    >>> exact.SamplingOptions(baseline="mean")
    Traceback (most recent call last):
    ...
    exact.errors.InvalidArgument: baseline must be one of None, 'leave-one-out'; got 'mean'
    """

    samples: int = DEFAULT_SAMPLES
    rng: np.random.Generator | int | None = None
    baseline: str | None = None
    success_estimator: str = "posterior"

    def __post_init__(self) -> None:
        whole_number(self.samples, "samples", least=2, most=MAX_SAMPLES, where="(standard errors need two)")
        if not isinstance(self.rng, np.random.Generator):
            generator(self.rng)  # refuses anything but a seed >= 0 or None, naming rng
        choice(self.baseline, "baseline", BASELINES)
        choice(self.success_estimator, "success_estimator", SUCCESS_ESTIMATORS)

    def estimator_options(self) -> dict[str, Any]:
        """``baseline`` and ``success_estimator``, as keywords of :meth:`exact.engines.sampled.Sampler.estimate`."""
        return {"baseline": self.baseline, "success_estimator": self.success_estimator}


__all__ = [
    "DEFAULT_ENGINE",
    "DEFAULT_SAMPLES",
    "ENGINES",
    "EngineOptions",
    "SINGLE_PROCESS_ENGINES",
    "SamplingOptions",
    "as_engine_options",
]
