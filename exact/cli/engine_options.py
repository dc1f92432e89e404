"""The engine and its budgets, and the cluster of ``--engine distributed``, from the command line's options (the
engine options themselves are added by :func:`exact.cli.options.add_problem_options`)."""

from __future__ import annotations

import argparse
import contextlib
import signal
from collections.abc import Iterator
from types import FrameType

from ..engines.graph.budgets import DEFAULT_MAX_NODES
from ..engines.options import EngineOptions
from .options import UsageError


def engine_options(args: argparse.Namespace, **more: object) -> EngineOptions:
    """The engine and its budgets as :class:`~exact.engines.options.EngineOptions` (the engine as
    :class:`~exact.cli.problems.Settings` resolved it: ``--engine``, or the default for the problem's observer and
    controller), with the fields ``more``."""
    if args.force:
        return EngineOptions(engine=args.engine, max_sequences=None, max_nodes=None, max_memory=None, **more)  # type: ignore[arg-type]
    max_nodes = DEFAULT_MAX_NODES if args.max_nodes is None else args.max_nodes
    max_memory = "auto" if args.max_memory is None else args.max_memory
    return EngineOptions(
        engine=args.engine,
        max_sequences=args.max_sequences,
        max_nodes=max_nodes,
        max_memory=max_memory,
        **more,  # type: ignore[arg-type]
    )


def graph_budgets(args: argparse.Namespace) -> dict[str, int | str | None]:
    """The compiled graph's budgets (``max_nodes``, ``max_memory``), as keyword arguments of
    :func:`exact.engines.graph.compiled.compile_graph` and of what builds one."""
    options = engine_options(args)
    return {"max_nodes": options.max_nodes, "max_memory": options.max_memory}


def add_cluster_options(p: argparse.ArgumentParser) -> None:
    """--workers / --address, the cluster of ``--engine distributed``."""
    cluster = p.add_argument_group("distributed engine (--engine distributed; needs the [distributed] extra)")
    cluster.add_argument(
        "--workers", type=int, help="a local Ray cluster of N worker processes, started and stopped by the command"
    )
    cluster.add_argument("--address", metavar="HOST:PORT", help="an existing Ray cluster (ray start --head ...)")


def cluster_options(args) -> dict:
    """--workers / --address as keywords of :func:`exact.engines.dispatch.evaluate` (empty for the other engines)."""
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
