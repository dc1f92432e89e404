"""Sampled estimates with the samples drawn on a cluster's workers, byte-identical for any number of workers."""

from __future__ import annotations

from typing import Any, Protocol, cast

import numpy as np

from ...errors import InvalidArgument
from ...model.controllers import FiniteStateController
from ...model.product import ProductPOMDP
from ..sampled import SampleBatch, SampledEvaluation, Sampler, sample_streams
from .shard import FloatArray


class Workers(Protocol):
    """What :func:`estimate_distributed` needs of a cluster (:class:`~exact.engines.distributed.cluster.RayCluster`):
    its size, and a call of one method on each of its first workers."""

    default_workers: int

    def map(self, method: str, arguments: list[tuple[Any, ...]], shared: tuple[Any, ...] = ()) -> list[Any]: ...


def estimate_distributed(
    product: ProductPOMDP,
    controller: FiniteStateController,
    theta: FloatArray,
    horizon: int,
    cluster: Workers,
    *,
    workers: int | None = None,
    samples: int = 1000,
    rng: np.random.Generator | int | None = None,
    **options: Any,
) -> SampledEvaluation:
    """:func:`exact.engines.sampled.estimate` with the M samples drawn by ``workers`` tasks on ``cluster``: the
    chunks of :func:`~exact.engines.sampled.sample_streams` (each its own ``SeedSequence.spawn`` stream) are shared
    out in contiguous runs and put back in order, so the same seed gives byte-identical estimates for any number of
    workers (and the single-process estimate's). ``options`` as for ``estimate``."""
    sampler = Sampler(product, controller, horizon)
    W = cluster.default_workers if workers is None else workers
    if isinstance(W, bool) or not isinstance(W, (int, np.integer)) or W < 1:
        raise InvalidArgument(f"workers must be a whole number >= 1; got {workers!r}")

    def draw(point: FloatArray, count: int, seed: object) -> SampleBatch:
        streams = sample_streams(count, cast("np.random.Generator | int | None", seed))  # the rng estimate was given
        cuts = np.linspace(0, len(streams), min(int(W), len(streams)) + 1).round().astype(int)
        parts = cluster.map(
            "draw_chunks",
            [(streams[a:b],) for a, b in zip(cuts, cuts[1:], strict=False)],
            shared=(product, controller, sampler.horizon, point),
        )
        return sampler.batch(point, [chunk for part in parts for chunk in part])

    return sampler.estimate(theta, samples, rng, draw=draw, **options)


__all__ = ["estimate_distributed"]
