"""Budgets of a pass over the sequence graph: how many nodes and bytes it will need, projected as it runs.

A pass (a compile, :class:`~exact.engines.graph.build.LayerBuild`, or the value-only pass,
:class:`~exact.engines.graph.forward.ValuePass`) builds one decision a step. After each step the nodes of the
decisions not yet built are projected from the growth of those built (:func:`log_projection`), and the bytes and
seconds from what the steps measured (:func:`project_build`); the pass is refused
(:class:`~exact.errors.EnumerationTooLarge`, with the estimate, the budget and the ways out) as soon as a projection
exceeds a budget (:func:`check_node_budget`, :func:`check_memory_budget`), before the work is done.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

import numpy as np

from ...errors import EnumerationTooLarge, InvalidArgument
from ..operators import format_log_size
from .layers import sequence_dtype

if TYPE_CHECKING:
    from .build import LayerBuild

#: Default budget on the number of merged nodes over all layers.
DEFAULT_MAX_NODES = 5_000_000
#: The budget is extrapolated from the layers' growth once a layer has at least this many nodes.
PROJECT_FROM_LAYER = 1000
#: The default memory budget of a pass: this fraction of the memory available when it starts.
MEMORY_FRACTION = 0.5
#: Bytes an evaluation holds beyond the graph (:meth:`~exact.engines.graph.compiled.SequenceGraph.evaluate`;
#: measured on the grid, 22.7M groups): per group (its probability, mass and key, the keys' range), per group of a
#: non-last decision (its values-to-go) and per node of the last decision (its leaf sums per node).
EVALUATION_GROUP_BYTES = 28
EVALUATION_INNER_GROUP_BYTES = 16
EVALUATION_LEAF_NODE_BYTES = 52
#: Bytes the build holds per node of the decision it builds (the merge table's digest, node and memory, the origin
#: of a last-decision node), per edge of the step (the edge arrays and their sort into groups), and per chunk byte
#: (the chunk's rows, their grid and digests).
TABLE_NODE_BYTES = 32
EDGE_WORK_BYTES = 48
CHUNK_WORK = 6
#: CPU seconds of one evaluation per group (value and both gradients; measured on the grid at T = 9).
EVALUATION_SECONDS_PER_GROUP = 2e-8
#: The step into the last decision costs this many times a step's CPU seconds per edge (its leaf sums; grid).
LAST_STEP_SECONDS = 2.0
#: A dry run builds the decisions while the next one is projected to have at most this many nodes.
DRY_RUN_NODES = 100_000


# ------------------------------------------------------------------------------------------------------ nodes


def log_projection(sizes: list[int], remaining: int, *, last: bool = False) -> float:
    """log of the nodes the remaining layers are projected to add (``last``: log of the size of the last of them),
    from the last layers' growth, in logs (never overflows).

    Of the last three growth ratios r_k = n_k / n_{k-1}: geometric growth keeps r_k - 1 constant, polynomial growth
    n_k ~ k^p keeps (r_k - 1) k ~ p constant. The model whose quantity varies less (relative spread) is used:
    polynomial (power fitted on the last three layers), or geometric at the geometric mean of the ratios."""
    if remaining <= 0:
        return -math.inf
    n = sizes[-1]
    recent = sizes[-4:]
    ratios = [b / max(a, 1) for a, b in zip(recent, recent[1:], strict=False)]
    t = len(sizes) - 1
    if len(ratios) >= 3 and t >= 4 and all(r > 1 for r in ratios):  # t = 3: the power fit divides by 0
        steps = [t - 2, t - 1, t]
        linear = [(r - 1) * k for r, k in zip(ratios, steps, strict=True)]
        if _spread(linear) < _spread([r - 1 for r in ratios]):
            power = max(0.0, math.log(n / max(sizes[-4], 1)) / math.log(t / (t - 3)))
            return _log_polynomial(n, t, power, remaining, last)
    growth = math.exp(sum(math.log(max(r, 1e-300)) for r in ratios) / len(ratios)) if ratios else 1.0
    if growth <= 1.0 + 1e-12:
        return math.log(n) + (0.0 if last else math.log(remaining))
    log_g = math.log(growth)
    if last:
        return math.log(n) + remaining * log_g
    # sum_{k=1..r} g^k = g (g^r - 1) / (g - 1)
    log_geometric = remaining * log_g + (math.log1p(-math.exp(-remaining * log_g)) if remaining * log_g < 700 else 0)
    return math.log(n) + log_g + log_geometric - math.log(growth - 1.0)


def _spread(values: list[float]) -> float:
    """(max - min) / mean of positive values; infinite when the mean is not positive."""
    mean = sum(values) / len(values)
    return math.inf if mean <= 0 else (max(values) - min(values)) / mean


def _log_polynomial(n: int, t: int, power: float, remaining: int, last: bool) -> float:
    """log of sum_{k=1..r} n ((t + k) / t)^p (``last``: of its last term, n ((t + r) / t)^p), the sum by the
    midpoint rule: n / t^p times the integral of x^p over [t + 1/2, t + r + 1/2]."""
    if last:
        return math.log(n) + power * math.log((t + remaining) / t)
    high, low = t + remaining + 0.5, t + 0.5
    return (
        math.log(n)
        - power * math.log(t)
        - math.log(power + 1)
        + (power + 1) * math.log(high)
        + math.log1p(-math.exp((power + 1) * (math.log(low) - math.log(high))))
    )


def projected_sizes(sizes: list[int], decisions: int, *, grow: bool = True) -> list[int]:
    """``sizes`` (the nodes of the decisions built) followed by the projected nodes of the others up to
    ``decisions``: :func:`log_projection` of the sizes built (``grow=False``: as many as the last one built)."""
    measured = list(sizes)
    out = list(sizes)
    for ahead in range(1, decisions - len(measured) + 1):
        log_size = log_projection(measured, ahead, last=True) if grow else math.log(measured[-1])
        out.append(max(1, int(round(math.exp(min(log_size, 60))))))
    return out


def log_total_nodes(sizes: list[int], remaining: int) -> float:
    """log of the nodes built so far (``sizes``, one per layer) plus the nodes the ``remaining`` layers are projected
    to add (:func:`log_projection`, once the last layer has :data:`PROJECT_FROM_LAYER` nodes): the quantity every
    node budget (single-process, distributed, per-call) is checked against."""
    built = sum(sizes)
    ahead = log_projection(sizes, remaining) if sizes[-1] >= PROJECT_FROM_LAYER else -math.inf
    return math.log(built + math.exp(min(ahead, 700))) if ahead < 700 else ahead


def check_node_budget(
    sizes: list[int],
    remaining: int,
    max_nodes: int | None,
    *,
    horizon: int,
    layers: int,
    where: str = "",
    advice: str = "the sampled estimators",
) -> None:
    """Refuse (:class:`~exact.errors.EnumerationTooLarge`) once the nodes built (``sizes``, one per layer) or
    projected over the ``remaining`` layers (:func:`log_total_nodes`) exceed ``max_nodes`` (None: no budget);
    ``where`` qualifies the last layer's size (e.g. " over 2 workers"), ``advice`` is the way out besides a smaller
    horizon or memory."""
    if max_nodes is None:
        return
    log_total = log_total_nodes(sizes, remaining)
    if sum(sizes) > max_nodes or log_total > math.log(max_nodes):
        raise EnumerationTooLarge(
            f"the sequence graph at horizon {horizon} would have about {format_log_size(log_total)} nodes "
            f"(layer {len(sizes) - 1} of {layers} has {sizes[-1]:,}{where}, growing "
            f"{sizes[-1] / max(sizes[-2], 1):.2f}x per step), over the budget of {max_nodes:,} (max_nodes); use a "
            f"smaller horizon or memory, {advice}, or raise max_nodes (None lifts it)",
            estimate=math.exp(min(log_total, 709)),
            budget=max_nodes,
        )


class Stepped(Protocol):
    """A pass built one decision a :meth:`step` (a :class:`~exact.engines.graph.build.LayerBuild` or a
    :class:`~exact.engines.graph.forward.ValuePass`): ``sizes``, the nodes of the decisions built."""

    sizes: list[int]

    @property
    def done(self) -> bool: ...

    def step(self) -> None: ...


S = TypeVar("S", bound=Stepped)


def dry_run(run: S, build_nodes: int) -> S:
    """``run`` stepped while the next decision is projected (:func:`log_projection`) to have at most
    ``build_nodes`` nodes, or to its end: what a projection of the whole pass is made from."""
    while not run.done:
        if len(run.sizes) > 1 and math.exp(min(log_projection(run.sizes, 1, last=True), 60)) > build_nodes:
            break
        run.step()
    return run


# ------------------------------------------------------------------------------------------------------ memory


def resident_bytes() -> int:
    """This process's resident memory now, in bytes (Linux's /proc/self/statm; 0 where unknown)."""
    try:
        with open("/proc/self/statm") as handle:
            return int(handle.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError, AttributeError):
        return 0


def available_memory() -> int | None:
    """Bytes of memory available to this process now (``MemAvailable`` of /proc/meminfo, else the physical memory
    the OS reports); None when unknown."""
    try:
        with open("/proc/meminfo") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def memory_budget(max_memory: int | str | None) -> int | None:
    """The bytes ``max_memory`` allows: ``"auto"``, :data:`MEMORY_FRACTION` of the memory available now; None, no
    budget; else a whole number of bytes >= 1 (refused otherwise: :class:`~exact.errors.InvalidArgument`)."""
    if max_memory == "auto":
        free = available_memory()
        return None if free is None else int(MEMORY_FRACTION * free)
    if max_memory is None:
        return None
    if isinstance(max_memory, bool) or not isinstance(max_memory, int | np.integer) or max_memory < 1:
        raise InvalidArgument(f"max_memory must be a number of bytes >= 1, 'auto' or None; got {max_memory!r}")
    return int(max_memory)


def format_bytes(size: float) -> str:
    """``size`` bytes for messages, in the largest of GB, MB and KB that it reaches (three digits)."""
    for unit, scale in (("GB", 2**30), ("MB", 2**20), ("KB", 2**10)):
        if size >= scale:
            return f"{size / scale:.3g} {unit}"
    return f"{size:.0f} B"


def check_budget_arguments(max_nodes: Any, chunk_bytes: Any, spill_after: Any) -> None:
    """Refuse (:class:`~exact.errors.InvalidArgument`) a ``max_nodes``, ``chunk_bytes`` or ``spill_after`` that is
    not a whole number of the right range (``max_nodes`` and ``spill_after`` may be None)."""
    for name, value, least, optional in (
        ("max_nodes", max_nodes, 1, True),
        ("chunk_bytes", chunk_bytes, 1, False),
        ("spill_after", spill_after, 0, True),
    ):
        if value is None and optional:
            continue
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < least:
            raise InvalidArgument(
                f"{name} must be a whole number >= {least}{' or None' if optional else ''}; got {value!r}"
            )


# ------------------------------------------------------------------------------------------------ projections


@dataclass(frozen=True)
class Projection:
    """What a pass is projected to need: ``nodes`` per decision (built ones measured), ``peak_bytes`` (the process's
    peak resident memory: ``base_bytes`` at its start plus its own), ``seconds`` (CPU seconds) and ``built`` (the
    decisions whose nodes were built, not projected)."""

    nodes: tuple[int, ...]
    peak_bytes: int
    seconds: float
    built: int
    base_bytes: int

    @property
    def total_nodes(self) -> int:
        """The nodes over all decisions."""
        return sum(self.nodes)

    @property
    def own_bytes(self) -> int:
        """The peak beyond the memory the process held when the pass started (what ``max_memory`` bounds)."""
        return self.peak_bytes - self.base_bytes

    def to_dict(self) -> dict[str, Any]:
        """The projection as JSON-ready numbers."""
        return {
            "projected_nodes": self.total_nodes,
            "projected_nodes_per_layer": list(self.nodes),
            "projected_peak_bytes": self.peak_bytes,
            "projected_seconds": self.seconds,
            "layers_built": self.built,
        }


@dataclass(frozen=True)
class BuildProjection(Projection):
    """What a compile (:func:`~exact.engines.graph.compiled.compile_graph`) and one evaluation of its graph are
    projected to need.

    The nodes of the decisions not built follow the growth of those built (:func:`log_projection`: geometric or
    polynomial); the bytes and CPU seconds scale what the steps built measured per node, per edge and per group
    (:func:`project_build`).

    Attributes
    ----------
    nodes : tuple of int
        The nodes per decision, the first ``built`` measured, the others projected.
    peak_bytes : int
        The process's projected peak resident memory: ``base_bytes`` plus the larger of the largest step of the build
        and the graph with one evaluation.
    seconds : float
        Projected CPU seconds of the build and one evaluation.
    built : int
        The decisions whose nodes were built.
    base_bytes : int
        The process's resident memory when the build started.
    graph_bytes : int
        Projected bytes of the stored graph.

    See Also
    --------
    exact.project_compile : the projection of a compile from a dry run.
    exact.ValueProjection : the same for the value-only pass.

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> projection = exact.project_compile(problem.product, problem.controller(), 3)
    >>> projection.nodes, projection.total_nodes, projection.built
    ((1, 3, 5, 19), 28, 4)
    >>> projection.own_bytes == projection.peak_bytes - projection.base_bytes
    True
    """

    graph_bytes: int

    def to_dict(self) -> dict[str, Any]:
        """The projection as JSON-ready numbers, with the stored graph's bytes."""
        return {**super().to_dict(), "projected_graph_bytes": self.graph_bytes}


