"""The engine and its budgets, and the cluster of ``--engine distributed``, from the command line's options (the
engine options themselves are added by :func:`exact.cli.options.add_problem_options`)."""

from __future__ import annotations

import argparse
import contextlib
import signal
from collections.abc import Iterator
from types import FrameType

from ..engines.graph.budgets import DEFAULT_MAX_NODES
from .options import UsageError


def engine_options(args) -> dict:
    """The engine and its budgets, as keyword arguments of :func:`exact.engines.dispatch.evaluate` (the engine as
    :class:`Settings` resolved it: ``--engine``, or the default for the problem's observer and controller)."""
    if args.force:
        return {"engine": args.engine, "max_sequences": None, "max_nodes": None, "max_memory": None}
    max_nodes = DEFAULT_MAX_NODES if args.max_nodes is None else args.max_nodes
    max_memory = "auto" if args.max_memory is None else args.max_memory
    return {
        "engine": args.engine,
        "max_sequences": args.max_sequences,
        "max_nodes": max_nodes,
        "max_memory": max_memory,
    }


def graph_budgets(args) -> dict:
    """The compiled graph's budgets (``max_nodes``, ``max_memory``), as keyword arguments of
    :func:`exact.engines.graph.compiled.compile_graph` and of what builds one."""
    return {k: v for k, v in engine_options(args).items() if k in ("max_nodes", "max_memory")}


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
