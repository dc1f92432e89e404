"""A layer's children, chunk by chunk: the one expansion every pass over the sequence graph is made of.

:func:`expand_layer` computes the children b' = (b * E(o|., a)) T^a / q, q = P(o | b, a) (Prop. 1), of a batch of
nodes for one action at a time, in chunks of parents whose child rows take about a given number of bytes, in the
order of the whole layer's edges (action, parent, observation). The compile
(:class:`~exact.engines.graph.build.LayerBuild`), the value-only pass (:class:`~exact.engines.graph.forward.ValuePass`)
and the sharded build (:mod:`exact.engines.distributed.graph`) merge the chunks as they arrive; each chunk's numbers
are the same for every chunk size and on any thread (:func:`in_order`).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, Literal, TypeVar, overload

from ..operators import Rows, StepOperators, normalise_rows
from .layers import Array
from .merge import RowStore

#: Bytes of child rows one chunk computes at once (the default of every pass).
CHUNK_BYTES = 16 * 2**20

#: One chunk of children: (action index, parent, observation, child rows, child memory, q).
Chunk = tuple[int, Array, Array, Rows, Array, Array]
#: A chunk whose rows may be left unnormalised: q is None then.
RawChunk = tuple[int, Array, Array, Rows, Array, Array | None]
R = TypeVar("R")


@overload
def expand_layer(
    ops: StepOperators,
    store: RowStore,
    memory: Array,
    t: int,
    sparse: bool,
    chunk_bytes: int,
    *,
    normalise: Literal[True] = True,
    pool: ThreadPoolExecutor | None = None,
) -> Iterator[Chunk]: ...


@overload
def expand_layer(
    ops: StepOperators,
    store: RowStore,
    memory: Array,
    t: int,
    sparse: bool,
    chunk_bytes: int,
    *,
    normalise: bool,
    pool: ThreadPoolExecutor | None = None,
) -> Iterator[RawChunk]: ...


def expand_layer(
    ops: StepOperators,
    store: RowStore,
    memory: Array,
    t: int,
    sparse: bool,
    chunk_bytes: int,
    *,
    normalise: bool = True,
    pool: ThreadPoolExecutor | None = None,
) -> Iterator[RawChunk]:
    """The children of decision t's nodes (rows ``store``, memories ``memory``), chunk after chunk in the order of
    the whole layer's edges (action, parent, observation): yields ``(action, parent, obs, child, child_memory, q)``
    per chunk of parents whose child rows take about ``chunk_bytes``, ``parent`` numbered in the layer, ``child``
    dense or CSR (``sparse``) and normalised in place with ``q`` = psi(a | x) P(o | b, a) its former sums
    (``normalise=False``: the rows unnormalised and ``q`` None). With a ``pool`` of threads, the next chunks are
    computed while the caller works on this one (:func:`in_order`); each chunk's numbers are the same."""
    n = len(memory)
    row_bytes = 16 * max(store.mean_support(), 1.0) if sparse else 8 * ops.N
    per_chunk = max(1, int(chunk_bytes // (row_bytes * ops.O)))
    chunks = ((i, lo, min(n, lo + per_chunk)) for i in range(len(ops.act)) for lo in range(0, n, per_chunk))

    def expand(i: int, lo: int, hi: int) -> RawChunk:
        mem = memory[lo:hi]
        parent, _, obs, child = ops.children(store.rows(lo, hi), mem, t, action=i, sparse=sparse)
        q = normalise_rows(child) if normalise and len(parent) else None
        parent += lo
        return i, parent, obs, child, ops.update[mem[parent - lo], obs], q

    for chunk in in_order(pool, expand, chunks):
        if len(chunk[1]):
            yield chunk


def in_order(
    pool: ThreadPoolExecutor | None, fn: Callable[..., R], items: Iterable[tuple[Any, ...]], ahead: int = 2
) -> Iterator[R]:
    """``fn(*item)`` for each item, in the items' order: on a thread ``pool``, at most ``ahead`` computed ahead of
    the caller (so the memory in flight is bounded); without one, one after another."""
    if pool is None:
        for item in items:
            yield fn(*item)
        return
    pending: deque[Future[R]] = deque()
    for item in items:
        pending.append(pool.submit(fn, *item))
        if len(pending) > ahead:
            yield pending.popleft().result()
    while pending:
        yield pending.popleft().result()


__all__ = ["CHUNK_BYTES", "Chunk", "RawChunk", "expand_layer", "in_order"]
