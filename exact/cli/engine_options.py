"""The engine and its budgets, and the cluster of ``--engine distributed``, from the command line's options (the
engine options themselves are added by :func:`exact.cli.options.add_problem_options`)."""

from __future__ import annotations

import argparse
import contextlib
import signal
from collections.abc import Callable, Iterator
from types import FrameType
from typing import TypedDict, TypeVar

from ..engines.graph.budgets import DEFAULT_MAX_NODES
from ..engines.options import EngineOptions
from ..engines.percall import DEFAULT_OBSERVER
from .options import UsageError

ResultT = TypeVar("ResultT")


class GraphBudgets(TypedDict):
    """The compiled graph's budgets, as keyword arguments of :func:`exact.engines.graph.compiled.compile_graph`
    and of what builds one."""

    max_nodes: int | None
    max_memory: int | str | None


class ClusterOptions(TypedDict, total=False):
    """The cluster of ``--engine distributed`` (both keys, one of them None), or no key for the other engines."""

    workers: int | None
    address: str | None


def engine_options(
    args: argparse.Namespace,
    *,
    observer: str = DEFAULT_OBSERVER,
    progress: Callable[..., None] | None = None,
    workers: int | None = None,
    address: str | None = None,
) -> EngineOptions:
    """The engine and its budgets as :class:`~exact.engines.options.EngineOptions` (the engine as
    :class:`~exact.cli.problems.Settings` resolved it: ``--engine``, or the default for the problem's observer and
    controller), with the observer, the progress report and the cluster given."""
    max_nodes: int | None = None
    max_memory: int | str | None = None
    max_sequences: int | None = None
    if not args.force:
        max_nodes = DEFAULT_MAX_NODES if args.max_nodes is None else args.max_nodes
        max_memory = "auto" if args.max_memory is None else args.max_memory
        max_sequences = args.max_sequences
    return EngineOptions(
        engine=args.engine,
        max_nodes=max_nodes,
        max_memory=max_memory,
        max_sequences=max_sequences,
        observer=observer,
        progress=progress,
        workers=workers,
        address=address,
    )


def graph_budgets(args: argparse.Namespace) -> GraphBudgets:
    """The compiled graph's budgets (``max_nodes``, ``max_memory``) from the command line."""
    options = engine_options(args)
    return {"max_nodes": options.max_nodes, "max_memory": options.max_memory}


def asked_for(result: object, kind: type[ResultT]) -> ResultT:
    """``result`` of :func:`exact.engines.dispatch.evaluate`, checked to be the ``kind`` its options ask for
    (a :class:`~exact.engines.bounds.compiled.BoundedEvaluation` with ``bound``, a
    :class:`~exact.engines.graph.forward.ValueEvaluation` with ``gradient=False``, else an
    :class:`~exact.engines.result.Evaluation`); a TypeError names both kinds otherwise."""
    if not isinstance(result, kind):
        raise TypeError(f"evaluate was asked for a {kind.__name__}; it gave a {type(result).__name__}")
    return result


def add_cluster_options(p: argparse.ArgumentParser) -> None:
    """--workers / --address, the cluster of ``--engine distributed``."""
    cluster = p.add_argument_group("distributed engine (--engine distributed; needs the [distributed] extra)")
    cluster.add_argument(
        "--workers", type=int, help="a local Ray cluster of N worker processes, started and stopped by the command"
    )
    cluster.add_argument("--address", metavar="HOST:PORT", help="an existing Ray cluster (ray start --head ...)")


def cluster_options(args: argparse.Namespace) -> ClusterOptions:
    """--workers / --address as keywords of :func:`engine_options` (empty for the other engines)."""
    given = [f"--{name}" for name in ("workers", "address") if getattr(args, name) is not None]
    if args.engine != "distributed":
        if given:
            raise UsageError(f"{' and '.join(given)} {'go' if len(given) > 1 else 'goes'} with --engine distributed")
        return {}
    if len(given) != 1:
        raise UsageError("--engine distributed needs one of --workers N (a local cluster) or --address HOST:PORT")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be a whole number >= 1; got {args.workers}")
    return {"workers": args.workers, "address": args.address}


@contextlib.contextmanager
def stopped_on_sigterm(active: bool) -> Iterator[None]:
    """While ``active``: SIGTERM raises KeyboardInterrupt, so that a local cluster is stopped on the way out."""
    if not active:
        yield
        return

    def interrupt(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
