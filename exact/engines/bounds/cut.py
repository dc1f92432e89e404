"""The cut: which nodes of a layer a bounded build keeps, over nested levels, and the cut nodes it stores.

The *width* rule keeps, in each layer, the candidates of largest p_r (U_r - L_r) (what cutting them would add to
the width of the interval, at the theta of the compile); the *mass* rule the heaviest (p_r). To make the width never
grow with N, the kept sets are nested: the build runs every level g of :data:`NESTED_SERIES` below N at once
(:func:`nested_levels`), level g keeping its own nodes of the level below plus the best of its other candidates
(children of its own kept nodes), up to g (:func:`select_nested`); the graph is that of the largest level g* <= N.
The kept set of each level is then a function of g alone, and K(g) contains K(g') for g >= g'. Scores that agree to
:data:`SCORE_PRECISION` tie, and ties are broken by a hash of the nodes' contents (:func:`content_hash`), so that
two builds whose sums differ in the last bits keep the same nodes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..graph.layers import index_dtype, transpose_times
from ..graph.merge import MERGE_TOLERANCE
from .reads import BeliefRows, BoolArray, FloatArray, IndexArray

#: One decade of the nested levels (times 10^k): the kept sets of the levels are nested (module docstring).
NESTED_SERIES = (1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0)
#: The rules that choose the nodes to keep.
CUT_RULES = ("width", "mass")
DEFAULT_CUT_RULE = "width"
#: Scores that agree to this relative precision tie, and ties are broken by the nodes' contents.
SCORE_PRECISION = 1e-9
_HASH_SEED = 20261222


def nested_levels(bound: int) -> list[int]:
    """The levels 1, 2, 3, 4, 5, 6, 8, 10, 12, 15, 20, 25, ... (:data:`NESTED_SERIES` times powers of 10, as whole
    numbers) up to ``bound``; the last is the number of nodes a layer a bound of ``bound`` keeps."""
    levels: set[int] = set()
    scale = 1
    while scale <= bound:
        levels.update(int(math.floor(s * scale)) for s in NESTED_SERIES if s * scale <= bound)
        scale *= 10
    return sorted(levels)


@dataclass(frozen=True, eq=False)
class CutLayer:
    """The cut nodes of one decision t >= 1: ``transition`` (the kept groups of decision t-1 x the cut nodes,
    entries q, as a layer's ``transition``), their ``memory``, and either their ``beliefs`` (normalised rows, dense
    or CSR: the terms are recomputed at each theta) or, when no term depends on theta, their per-unit ``upper``,
    ``lower`` (nats) and ``classes`` (P(C = c | r))."""

    transition: sp.csr_array
    memory: IndexArray
    beliefs: BeliefRows | None = None
    upper: FloatArray | None = None
    lower: FloatArray | None = None
    classes: FloatArray | None = None

    @property
    def n_nodes(self) -> int:
        return len(self.memory)

    @property
    def nbytes(self) -> int:
        parts = [self.transition.data, self.transition.indices, self.transition.indptr, self.memory]
        if isinstance(self.beliefs, np.ndarray):
            parts.append(self.beliefs)
        elif self.beliefs is not None:
            parts += [self.beliefs.data, self.beliefs.indices, self.beliefs.indptr]
        parts += [a for a in (self.upper, self.lower, self.classes) if a is not None]
        return sum(a.nbytes for a in parts)


def content_hash(memory: IndexArray, rows: BeliefRows) -> FloatArray:
    """A hash of each node's memory and belief rounded to the merge grid: the tie-break of the cut rule (a function
    of the node's contents, not of its number)."""
    weights = np.random.default_rng(_HASH_SEED).random(rows.shape[1] + 1) + 0.5
    if isinstance(rows, np.ndarray):
        out = np.rint(rows / MERGE_TOLERANCE) @ weights[:-1]
    else:
        grid = np.rint(rows.data / MERGE_TOLERANCE)
        out = np.bincount(
            np.repeat(np.arange(rows.shape[0]), np.diff(rows.indptr)),
            weights=grid * weights[rows.indices],
            minlength=rows.shape[0],
        )
    return out + memory * weights[-1]


def choose(score: FloatArray, content: FloatArray, slots: int) -> IndexArray:
    """The positions of the ``slots`` largest scores, ties (to :data:`SCORE_PRECISION` relative) broken by the
    smaller content hash."""
    if slots <= 0:
        return np.zeros(0, dtype=np.intp)
    if slots >= len(score):
        return np.arange(len(score))
    with np.errstate(divide="ignore"):
        rounded = np.where(score > 0, np.rint(np.log(np.where(score > 0, score, 1.0)) / SCORE_PRECISION), -np.inf)
    threshold = np.partition(rounded, len(rounded) - slots)[len(rounded) - slots]
    above = np.flatnonzero(rounded > threshold)
    tied = np.flatnonzero(rounded == threshold)
    tied = tied[np.argsort(content[tied], kind="stable")][: slots - len(above)]
    return np.concatenate([above, tied])