def step_bytes(
    graph: float,
    parents: float,
    children: float,
    row_bytes: float,
    edges: float,
    leaf_bytes: float,
    layer_bytes: float,
    chunk_bytes: int,
) -> float:
    """The bytes one step of :class:`~exact.engines.graph.build.LayerBuild` holds at its peak: the ``graph``
    before it, the parents' rows and the children's (``leaf_bytes`` > 0: the step into the last decision, whose
    rows are not kept, but its leaf arrays), the merge table, the edges' work, the stored layer and the chunk."""
    return (
        graph
        + parents * row_bytes
        + (leaf_bytes if leaf_bytes else children * row_bytes)
        + children * TABLE_NODE_BYTES
        + edges * EDGE_WORK_BYTES
        + layer_bytes
        + CHUNK_WORK * min(chunk_bytes, edges * row_bytes)
    )


def project_build(build: LayerBuild, *, grow: bool = True) -> BuildProjection:
    """The projection of the rest of ``build`` (a :class:`~exact.engines.graph.build.LayerBuild` part-way or done)
    and one evaluation.

    Nodes of the decisions not built: :func:`projected_sizes`. Bytes, from what the build measured: a non-last
    decision stores, per node, the bytes its last built one stored per node; the last stores per group its leaf
    arrays (2 + k floats, a count and two indices) at the groups per node and edges per node measured. The peak is
    the larger of the largest step (:func:`step_bytes`) and the graph with one evaluation
    (:data:`EVALUATION_GROUP_BYTES` ...). Seconds: the CPU seconds per edge of the last step built, and
    :data:`EVALUATION_SECONDS_PER_GROUP`."""
    built, L = len(build.sizes), build.decisions  # decisions 0..L-1
    sizes = projected_sizes(build.sizes, L, grow=grow)
    n_last, groups_per_node = sizes[-1], build.groups_per_node
    leaf_group_bytes = (
        4 + 4 + 8 * (2 + build.ops.classes) + sequence_dtype(build.ops.O).itemsize + (48 if build.biased else 0)
    )
    leaf_bytes = n_last * (groups_per_node * leaf_group_bytes + 8)
    graph, peak_step = float(build.graph_bytes), build.peak_own
    for t in range(built - 1, L - 1):  # the steps not yet done: t -> t + 1
        last = t + 1 == L - 1
        layer_bytes = sizes[t] * build.inner_bytes_per_node
        edges = sizes[t] * build.edges_per_node
        at_peak = step_bytes(
            graph,
            sizes[t],
            sizes[t + 1],
            build.row_bytes,
            edges,
            leaf_bytes if last else 0,
            layer_bytes,
            build.chunk_bytes,
        )
        peak_step = max(peak_step, at_peak)
        graph += layer_bytes + (leaf_bytes if last else 0)
    groups = sum(sizes) * groups_per_node
    evaluation = (
        graph
        + EVALUATION_GROUP_BYTES * groups
        + EVALUATION_INNER_GROUP_BYTES * (groups - n_last * groups_per_node)
        + EVALUATION_LEAF_NODE_BYTES * n_last
    )
    edges_ahead = sum(
        sizes[t] * build.edges_per_node * (LAST_STEP_SECONDS if t == L - 2 and t > built - 2 else 1.0)
        for t in range(built - 1, L - 1)
    )
    seconds = sum(build.seconds) + edges_ahead * build.seconds_per_edge + EVALUATION_SECONDS_PER_GROUP * groups
    return BuildProjection(
        nodes=tuple(sizes),
        peak_bytes=build.base_bytes + int(max(peak_step, evaluation)),
        graph_bytes=int(graph),
        seconds=float(seconds),
        built=built,
        base_bytes=build.base_bytes,
    )


