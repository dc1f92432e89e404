"""Upper bounds from Storm on P(W_T = 1) over the controllers of a product POMDP.

Both come from the split POMDP unrolled to T (:func:`model_export.pomdp.split_pomdp`), whose layer T is labelled
``read``, so that reaching ``"read" & "final"`` is the event v_T in F, i.e. W_T = 1 (both time conventions; the
observe-last convention's last decision does not move):

- ``fully_observable`` = ``Pmax=? [F<=T+1 ("read" & "final")]`` (the draw step of v_0 ~ mu_0, then T moves) on
  the fully observable MDP (Storm's ``force_fully_observable``): the best over all policies that see the state,
  hence an upper bound for every observation-based policy, every finite-state controller and every theta among them;
- ``observation_based`` = ``Pmax=? [F ("read" & "final")]`` by Storm's belief unfolding (it refuses step-bounded
  formulas; the step counter of the unrolled model makes the belief MDP finite): when the exploration completes,
  the best over all observation-based policies (with unbounded memory), a tighter upper bound for our controllers,
  which see the same observations (last K of them). An incomplete exploration gives only a lower bound of that
  optimum and is reported as ``None``. The unfolding always runs in floating point: in rational arithmetic it
  took 31 s at T = 5 and 199 s at T = 6 on the paper's example (0.03 s and 0.05 s in floats, same values to
  1e-15).

So ``P_theta(W_T = 1) <= observation_based <= fully_observable`` for every theta.

:func:`belief_bounds` brackets the observation-based optimum itself (the belief DP of
:mod:`exact.optimize.belief_dp` must lie inside): Storm's belief unfolding is a lower bound (the value of a policy
it found; the optimum when the exploration completes) and its belief discretization (Freudenthal triangulation at a
resolution) an upper bound.
"""

from __future__ import annotations

from dataclasses import dataclass

from exact.model.product import ProductPOMDP

from .chain import label_atom
from .drn import pomdp_drn
from .pomdp import split_pomdp
from .storm import build_model
from .tables import Number

#: Seconds Storm's belief unfolding may explore before it is reported as incomplete.
BELIEF_EXPLORATION_SECONDS = 60


@dataclass(frozen=True)
class StormBounds:
    """Storm's upper bounds on P(W_T = 1) over the controllers of a product: the result of :func:`storm_bounds`.

    P_theta(W_T = 1) <= ``observation_based`` <= ``fully_observable`` for every controller and theta (module
    docstring).

    Attributes
    ----------
    horizon : int
        T.
    exact : bool
        Whether ``fully_observable`` is a Fraction (``observation_based`` is always a float).
    fully_observable : float or Fraction
        ``Pmax=? [F<=T+1 ("read" & "final")]`` on the fully observable MDP: the best over policies that see the
        state.
    observation_based : float or None
        Storm's belief unfolding of ``Pmax=? [F ("read" & "final")]``: the best over observation-based policies;
        None when it was not run or did not complete.
    belief_complete : bool
        Whether the belief unfolding completed.
    belief_states : int or None
        The size of the explored belief MDP (None when not attempted).
    pomdp_states : int
        The states of the unrolled split POMDP.

    Examples
    --------
    >>> from exact.testing.models import drift_product
    >>> from model_export import storm_bounds
    >>> product = drift_product()
    >>> bounds = storm_bounds(product, product.actions, 2)
    >>> round(bounds.fully_observable, 6), round(bounds.observation_based, 6), bounds.pomdp_states
    (0.75, 0.5, 10)
    """

    horizon: int
    exact: bool
    fully_observable: Number
    observation_based: Number | None
    belief_complete: bool
    belief_states: int | None
    pomdp_states: int

    def to_dict(self) -> dict[str, object]:
        """The figures as a JSON-ready dict (the bounds as floats)."""
        return {
            "horizon": self.horizon,
            "exact": self.exact,
            "fully_observable": float(self.fully_observable),
            "observation_based": None if self.observation_based is None else float(self.observation_based),
            "belief_complete": self.belief_complete,
            "belief_states": self.belief_states,
            "pomdp_states": self.pomdp_states,
        }


@dataclass(frozen=True)
class BeliefBounds:
    """Storm's bracket of max P(W_T = 1) over observation-based policies: the result of :func:`belief_bounds`.

    ``lower`` <= max_pi P_pi(W_T = 1) <= ``upper``, pi over the policies that see the observations (any memory).

    Attributes
    ----------
    horizon : int
        T.
    lower : float
        Storm's belief unfolding: the value of a policy it found (the optimum when ``lower_complete``).
    lower_complete : bool
        Whether the unfolding explored the whole belief MDP.
    lower_beliefs : int
        The states of the unfolded belief MDP.
    upper : float
        Storm's belief discretization (Freudenthal triangulation at ``resolution``): an upper bound.
    resolution : int
        The resolution of the discretization.
    upper_beliefs : int
        The states of the discretized belief MDP.

    Examples
    --------
    >>> from exact.testing.models import drift_product
    >>> from model_export import belief_bounds
    >>> product = drift_product()
    >>> bounds = belief_bounds(product, product.actions, 2)
    >>> round(bounds.lower, 6), bounds.lower_complete, round(bounds.upper, 6)
    (0.5, True, 0.5)
    """

    horizon: int
    lower: float
    lower_complete: bool
    lower_beliefs: int
    upper: float
    resolution: int
    upper_beliefs: int

    def to_dict(self) -> dict[str, object]:
        """The figures as a JSON-ready dict."""
        return dict(self.__dict__)


