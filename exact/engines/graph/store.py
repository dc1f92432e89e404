"""The saved sequence graph: one uncompressed ``.npz`` file of its layers' arrays, its sequence counts and a
JSON header with the format and the graph's :func:`fingerprint` (what it was compiled for, as hashes: a graph is
read back only for the problem it was compiled for).

Layer t's arrays are stored under ``layer{t}/<name>`` (:meth:`~exact.engines.graph.layers.GraphLayer.arrays`: sparse
matrices as their CSR parts), the sequences through each node of the last decision under ``node_sequences``
(decimal strings when they are exact Python integers) and the header under ``meta``.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import InvalidArgument
from ...model.controllers import FiniteStateController
from ...model.product import ProductPOMDP
from ...model.time import TimeConvention
from .layers import Array, GraphLayer
from .merge import MERGE_TOLERANCE

#: Version of the saved-graph format.
GRAPH_FORMAT = "exact-perception-graph/2"
#: Saved graphs of these formats are read too (:meth:`GraphLayer.from_arrays` converts their last decision).
READ_FORMATS = ("exact-perception-graph/1", GRAPH_FORMAT)


def _hash(*parts: Any) -> str:
    digest = hashlib.sha256()
    for part in parts:
        if isinstance(part, np.ndarray):
            digest.update(str((part.dtype.str, part.shape)).encode())
            digest.update(np.ascontiguousarray(part).tobytes())
        else:
            digest.update(json.dumps(part, default=str).encode())
        digest.update(b"|")
    return digest.hexdigest()


def fingerprint(product: ProductPOMDP, controller: FiniteStateController, horizon: int) -> dict[str, str | int]:
    """What a graph depends on, as hashes: the product's tables and names, the controller's memory structure
    (actions, memory update, initial memory, action mask), the horizon and the convention."""
    tables = [part for m in product.transition for part in (m.data, m.indices, m.indptr)]
    mask = getattr(controller, "action_mask", None)
    return {
        "product": _hash(
            list(product.states),
            list(product.actions),
            list(product.observations),
            *tables,
            product.emission,
            product.initial,
            product.final,
            product.secret,
            *(() if product.partition is None else (list(product.partition.names), product.partition.class_of)),
        ),
        "controller memory": _hash(
            list(controller.actions),
            np.asarray(controller.memory_update, dtype=np.int64),
            int(controller.initial_memory),
            None if mask is None else np.asarray(mask, dtype=bool),
        ),
        "horizon": int(horizon),
        "convention": TimeConvention(product.convention).value,
        "merge tolerance": repr(MERGE_TOLERANCE),
    }


def write_graph(path: str | Path, layers: list[GraphLayer], node_sequences: Array, fingerprint: dict[str, Any]) -> Path:
    """Write ``layers``, ``node_sequences`` and ``fingerprint`` to the file ``path`` (module docstring)."""
    path = Path(path)
    counts = node_sequences  # exact Python ints (object) are written as decimal strings
    arrays: dict[str, Any] = {"node_sequences": counts.astype(str) if counts.dtype == object else counts}
    for t, layer in enumerate(layers):
        arrays.update({f"layer{t}/{name}": a for name, a in layer.arrays().items()})
    meta = {"format": GRAPH_FORMAT, "fingerprint": fingerprint, "decisions": len(layers)}
    with path.open("wb") as handle:
        np.savez(handle, **{"meta": np.array(json.dumps(meta, sort_keys=True)), **arrays})
    return path


def read_graph(path: str | Path) -> tuple[dict[str, Any], list[GraphLayer], Array]:
    """The saved fingerprint, layers and sequence counts of the file ``path``; refused
    (:class:`~exact.errors.InvalidArgument`) when it is not a saved graph of a format this version reads."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {name: data[name] for name in data.files if name != "meta"}
    except (OSError, ValueError, KeyError) as err:
        raise InvalidArgument(f"{path}: not a saved sequence graph ({err})") from None
    if meta.get("format") not in READ_FORMATS:
        raise InvalidArgument(f"{path}: format {meta.get('format')!r}, expected {GRAPH_FORMAT!r}")
    layers = []
    for t in range(int(meta["decisions"])):
        prefix = f"layer{t}/"
        layers.append(GraphLayer.from_arrays({k[len(prefix) :]: v for k, v in arrays.items() if k.startswith(prefix)}))
    counts = arrays["node_sequences"]
    if counts.dtype.kind == "U":
        counts = np.array([int(c) for c in counts.tolist()], dtype=object)
    return meta["fingerprint"], layers, counts


__all__ = ["GRAPH_FORMAT", "READ_FORMATS", "fingerprint", "read_graph", "write_graph"]
