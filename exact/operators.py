"""The observable operators of one evaluation, shared by the exact engines (tree and merged).

For a batch of forward vectors alpha (one row per node, unnormalised or normalised) and their memories x, one
decision step computes every positive-probability child (action a, observation o):

    child = psi(a | x) * (alpha * E(o | ., a)) @ T^a        (= psi(a|x) A_{o|a} alpha, Prop. 1)

except at the last decision under observe-last, where the state does not move. At the last decision only k + 1
numbers per child are needed (Prop. 4): its mass in each of the secret's k classes (F_sec and its complement for
the paper's bit; :mod:`exact.secret`) and in F; they are one matrix product per action with precomputed read
operators. The engines differ only in how they organise the nodes.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import InvalidArgument, InvalidModel
from .policy import FiniteStateController
from .product import ProductPOMDP
from .result import TimeConvention, product_convention
from .validation import real_number, shown

#: Products with at most this many states use dense transition matrices in the engines.
DENSE_STATES = 1024


def format_log_size(log_size: float) -> str:
    """A count given by its natural logarithm, for messages: ``1.43e+07``, or ``10^383.8`` past floats."""
    return f"{math.exp(log_size):.3g}" if log_size < 700 else f"10^{log_size / math.log(10):.1f}"


def categorical_entropy_nats(masses: np.ndarray) -> np.ndarray:
    """H = -sum_c p_c log p_c with p_c = masses[:, c] / sum_c masses[:, c], 0 log 0 = 0, in nats, one value per row.
    For two classes (z, 1 - z) this is the binary entropy -z log z - (1-z) log(1-z), with the same roundings."""
    total = masses.sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = masses / total[:, None]
        terms = np.where(p > 0, p * np.log(p), 0.0)
    return -terms.sum(axis=1)


def controller_action_indices(product: ProductPOMDP, controller: FiniteStateController, *,
                              allow_state: bool = False) -> np.ndarray:
    """The product's index of each of the controller's actions; raises naming an action the product lacks, and
    refuses a controller on the product's states, whose beliefs depend on theta (:mod:`exact.percall`), unless
    ``allow_state`` (the samplers, which draw its actions by state)."""
    if getattr(controller, "reads", "observations") == "state" and not allow_state:
        raise InvalidArgument("a controller on the product's states (StateController) makes the observer's beliefs "
                              "depend on theta: the compiled graph, the tree engine and this estimator do not "
                              "evaluate it; use engine='per-call' (or 'per-call-tree')")
    indices = []
    for name in controller.actions:
        if name not in product.actions:
            raise InvalidModel(
                f"the controller's action {name!r} is not an action of the product "
                f"(product actions: {', '.join(product.actions)})"
            )
        indices.append(product.actions.index(name))
    if controller.memory_update.shape[1] != product.n_observations:
        raise InvalidModel(
            f"the controller's memory update reads {controller.memory_update.shape[1]} observations; "
            f"the product has {product.n_observations}"
        )
    return np.array(indices, dtype=np.intp)


def check_engine_arguments(product, convention, horizon, alpha: float, entropy_unit: str,
                           gradient: str) -> tuple[TimeConvention, int]:
    """The argument checks every engine shares (:mod:`exact.validation`); returns the product's convention
    (``convention``, if stated, must agree: :func:`~exact.result.product_convention`) and the horizon as an int."""
    convention = product_convention(product, convention)
    horizon = convention.check_horizon(horizon)
    if gradient not in ("true", "biased"):
        raise InvalidArgument(f"gradient must be 'true' or 'biased'; got {shown(gradient)}")
    if gradient == "biased" and convention is not TimeConvention.TRANSITION_LAST:
        raise InvalidArgument("gradient='biased' is the authors' estimator, defined for the transition-last "
                              "convention (authors-code semantics) only")
    if entropy_unit not in ("bits", "nats"):
        raise InvalidArgument(f"entropy_unit must be 'bits' or 'nats'; got {shown(entropy_unit)}")
    real_number(alpha, "alpha")
    return convention, horizon


class StepOperators:
    """Operators, masks and action weights of one (product, controller, horizon) under the product's convention.

    ``pi[x, i]`` weighs action i in memory x: psi_theta(a_i | x) for the tree engine, which enumerates one theta;
    1 (or 0 where the action is unavailable) for the compiled graph, whose edges do not depend on theta."""

    def __init__(self, product, controller, pi: np.ndarray, horizon):
        self.convention = TimeConvention(product.convention)
        self.decisions = self.convention.decisions(int(horizon))
        self.act = controller_action_indices(product, controller)
        self.pi = pi
        self.update = controller.memory_update
        self.emission = product.emission  # (A, N, O)
        self.emission_rows = np.ascontiguousarray(product.emission.transpose(0, 2, 1))  # (A, O, N)
        # Dense operators are several times faster than CSR for small products; large ones stay sparse.
        self.dense = product.n_states <= DENSE_STATES
        self.transition = [m.toarray() if self.dense else m.T.tocsr() for m in product.transition]
        self.N = product.n_states
        self.O = product.n_observations
        # With the read masks m (after the last move under transition-last: T^a m), leaf_ops[a][:, j*O + o] =
        # E(o|v,a) m_j(v) for m_c = the secret's class c (c < k; F_sec and not F_sec for the bit), m_k = F.
        self.classes = product.secret_classes.k
        masks = np.concatenate([product.secret_classes.masks(), product.final[None, :]]).astype(float)  # (k+1, N)
        self.leaf_ops = {}
        for a in self.act:
            read = masks if self.convention is TimeConvention.OBSERVE_LAST else (product.transition[a] @ masks.T).T
            self.leaf_ops[a] = np.concatenate([product.emission[a] * m[:, None] for m in read], axis=1)

    def masses(self, alpha, memory):
        """masses[i, n, o] = psi(a_i | x_n) * sum_v E(o | v, a_i) alpha_n(v): the probability of each child."""
        probs = self.pi[memory]  # (n, A_pol)
        return np.stack([(alpha @ self.emission[a]) * probs[:, [i]] for i, a in enumerate(self.act)])

    def children(self, alpha, memory, t):
        """All positive-probability (action, observation) children of a batch of nodes at step t < last, grouped
        by action: returns (parent, action, obs, child vectors)."""
        probs = self.pi[memory]  # (n, A_pol)
        action, parent, obs = np.nonzero(self.masses(alpha, memory) > 0)  # sorted by action
        moves = self.convention.moves(t, self.decisions)
        bounds = np.searchsorted(action, np.arange(len(self.act) + 1))
        blocks = []
        for i, a in enumerate(self.act):
            lo, hi = bounds[i], bounds[i + 1]
            if lo == hi:
                continue
            p, o = parent[lo:hi], obs[lo:hi]
            block = alpha[p]  # a new array: scaled in place below
            block *= self.emission_rows[a, o]
            block *= probs[p, i][:, None]
            if moves:
                op = self.transition[a]
                block = block @ op if self.dense else (op @ block.T).T
            blocks.append(block)
        child = np.concatenate(blocks) if blocks else np.zeros((0, self.N))
        return parent, action, obs, child

    def leaf_edges(self, alpha, memory):
        """The last decision, for every positive-probability leaf edge (parent, action i, o): its mass in each
        secret class (``classes``, edges x k; class 0 is F_sec for the bit), in all of them (``total``), in F
        (``final``), and ``entropy`` = total * H(C | leaf) in nats; masses include psi(a_i | x). Returns a dict of
        arrays with one row per edge."""
        probs = self.pi[memory]
        n, k = len(alpha), self.classes
        parts: dict[str, list] = {key: [] for key in ("parent", "action", "obs", "classes", "total", "final")}
        for i, a in enumerate(self.act):
            split = (alpha @ self.leaf_ops[a]).reshape(n, k + 1, self.O) * probs[:, i, None, None]
            classes, final = split[:, :k], split[:, k]
            total = classes.sum(axis=1)
            p, o = np.nonzero(total > 0)
            for key, value in (("parent", p), ("action", np.full(len(p), i)), ("obs", o), ("classes", classes[p, :, o]),
                               ("total", total[p, o]), ("final", final[p, o])):
                parts[key].append(value)
        out = {key: np.concatenate(value) for key, value in parts.items()}
        out["entropy"] = out["total"] * categorical_entropy_nats(out["classes"])
        return out