@dataclass(frozen=True)
class Candidates:
    """The children of one layer's kept groups: ``transition`` (groups x candidates, entries q, groups sorted by
    node), the groups' ``group_node``, ``group_key`` (x * A + a) and, per node, ``group_start``."""

    transition: sp.csr_array
    group_node: IndexArray
    group_key: IndexArray
    group_start: IndexArray

    def groups(self, nodes: int) -> int:
        """The number of groups of the first ``nodes`` nodes (groups are sorted by node)."""
        return int(self.group_start[nodes]) if nodes < len(self.group_start) else self.transition.shape[0]

    def prefix(self, nodes: int) -> sp.csr_array:
        """The rows of ``transition`` of the groups of the first ``nodes`` nodes."""
        Q, G = self.transition, self.groups(nodes)
        if G == Q.shape[0]:
            return Q
        end = Q.indptr[G]
        return sp.csr_array((Q.data[:end], Q.indices[:end], Q.indptr[: G + 1]), shape=(G, Q.shape[1]))


def select_nested(
    levels: Sequence[int],
    candidates: Candidates,
    level_mass: list[FloatArray],
    level_count: list[int],
    flat_psi: FloatArray,
    rule: str,
    terms: Callable[[], dict[str, FloatArray]],
    content: Callable[[], FloatArray],
) -> tuple[IndexArray, list[FloatArray], list[int]]:
    """The kept candidates of one layer over the nested levels (module docstring): returns their order (by the
    level that keeps them, then by content hash) and, per level, their masses and count (of that level or below).
    ``level_mass[i]`` and ``level_count[i]``: the same of the parents; ``terms`` (the candidates' per-unit
    :func:`~exact.engines.bounds.reads.unit_terms`) and ``content`` (their :func:`content_hash`) are called once a
    level must choose."""
    Q = candidates.transition
    n = Q.shape[1]
    node_level = np.searchsorted(np.asarray(level_count), np.arange(level_count[-1]), side="right")
    edge_level = np.repeat(node_level[candidates.group_node], np.diff(Q.indptr))
    first_level = np.full(n, len(levels), dtype=np.intp)
    np.minimum.at(first_level, Q.indices, edge_level)
    kept = np.zeros(n, dtype=bool)
    pieces: list[IndexArray] = []
    new_mass: list[FloatArray] = []
    new_count: list[int] = []
    worth: FloatArray | None = None
    hashes: FloatArray | None = None
    keep_order = np.zeros(0, dtype=np.intp)
    for i, g in enumerate(levels):
        G = candidates.groups(level_count[i])
        weights = level_mass[i][candidates.group_node[:G]] * flat_psi[candidates.group_key[:G]]
        m = transpose_times(candidates.prefix(level_count[i]), weights)
        reached = first_level <= i
        eligible = np.flatnonzero(reached & ~kept)
        if len(eligible):
            hashes = content() if hashes is None else hashes
            chosen = eligible
            if int(reached.sum()) > g:
                if worth is None:
                    unit = terms()
                    worth = unit["upper"] - unit["lower"] if rule == "width" else np.ones(n)
                chosen = eligible[choose(m[eligible] * worth[eligible], hashes[eligible], g - len(keep_order))]
            if len(chosen):
                chosen = chosen[np.argsort(hashes[chosen], kind="stable")]
                kept[chosen] = True
                pieces.append(chosen)
                keep_order = np.concatenate(pieces)
        new_mass.append(m[keep_order])
        new_count.append(len(keep_order))
    return keep_order, new_mass, new_count


def split_columns(
    matrix: sp.csr_array, keep: BoolArray, new_index: IndexArray, n: int
) -> tuple[sp.csr_array, IndexArray]:
    """The entries of ``matrix`` in the columns where ``keep``, renumbered by ``new_index`` (``n`` columns), and the
    positions of those entries in ``matrix.data``."""
    entries = np.flatnonzero(keep[matrix.indices])
    rows = np.repeat(np.arange(matrix.shape[0]), np.diff(matrix.indptr))[entries]
    indptr = np.zeros(matrix.shape[0] + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=matrix.shape[0]), out=indptr[1:])
    itype = index_dtype(max(n, len(entries)))
    out = sp.csr_array(
        (matrix.data[entries], new_index[matrix.indices[entries]].astype(itype), indptr.astype(itype)),
        shape=(matrix.shape[0], n),
    )
    return out, entries


__all__ = [
    "Candidates",
    "choose",
    "content_hash",
    "CUT_RULES",
    "CutLayer",
    "DEFAULT_CUT_RULE",
    "nested_levels",
    "NESTED_SERIES",
    "SCORE_PRECISION",
    "select_nested",
    "split_columns",
]
