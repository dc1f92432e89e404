"""Symbolic mode for tiny models: H(Z_T | Y) and P(W_T = 1) as closed-form expressions in the softmax parameters
theta, their exact gradients, and the exact stationary points of one- and two-parameter problems.

Every sequence y has P_theta(y) = P(o | a)_y prod_t psi_theta(a_t | x_t) (Prop. 2, without the division of
docs/errata.md 1), and its posteriors z_y = P(Z_T = 1 | y), w_y = P(W_T = 1 | y) do not depend on theta (Prop. 4).
So, with psi_theta(a | x) = exp(theta[x, a]) / sum_b exp(theta[x, b]) (Section V) and h(z) = -z log z -
(1 - z) log(1 - z),

    H(theta) = sum_y P(o|a)_y h(z_y) prod_t psi(a_t|x_t),    P(theta) = sum_y P(o|a)_y w_y prod_t psi(a_t|x_t)

(Problem 2). The sequences, with their exact P(o | a), z_y and w_y, come from
:func:`exact.engines.rational.sequence_posteriors` under the uniform policy (P(o | a)_y = |A|^D P_uniform(y));
sequences that pass the same (memory, action) pairs the same number of times n[x, a] share the monomial
prod psi(a|x)^n[x, a], and are summed first, exactly, in Fractions.
The gradients (Lemma 1, Props. 3 and 5) are sympy derivatives of these expressions.

Stationary points (:func:`stationary_points`): with u_i = exp(p_i) for each parameter p_i, the objective is a
rational function of u (the softmax of theta entries that are integer combinations of the parameters), and
d f / d p_i = u_i d f / d u_i, so the interior stationary points are the positive solutions of
numerator(d f / d u_i) = 0, solved by sympy; p_i = log(u_i).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
import sympy

from .._validation import entropy_unit as check_entropy_unit
from ..errors import InvalidArgument
from ..model.controllers import FiniteStateController
from ..model.product import ProductPOMDP
from ..model.tabular import TabularController
from ..model.time import TimeConvention, product_convention
from .rational import SequencePosterior, sequence_posteriors
from .result import ResultFields

#: Default budget on the prefixes the per-sequence pass expands (symbolic mode is for tiny models).
DEFAULT_MAX_PREFIXES = 5_000


def _rational(q: Fraction) -> sympy.Rational:
    return sympy.Rational(q.numerator, q.denominator)


def parameter_symbols(controller: FiniteStateController, name: str = "theta") -> sympy.Matrix:
    """The matrix of real symbols ``theta_x_i`` (row x = memory state, column i = the controller's i-th action)."""
    X, A = controller.n_memory, len(controller.actions)
    return sympy.Matrix(X, A, lambda x, i: sympy.Symbol(f"{name}_{x}_{i}", real=True))


def softmax_probabilities(theta: sympy.Matrix) -> sympy.Matrix:
    """psi(a | x) = exp(theta[x, a]) / sum_b exp(theta[x, b]), entry by entry."""
    rows = []
    for x in range(theta.rows):
        weights = [sympy.exp(theta[x, i]) for i in range(theta.cols)]
        total = sympy.Add(*weights)
        rows.append([w / total for w in weights])
    return sympy.Matrix(rows)


@dataclass(frozen=True, kw_only=True)
class SymbolicEvaluation(ResultFields[sympy.Expr]):
    """H(Z_T | Y) in nats (``entropy_nats``), P(W_T = 1) (``success_probability``) and P(Z_T = 1)
    (``secret_probability``) as sympy expressions of ``parameters``, the free symbols of ``theta`` in row-major
    order (with the default theta, theta[x, a] row by row, so a gradient reshaped to ``theta.shape`` is the float
    engine's table); ``sequences`` = number of sequences of positive probability; ``alpha`` (a number or a sympy
    expression) and ``entropy_unit`` define ``objective``.

    The result protocol (:mod:`exact.engines.result`), with expressions for values: ``entropy_bits``, ``entropy_nats``,
    ``success_probability``, ``secret_probability``, ``objective``; :meth:`entropy_expression` and
    :meth:`objective_expression` take another unit or alpha."""

    entropy_nats: sympy.Expr
    theta: sympy.Matrix
    parameters: tuple[sympy.Symbol, ...]
    sequences: int

    def entropy_expression(self, unit: str = "bits") -> sympy.Expr:
        """H(Z_T | Y) in ``unit`` ('bits' divides the nats by log 2)."""
        return self.entropy_nats if check_entropy_unit(unit, "unit") == "nats" else self.entropy_nats / sympy.log(2)

    @property
    def entropy_bits(self) -> sympy.Expr:
        """H(Z_T | Y) in bits, H_nats / log 2."""
        return self.entropy_expression("bits")

    def objective_expression(self, alpha: object = None, unit: str | None = None) -> sympy.Expr:
        """H(Z_T | Y) - alpha P(W_T = 1) (Problem 2), by default with the result's ``alpha`` and ``entropy_unit``;
        ``alpha`` a number or a sympy expression."""
        alpha = self.alpha if alpha is None else alpha
        return self.entropy_expression(self.entropy_unit if unit is None else unit) - (
            sympy.sympify(alpha) * self.success_probability
        )

    @property
    def objective(self) -> sympy.Expr:
        """H(Z_T | Y) - alpha P(W_T = 1), H in ``entropy_unit``, with the result's ``alpha``."""
        return self.objective_expression()

    def gradient(self, expression: sympy.Expr) -> tuple[sympy.Expr, ...]:
        """(d expression / d p for p in ``parameters``)."""
        return tuple(sympy.diff(expression, p) for p in self.parameters)

    def numeric(self, expressions: sympy.Expr | Sequence[sympy.Expr]) -> Callable[..., np.ndarray]:
        """``expressions`` lambdified (mpmath) as a function of the parameter values (in ``parameters`` order),
        returning a float array of ``expressions``' shape (a scalar for one expression)."""
        single = isinstance(expressions, sympy.Expr)
        items = [expressions] if single else list(expressions)
        function = sympy.lambdify(self.parameters, items, modules="mpmath")

        def evaluate_at(*values: float) -> np.ndarray:
            out = np.array([float(v) for v in function(*values)])
            return out[0] if single else out

        return evaluate_at


def symbolic_evaluation(
    product: ProductPOMDP,
    controller: FiniteStateController,
    horizon: int,
    *,
    convention: TimeConvention | str | None = None,
    theta: sympy.Matrix | None = None,
    alpha: object = 1,
    entropy_unit: str = "bits",
    max_prefixes: int | None = DEFAULT_MAX_PREFIXES,
) -> SymbolicEvaluation:
    """H(Z_T | Y), P(W_T = 1) and P(Z_T = 1) as closed forms in symbolic softmax parameters theta.

    H(theta) = sum_y P(o|a)_y h(z_y) prod_t psi(a_t|x_t) and P(theta) = sum_y P(o|a)_y w_y prod_t psi(a_t|x_t)
    (Problem 2), psi(a | x) = exp(theta[x, a]) / sum_b exp(theta[x, b]) (Section V), the posteriors exact
    rationals that do not depend on theta (Prop. 4; module docstring).

    Parameters
    ----------
    product : ProductPOMDP
        The product, with its exact numbers (``product.exact``) and a one-bit secret.
    controller : FiniteStateController
        Its memory update, initial memory and actions; the output is the softmax on its memory.
    horizon : int
        T (a tiny model: every sequence is enumerated).
    convention : TimeConvention, str or None
        A check only: it must be the product's.
    theta : sympy.Matrix or None
        Sympy expressions of the controller's parameter shape, e.g. one symbol in a column for a one-parameter
        problem; default :func:`parameter_symbols` (one symbol per entry).
    alpha : number or sympy expression
        The weight of P in the result's ``objective``.
    entropy_unit : {'bits', 'nats'}
        The unit of H in the ``objective``.
    max_prefixes : int or None
        A bound on the prefixes the per-sequence pass expands.

    Returns
    -------
    SymbolicEvaluation
        The expressions, with ``parameters`` the free symbols of ``theta`` in row-major order.

    Raises
    ------
    InvalidArgument
        A ``theta`` of another shape, a bad unit, or a product without exact numbers or with a categorical secret.
    EnumerationTooLarge
        More prefixes than ``max_prefixes``.

    Examples
    --------
    One parameter t on the first action of every memory, on the paper's example at horizon 2:

    >>> import exact, sympy
    >>> problem = exact.load_example("uav-ground-robot")
    >>> c = problem.controller()
    >>> t = sympy.Symbol("t", real=True)
    >>> theta = sympy.Matrix(c.n_memory, 3, lambda x, a: t if a == 0 else 0)
    >>> ev = symbolic_evaluation(problem.product, c, 2, theta=theta)
    >>> ev.success_probability.subs(t, 0), ev.gradient(ev.success_probability)[0].subs(t, 0)
    (1/6, -41/900)
    """
    check_entropy_unit(entropy_unit)
    X, A = controller.n_memory, len(controller.actions)
    theta = parameter_symbols(controller) if theta is None else sympy.Matrix(theta)
    if theta.shape != (X, A):
        raise InvalidArgument(
            f"theta has shape {theta.shape}; this controller needs {(X, A)} = (memory states, actions)"
        )
    psi = softmax_probabilities(theta)
    convention = product_convention(product, convention)
    sequences = sequence_posteriors(product, TabularController.uniform(controller), horizon, max_nodes=max_prefixes)
    scale = Fraction(A) ** convention.decisions(horizon)  # P(o | a) = |A|^D P_uniform(y)
    entropy, success, secret, other = [], [], [], []
    for counts, (entropy_terms, w, z, not_z) in _grouped(sequences, scale).items():
        monomial = sympy.Mul(*[psi[x, i] ** n for (x, i), n in counts])
        logs = sympy.Add(*[_rational(c) * sympy.log(_rational(r)) for r, c in entropy_terms.items()])
        entropy.append(logs * monomial)
        success.append(_rational(w) * monomial)
        secret.append(_rational(z) * monomial)
        other.append(_rational(not_z) * monomial)
    parameters = tuple(dict.fromkeys(s for entry in theta for s in sorted(entry.free_symbols, key=str)))
    classes = (sympy.Add(*secret), sympy.Add(*other))
    return SymbolicEvaluation(
        entropy_nats=sympy.Add(*entropy),
        success_probability=sympy.Add(*success),
        secret_probability=classes[0],
        theta=theta,
        parameters=parameters,
        sequences=len(sequences),
        horizon=int(horizon),
        convention=convention,
        alpha=sympy.sympify(alpha),
        entropy_unit=entropy_unit,
        class_probabilities=classes,
        class_names=product.secret_classes.names,
    )


#: The coefficients of one monomial prod psi(a|x)^n[x, a]: {r: c_r} of H, and those of P, P(Z) and P(not Z).
_Coefficients = tuple[dict[Fraction, Fraction], Fraction, Fraction, Fraction]


def _grouped(sequences: list[SequencePosterior], scale: Fraction) -> dict[tuple, _Coefficients]:
    """The sequences' exact coefficients summed by the counts n[x, a] of their (memory, action) pairs (module
    docstring), with P(o | a)_y = ``scale`` P_uniform(y)."""
    groups: dict[tuple, list] = {}
    for seq in sequences:
        counts = tuple(sorted(Counter(zip(seq.memories, seq.actions, strict=True)).items()))
        group = groups.setdefault(counts, [{}, Fraction(0), Fraction(0), Fraction(0)])
        p_oa = seq.probability * scale
        z = seq.secret_posterior
        if 0 < z < 1:
            for r in (z, 1 - z):
                group[0][r] = group[0].get(r, Fraction(0)) - p_oa * r
        group[1] += p_oa * seq.success_posterior
        group[2] += p_oa * z
        group[3] += p_oa * (1 - z)
    return {counts: (g[0], g[1], g[2], g[3]) for counts, g in groups.items()}


def _positive(value: sympy.Expr) -> bool:
    """Whether a solution u is real and > 0 (decided numerically, to 50 digits, when it is a number)."""
    if value.free_symbols:
        return bool(value.is_positive)
    number = sympy.N(value, 50)
    return bool(number.is_real and number > 0)


def stationary_points(evaluation: SymbolicEvaluation, expression: sympy.Expr) -> list[dict]:
    """The interior stationary points of ``expression`` (an expression of ``evaluation.parameters``, e.g. its
    objective) solved exactly: ``[{p: value}, ...]`` with every value real (module docstring: u = exp(p) > 0).

    Raises :class:`~exact.errors.InvalidArgument` when there are more than two parameters (symbolic solving is for
    one- and two-parameter problems) or when the expression is not a function of exp(p) alone."""
    parameters = evaluation.parameters
    if not 1 <= len(parameters) <= 2:
        raise InvalidArgument(
            f"stationary_points solves one- and two-parameter problems; this one has "
            f"{len(parameters)} parameters ({', '.join(map(str, parameters))})"
        )
    u = [sympy.Symbol(f"u_{p}", positive=True) for p in parameters]
    in_u = expression.subs({sympy.exp(p): ui for p, ui in zip(parameters, u, strict=True)})
    left = set(parameters) & in_u.free_symbols
    if left:
        raise InvalidArgument(
            f"the expression is not a function of exp({sorted(map(str, left))[0]}) alone, so it cannot "
            f"be solved as a rational function of u = exp(parameter)"
        )
    equations = [sympy.numer(sympy.together(sympy.diff(in_u, ui))) for ui in u]
    solutions = sympy.solve(equations, u, dict=True)
    points = []
    for solution in solutions:
        values = [sympy.simplify(solution.get(ui, ui)) for ui in u]
        if all(_positive(v) for v in values):
            points.append({p: sympy.log(v) for p, v in zip(parameters, values, strict=True)})
    return points


__all__ = [
    "DEFAULT_MAX_PREFIXES",
    "SymbolicEvaluation",
    "parameter_symbols",
    "softmax_probabilities",
    "stationary_points",
    "symbolic_evaluation",
]