def check_memory_budget(build: LayerBuild, budget: int) -> None:
    """Refuse (:class:`~exact.errors.EnumerationTooLarge`, naming the projection, the budget and the ways out) a
    build whose own peak (:attr:`Projection.own_bytes`) is projected over ``budget`` bytes."""
    projection = project_build(build, grow=build.sizes[-1] >= PROJECT_FROM_LAYER)  # once growth means something
    if projection.own_bytes > budget:
        raise EnumerationTooLarge(
            f"the sequence graph at horizon {build.horizon} would need about {format_bytes(projection.own_bytes)} "
            f"of memory to build and evaluate (layer {build.t} of {build.decisions - 1} has {build.sizes[-1]:,} "
            f"nodes, about {projection.total_nodes:,} in all, {format_bytes(projection.graph_bytes)} stored), over "
            f"the memory budget of {format_bytes(budget)} (max_memory); use a smaller horizon or memory, the "
            f"value-only pass (gradient=False), the sampled estimators, or raise max_memory (None lifts it)",
            estimate=projection.own_bytes,
            budget=budget,
        )


__all__ = [
    "CHUNK_WORK",
    "DEFAULT_MAX_NODES",
    "DRY_RUN_NODES",
    "EDGE_WORK_BYTES",
    "EVALUATION_GROUP_BYTES",
    "EVALUATION_INNER_GROUP_BYTES",
    "EVALUATION_LEAF_NODE_BYTES",
    "EVALUATION_SECONDS_PER_GROUP",
    "LAST_STEP_SECONDS",
    "MEMORY_FRACTION",
    "PROJECT_FROM_LAYER",
    "TABLE_NODE_BYTES",
    "BuildProjection",
    "Projection",
    "Stepped",
    "available_memory",
    "check_budget_arguments",
    "check_memory_budget",
    "check_node_budget",
    "dry_run",
    "format_bytes",
    "log_projection",
    "log_total_nodes",
    "memory_budget",
    "projected_sizes",
    "project_build",
    "resident_bytes",
    "step_bytes",
]