def belief_bounds(
    product: ProductPOMDP,
    actions: tuple[str, ...],
    horizon: int,
    *,
    resolution: int = 2,
    max_exploration_time: int = BELIEF_EXPLORATION_SECONDS,
) -> BeliefBounds:
    """Storm's lower and upper bounds on max P(W_T = 1) over the observation-based policies among ``actions``.

    On the split POMDP unrolled to T (:func:`~model_export.split_pomdp`), for ``Pmax=? [F ("read" & "final")]``:

        belief unfolding  <=  max_pi P_pi(W_T = 1)  <=  belief discretization at ``resolution``

    in floats, with Storm's default environment. The exact belief DP
    (:func:`exact.optimize.belief_dp.optimal_policy`, objective ``"success"``) must lie inside.

    Parameters
    ----------
    product : ProductPOMDP
        The product POMDP.
    actions : tuple of str
        The actions the policies choose among.
    horizon : int
        T >= 1.
    resolution : int, default 2
        The resolution of Storm's Freudenthal triangulation.
    max_exploration_time : int, default BELIEF_EXPLORATION_SECONDS
        Seconds the belief unfolding may explore.

    Returns
    -------
    BeliefBounds
        The two bounds, whether the unfolding completed, and the sizes of both belief MDPs.

    Raises
    ------
    exact.errors.InvalidModel
        An action the product lacks.
    exact.errors.InvalidArgument
        A horizon that is not a whole number >= 1.
    StormFailure
        Storm refused the model or did not finish.

    Examples
    --------
    The drift model of the test kit at T = 2: ``swap`` reaches B w.p. 1/2 and its observations carry nothing, so
    no observation-based policy beats 1/2:

    >>> from exact.testing.models import drift_product
    >>> from model_export import belief_bounds
    >>> product = drift_product()
    >>> bounds = belief_bounds(product, product.actions, 2)
    >>> round(bounds.lower, 6), round(bounds.upper, 6), bounds.lower_beliefs
    (0.5, 0.5, 10)
    """
    pomdp = split_pomdp(product, actions, horizon=horizon)
    model = build_model(pomdp_drn(pomdp), "drn", exact=False, pomdp=True)
    formula = f'Pmax=? [F ("read" & {label_atom("final", pomdp.labels["final"])})]'
    lower, complete, lower_beliefs = model.belief_unfolding(formula, max_exploration_time=max_exploration_time)
    upper, _, upper_beliefs = model.belief_discretization(formula, resolution=resolution)
    return BeliefBounds(
        horizon=int(horizon),
        lower=float(lower),
        lower_complete=complete,
        lower_beliefs=lower_beliefs,
        upper=float(upper),
        resolution=int(resolution),
        upper_beliefs=upper_beliefs,
    )


def storm_bounds(
    product: ProductPOMDP,
    actions: tuple[str, ...],
    horizon: int,
    *,
    exact: bool = False,
    belief: bool = True,
    max_exploration_time: int = BELIEF_EXPLORATION_SECONDS,
) -> StormBounds:
    """Storm's upper bounds on P(W_T = 1) over the controllers choosing among ``actions`` (module docstring).

        P_theta(W_T = 1) <= Pmax over observation-based policies <= Pmax over policies that see the state

    The right one is ``Pmax=? [F<=T+1 ("read" & "final")]`` on the fully observable MDP of the split POMDP
    unrolled to T, the middle one Storm's belief unfolding of ``Pmax=? [F ("read" & "final")]`` (always in
    floats).

    Parameters
    ----------
    product : ProductPOMDP
        The product POMDP.
    actions : tuple of str
        The actions the controllers choose among.
    horizon : int
        T >= 1.
    exact : bool, default False
        The fully observable bound in the product's exact numbers (``product.exact``), a Fraction.
    belief : bool, default True
        Run the belief unfolding.
    max_exploration_time : int, default BELIEF_EXPLORATION_SECONDS
        Seconds the belief unfolding may explore before it is reported as incomplete.

    Returns
    -------
    StormBounds
        The bounds and the sizes of the models Storm built.

    Raises
    ------
    exact.errors.InvalidModel
        An action the product lacks.
    exact.errors.InvalidArgument
        A horizon that is not a whole number >= 1; ``exact`` for a product without exact numbers.
    StormFailure
        Storm refused the model or did not finish.

    Examples
    --------
    The drift model of the test kit at T = 2: seeing the state, swap until B is reached, 1/2 + 1/4:

    >>> import exact
    >>> from exact.testing.models import drift_product
    >>> from model_export import storm_bounds
    >>> product = exact.decimal_product(drift_product())
    >>> bounds = storm_bounds(product, product.actions, 2, exact=True)
    >>> bounds.fully_observable, round(bounds.observation_based, 6), bounds.belief_complete
    (Fraction(3, 4), 0.5, True)
    """
    pomdp = split_pomdp(product, actions, horizon=horizon, exact=exact)
    model = build_model(pomdp_drn(pomdp), "drn", exact=pomdp.exact, pomdp=True)
    observation_based: Number | None
    target = f'("read" & {label_atom("final", pomdp.labels["final"])})'
    fully_observable = model.check(f"Pmax=? [F<={pomdp.steps} {target}]", force_fully_observable=True)
    observation_based, complete, beliefs = None, False, None
    if belief:
        if pomdp.exact:
            model = build_model(
                pomdp_drn(split_pomdp(product, actions, horizon=horizon)), "drn", exact=False, pomdp=True
            )
        value, complete, beliefs = model.belief_unfolding(
            f"Pmax=? [F {target}]", max_exploration_time=max_exploration_time
        )
        observation_based = value if complete else None
    return StormBounds(
        horizon=int(horizon),
        exact=pomdp.exact,
        fully_observable=fully_observable,
        observation_based=observation_based,
        belief_complete=complete,
        belief_states=beliefs,
        pomdp_states=pomdp.n_states,
    )
