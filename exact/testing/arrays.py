"""Problems from numpy arrays, and back: for models that live in numpy, as most sampled estimators' do.

- :func:`from_arrays`: transition, emission and initial arrays (any axis order), a secret, a task and a policy
  (a softmax theta on a memory update, the last-K controller, or a fixed table) as an :class:`ArrayProblem`,
  whose :meth:`~ArrayProblem.evaluate` gives the exact values;
- :func:`product_arrays`: a product's numbers as dense arrays (:class:`ProductArrays`), the inverse direction, to
  run an estimator written on arrays on a drawn :class:`~exact.model.problem.Problem`;
- :func:`describe`: a product's arrays as a short text (for ``hypothesis.note`` in a failing property test).

The package's index order, which the arrays are transposed to: ``transition[a, s, s2]`` = P(s2 | s, a),
``emission[a, s, o]`` = E(o | s, a), the observation emitted by the state ``s`` that is *left* at this step under
the action ``a`` of the same step (the paper's A_{o|a} = T^a diag(O^a_o)); ``initial[s]`` = mu_0(s).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..engines.dispatch import evaluate
from ..engines.result import Evaluation
from ..errors import InvalidArgument
from ..logic.dfa import DFA
from ..model.controllers import FiniteStateController, SoftmaxController, last_observations_controller
from ..model.pomdp import LabeledPOMDP
from ..model.problem import Problem
from ..model.product import ProductPOMDP, build_product
from ..model.secret import BINARY_CLASSES, SecretPartition
from ..model.tabular import TabularController
from ..model.time import TimeConvention

SECRET_TIMES = ("final", "initial")
_FINAL = "final"  # the proposition that marks the states of the task's final set


class ArrayProblem(NamedTuple):
    """What :func:`from_arrays` returns: a problem, its controller and the controller's parameters.

    Unpack it (``problem, controller, theta = from_arrays(...)``) or call :meth:`evaluate`.

    Attributes
    ----------
    problem : Problem
        The model, the task DFA, their product with the secret, and the default horizon.
    controller : FiniteStateController
        A softmax controller on the memory, or a fixed table (a :class:`~exact.model.tabular.TabularController`).
    theta : numpy.ndarray
        The controller's parameters (empty for a fixed table).

    Examples
    --------
    A fair coin read once by a sensor that is right three times in four, the coin being the secret:

    >>> import numpy as np
    >>> coin = from_arrays(np.eye(2)[None], [[[0.75, 0.25], [0.25, 0.75]]], [0.5, 0.5], horizon=0, secret=[True, False])
    >>> problem, controller, theta = coin
    >>> problem.product.states, theta.shape
    (('s0|out', 's1|out'), (1, 1))
    >>> print(f"{coin.evaluate().entropy_bits:.6f}")  # h(1/4) bits
    0.811278
    """

    problem: Problem
    controller: FiniteStateController
    theta: NDArray[np.float64]

    def evaluate(self, horizon: int | None = None, **options: Any) -> Evaluation:
        """The exact H(C | Y), P(W_T = 1), P(C = c) and gradients of the controller at theta.

        :func:`exact.evaluate` on the problem's product at ``horizon`` (default: the problem's), with its
        ``options`` (``engine``, ``entropy_unit``, budgets, ...).

        Parameters
        ----------
        horizon : int, optional
            T; default ``problem.horizon``.
        **options
            Keywords of :func:`exact.evaluate`.

        Returns
        -------
        Evaluation
            The exact values (floats, to rounding).

        Raises
        ------
        InvalidArgument
            If the options ask for a value-only or bounded result (``gradient=False``, a ``bound``).
        """
        T = self.problem.horizon if horizon is None else horizon
        return gradient_evaluation(self.problem.product, self.controller, self.theta, T, **options)


def gradient_evaluation(
    product: ProductPOMDP,
    controller: FiniteStateController,
    theta: NDArray[np.float64],
    horizon: int,
    **options: Any,
) -> Evaluation:
    """:func:`exact.evaluate` with its ``options``, where the values and gradients (an :class:`Evaluation`) are
    wanted: a value-only or bounded result (``gradient=False``, an engine with a ``bound``) raises
    :class:`~exact.errors.InvalidArgument`."""
    result = evaluate(product, controller, theta, horizon, **options)
    if not isinstance(result, Evaluation):
        raise InvalidArgument(
            f"this evaluation gives values and gradients; the options {sorted(options)} asked for a "
            f"{type(result).__name__} (call exact.evaluate for it)"
        )
    return result


class ProductArrays(NamedTuple):
    """A product's numbers as dense arrays in the package's index order (module docstring).

    Attributes
    ----------
    transition : numpy.ndarray
        (A, N, N): transition[a, v, v2] = P(v2 | v, a).
    emission : numpy.ndarray
        (A, N, O): emission[a, v, o] = E(o | v, a).
    initial : numpy.ndarray
        (N,): mu_0.
    final : numpy.ndarray
        (N,) bool: the task's F.
    class_of : numpy.ndarray
        (N,) int: the secret class of each product state.
    class_names : tuple of str
        (k,): the names of the classes.

    Examples
    --------
    >>> from exact import load_example
    >>> arrays = product_arrays(load_example("type-inference").product)
    >>> arrays.emission.shape, arrays.initial.round(6).tolist(), arrays.class_of.tolist()
    ((2, 3, 4), [0.5, 0.333333, 0.166667], [0, 1, 2])
    """

    transition: NDArray[np.float64]
    emission: NDArray[np.float64]
    initial: NDArray[np.float64]
    final: NDArray[np.bool_]
    class_of: NDArray[np.intp]
    class_names: tuple[str, ...]


def from_arrays(
    transition: ArrayLike,
    emission: ArrayLike,
    initial: ArrayLike,
    *,
    horizon: int,
    emission_axes: str = "a,s,o",
    transition_axes: str = "a,s,s'",
    secret: ArrayLike | None = None,
    secret_at: str = "final",
    final: ArrayLike | None = None,
    policy: ArrayLike | None = None,
    theta: ArrayLike | None = None,
    memory_update: ArrayLike | None = None,
    initial_memory: int = 0,
    memory: int = 0,
    convention: TimeConvention | str = TimeConvention.OBSERVE_LAST,
    states: Sequence[str] | None = None,
    actions: Sequence[str] | None = None,
    observations: Sequence[str] | None = None,
    class_names: Sequence[str] | None = None,
    name: str = "arrays",
) -> ArrayProblem:
    """A :class:`~exact.model.problem.Problem` and its controller from numpy arrays.

    The model is the labeled POMDP of the arrays (transposed to ``transition[a, s, s2]``, ``emission[a, s, o]``)
    and the task DFA reads one proposition, true in the ``final`` states, so W_T = 1[s_T in final]. The secret C
    is the class of s_T (``secret_at="final"``) or of s_0 (``"initial"``, an initial-state secret: the product
    then keeps the class in its state, :func:`~exact.model.product.build_product` with ``initial_classes``). The
    controller is a softmax on a memory update (``theta``; theta = 0 when no ``policy`` is given), or a fixed
    table ``policy[x, a]`` = psi(a | x) on that memory.

    Parameters
    ----------
    transition : array_like
        P(s2 | s, a), its axes named by ``transition_axes``.
    emission : array_like
        E(o | s, a), its axes named by ``emission_axes``.
    initial : array_like
        mu_0, shape (S,).
    horizon : int
        T, the default horizon of :meth:`ArrayProblem.evaluate`.
    emission_axes : str
        The order of the emission's axes, a permutation of ``a``, ``s``, ``o`` joined by commas: ``"a,s,o"``
        (the package's), ``"a,o,s"``, ``"s,a,o"``, ...
    transition_axes : str
        The order of the transition's axes, a permutation of ``a``, ``s``, ``s'``: ``"a,s,s'"`` or ``"s,a,s'"``, ...
    secret : array_like, optional
        Per model state: booleans (the bit, class 0 = True) or class indices 0..k-1 (a categorical secret).
        Default: no state is secret (H = 0).
    secret_at : {"final", "initial"}
        Whether C is the class of the last state s_T or of the initial state s_0.
    final : array_like of bool, optional
        The task's final states (W_T = 1[s_T in final]); default none (P(W_T = 1) = 0).
    policy : array_like, optional
        A fixed policy psi[x, a] on the memory (rows summing to 1); excludes ``theta``.
    theta : array_like, optional
        Softmax parameters of shape (memory states, actions); default 0 (uniform).
    memory_update : array_like of int, optional
        T(x, o) of shape (X, O), memory indices; with ``initial_memory`` x_0. Default: the last-``memory``
        observations controller (:func:`~exact.model.controllers.last_observations_controller`, whose memory order it
        documents).
    initial_memory : int
        x_0, with ``memory_update``.
    memory : int
        K of the last-K controller, without ``memory_update``.
    convention : TimeConvention or str
        ``"observe-last"`` (the paper's, T + 1 observations) or ``"transition-last"``.
    states, actions, observations : sequence of str, optional
        Names; default ``s0..``, ``a0..``, ``o0..``.
    class_names : sequence of str, optional
        Names of the secret's classes; default ``("Z=1", "Z=0")`` for the bit, ``c0..`` otherwise.
    name : str
        The problem's name.

    Returns
    -------
    ArrayProblem
        ``(problem, controller, theta)``; ``.evaluate()`` gives the exact values.

    Raises
    ------
    InvalidArgument
        If an axes string is not a permutation, ``secret_at`` is unknown, both ``policy`` and ``theta`` are given,
        or a shape disagrees.
    InvalidModel
        If a row is not a distribution (named by state and action), or the memory update is not one.

    Examples
    --------
    >>> import numpy as np
    >>> coin = from_arrays(np.eye(2)[None], [[[0.75, 0.25], [0.25, 0.75]]], [0.5, 0.5], horizon=0, secret=[True, False])
    >>> round(coin.evaluate(entropy_unit="bits").entropy_bits, 6)  # h(1/4): one look at a fair coin
    0.811278
    """
    transition = _ordered(transition, transition_axes, ("a", "s", "s'"), "transition")
    emission = _ordered(emission, emission_axes, ("a", "s", "o"), "emission")
    if transition.shape[0] != emission.shape[0] or transition.shape[1] != emission.shape[1]:
        raise InvalidArgument(
            f"transition (a, s, s') has shape {transition.shape} and emission (a, s, o) "
            f"{emission.shape}: they disagree on the actions or the states"
        )
    n_actions, n_states, _ = transition.shape
    states = _names(states, "s", n_states)
    actions = _names(actions, "a", n_actions)
    if secret_at not in SECRET_TIMES:
        raise InvalidArgument(f"secret_at must be one of {', '.join(SECRET_TIMES)}; got {secret_at!r}")
    final_mask = _mask(final, n_states, "final")
    model = LabeledPOMDP(
        states=states,
        actions=actions,
        observations=_names(observations, "o", emission.shape[2]),
        transition=tuple(transition),  # one (S, S) matrix per action
        emission=emission,
        initial=cast("NDArray[np.float64]", initial),  # any array_like: LabeledPOMDP converts and checks it
        propositions=(_FINAL,),
        labels=tuple(frozenset({_FINAL}) if f else frozenset() for f in final_mask),
    )
    dfa = DFA(
        states=("in", "out"),
        initial="out",
        final=frozenset({"in"}),
        secret=frozenset(),
        propositions=(_FINAL,),
        transitions={q: [(_FINAL, "in"), (f"!{_FINAL}", "out")] for q in ("in", "out")},
    )
    product = _secret_product(model, dfa, secret, secret_at, class_names, convention)
    problem = Problem(
        name=name, product=product, controller_actions=actions, horizon=horizon, memory=memory, model=model, dfa=dfa
    )
    controller, theta = _controller(problem, policy, theta, memory_update, initial_memory, memory)
    return ArrayProblem(problem, controller, theta)


def _names(given: Sequence[str] | None, prefix: str, n: int) -> tuple[str, ...]:
    """``given`` as a tuple, or ``<prefix>0..<prefix>{n-1}``."""
    return tuple(given) if given is not None else tuple(f"{prefix}{i}" for i in range(n))


def _secret_product(
    model: LabeledPOMDP,
    dfa: DFA,
    secret: ArrayLike | None,
    secret_at: str,
    class_names: Sequence[str] | None,
    convention: TimeConvention | str,
) -> ProductPOMDP:
    """The product of ``model`` and ``dfa`` whose secret is the class of s_T (``secret_at="final"``) or of s_0."""
    class_of, names = _classes(secret, len(model.states), class_names)
    if secret_at == "initial":
        classes = {
            n: [s for s, c_s in zip(model.states, class_of, strict=True) if c_s == c] for c, n in enumerate(names)
        }
        return build_product(model, dfa, convention=convention, initial_classes=classes)
    product = build_product(model, dfa, convention=convention)
    pairs = cast("tuple[tuple[int, int], ...]", product.origin)  # build_product gives every state its (s, q)
    by_state = np.array([class_of[s] for s, _ in pairs], dtype=np.intp)
    return product.with_secret(SecretPartition(names, by_state))


def product_arrays(product: ProductPOMDP) -> ProductArrays:
    """A product's numbers as dense arrays in the package's index order (:class:`ProductArrays`).

    Parameters
    ----------
    product : ProductPOMDP
        E.g. ``problem.product`` of a drawn :func:`~exact.testing.strategies.problems`.

    Returns
    -------
    ProductArrays
        Copies (writable), dense.

    Examples
    --------
    >>> from exact import load_example
    >>> arrays = product_arrays(load_example("type-inference").product)
    >>> arrays.transition.shape, arrays.class_names
    ((2, 3, 3), ('A', 'B', 'C'))
    """
    partition = product.secret_classes
    return ProductArrays(
        transition=np.stack([m.toarray() for m in product.transition]),
        emission=np.array(product.emission),
        initial=np.array(product.initial),
        final=np.array(product.final),
        class_of=np.array(partition.class_of),
        class_names=tuple(partition.names),
    )


def describe(product: ProductPOMDP, *, digits: int = 3) -> str:
    """A product's arrays as a short text: sizes, convention, mu_0, the secret classes, F, and every row of the
    transition and emission, rounded to ``digits``.

    Parameters
    ----------
    product : ProductPOMDP
        The product.
    digits : int
        Decimals shown.

    Returns
    -------
    str
        Several lines.

    Examples
    --------
    >>> from exact import load_example
    >>> print(describe(load_example("type-inference").product).splitlines()[0])
    3 states, 2 actions, 4 observations, observe-last; secret classes ('A', 'B', 'C')
    """
    arrays = product_arrays(product)

    def text(array: NDArray[np.float64]) -> str:
        return np.array2string(np.asarray(np.round(array, digits)), separator=", ")

    lines = [
        f"{product.n_states} states, {product.n_actions} actions, {product.n_observations} observations, "
        f"{product.convention.value}; secret classes {arrays.class_names}",
        f"initial {text(arrays.initial)}",
        f"class of each state {arrays.class_of.tolist()}",
        f"final {arrays.final.astype(int).tolist()}",
    ]
    for a, action in enumerate(product.actions):
        lines.append(f"transition[{action}] {text(arrays.transition[a])}".replace("\n", ""))
        lines.append(f"emission[{action}] {text(arrays.emission[a])}".replace("\n", ""))
    return "\n".join(lines)


def _ordered(array: ArrayLike, axes: str, wanted: tuple[str, ...], what: str) -> NDArray[np.float64]:
    """``array`` (3-D) with its axes, named by the comma-separated ``axes``, put in the order ``wanted``."""
    names = tuple(part.strip() for part in str(axes).split(","))
    if sorted(names) != sorted(wanted):
        raise InvalidArgument(
            f"{what}_axes must name the axes {', '.join(wanted)} once each, joined by commas "
            f"(e.g. {','.join(wanted)!r}); got {axes!r}"
        )
    try:
        values = np.asarray(array, dtype=float)
    except (TypeError, ValueError):
        raise InvalidArgument(f"{what} must be an array of numbers") from None
    if values.ndim != 3:
        raise InvalidArgument(f"{what} must be 3-D ({axes}); got shape {values.shape}")
    return np.transpose(values, [names.index(axis) for axis in wanted])


def _mask(value: ArrayLike | None, n: int, what: str) -> NDArray[np.bool_]:
    """``value`` as ``n`` booleans, one per state (none when None)."""
    if value is None:
        return np.zeros(n, dtype=bool)
    mask = np.asarray(value)
    if mask.shape != (n,) or mask.dtype != bool:
        raise InvalidArgument(f"{what} must be {n} booleans, one per state; got {mask.dtype} of shape {mask.shape}")
    return mask


def _classes(secret: ArrayLike | None, n: int, names: Sequence[str] | None) -> tuple[NDArray[np.intp], tuple[str, ...]]:
    """The class of each model state and the class names, from a boolean mask or class indices."""
    if secret is None:
        secret = np.zeros(n, dtype=bool)
    values = np.asarray(secret)
    if values.shape != (n,):
        raise InvalidArgument(f"secret must have one entry per state ({n}); got shape {values.shape}")
    if values.dtype == bool:
        class_of, k = np.where(values, 0, 1), 2
        default: tuple[str, ...] = BINARY_CLASSES
    elif np.issubdtype(values.dtype, np.integer) and (values >= 0).all():
        class_of, k = values.astype(np.intp), max(int(values.max()) + 1, 2)
        default = tuple(f"c{c}" for c in range(k))
    else:
        raise InvalidArgument(f"secret must be booleans or class indices 0..k-1, one per state; got {secret!r}")
    names = default if names is None else tuple(names)
    if len(names) != k:
        raise InvalidArgument(f"class_names has {len(names)} names; the secret has {k} classes")
    return class_of, names


def _controller(
    problem: Problem,
    policy: ArrayLike | None,
    theta: ArrayLike | None,
    memory_update: ArrayLike | None,
    initial_memory: int,
    memory: int,
) -> tuple[FiniteStateController, NDArray[np.float64]]:
    """The controller and its theta (module docstring of :func:`from_arrays`)."""
    product = problem.product
    if memory_update is not None:
        update = np.asarray(memory_update)
        names = tuple(f"m{x}" for x in range(update.shape[0])) if update.ndim == 2 else ()
        controller = SoftmaxController(
            memory_names=names,
            actions=problem.controller_actions,
            observations=product.observations,
            memory_update=update,
            initial_memory=initial_memory,
        )
    else:
        controller = last_observations_controller(product.observations, problem.controller_actions, memory)
    if policy is not None:
        if theta is not None:
            raise InvalidArgument("give policy (a fixed table) or theta (softmax parameters), not both")
        table = np.asarray(policy, dtype=float)
        if table.shape != controller.parameter_shape:
            raise InvalidArgument(
                f"policy has shape {table.shape}; the memory has shape (memory states, actions) "
                f"= {controller.parameter_shape}"
            )
        tabular = TabularController(controller, table.tolist())
        return tabular, tabular.zero_parameters()
    theta = controller.zero_parameters() if theta is None else controller.check_parameters(theta)
    return controller, theta


__all__ = ["ArrayProblem", "ProductArrays", "SECRET_TIMES", "describe", "from_arrays", "product_arrays"]
