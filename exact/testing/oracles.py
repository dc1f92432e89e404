"""Oracles for the test suite: second algorithms, independent of the code they check.

- :func:`reachable_layer_sizes`: the number of induced-chain states per layer, from supports as Kronecker products.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..result import TimeConvention


def reachable_layer_sizes(product, controller, horizon, convention) -> list[int]:
    """Oracle: the number of chain states per layer (start first), from the supports of one decision as Kronecker
    products over (v, x) and vector-matrix products of supports, independent of model_export's search.
    Every controller action has positive probability (softmax)."""
    N, X, O = product.n_states, controller.n_memory, product.n_observations
    move = look = sp.csr_array((N * X, N * X), dtype=float)
    for name in controller.actions:
        a = product.actions.index(name)
        support = product.transition[a].toarray() > 0
        for o in range(O):
            emits = product.emission[a, :, o] > 0
            update = sp.csr_array((np.ones(X), (np.arange(X), controller.memory_update[:, o])), shape=(X, X))
            move = move + sp.kron(sp.csr_array((emits[:, None] & support).astype(float)), update)
            look = look + sp.kron(sp.diags_array(emits.astype(float)), update)
    layer = np.zeros(N * X)
    layer[np.flatnonzero(product.initial > 0) * X + controller.initial_memory] = 1.0
    sizes = [1]
    for t in range(TimeConvention(convention).decisions(horizon)):
        layer = ((move if t < horizon else look).T @ layer > 0).astype(float)
        sizes.append(int(layer.sum()))
    return sizes
