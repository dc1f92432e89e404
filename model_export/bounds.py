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
  took 31 s at T = 5 and 199 s at T = 6 on the paper's example (0.03 s and 0.05 s in floats, same values to 1e-15).

So ``P_theta(W_T = 1) <= observation_based <= fully_observable`` for every theta.

:func:`belief_bounds` brackets the observation-based optimum itself (the belief DP of :mod:`exact.optimize.belief_dp` must lie
inside): Storm's belief unfolding is a lower bound (the value of a policy it found; the optimum when the exploration
completes) and its belief discretization (Freudenthal triangulation at a resolution) an upper bound.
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
    """Bounds of the module docstring at horizon ``horizon``; ``exact`` when ``fully_observable`` is a Fraction
    (``observation_based`` is always a float);
    ``belief_states`` = size of the explored belief MDP (None when not attempted); ``pomdp_states`` = states of the
    unrolled split POMDP."""

    horizon: int
    exact: bool
    fully_observable: Number
    observation_based: Number | None
    belief_complete: bool
    belief_states: int | None
    pomdp_states: int

    def to_dict(self) -> dict:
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
    """:func:`belief_bounds` at ``horizon``: ``lower`` (belief unfolding; ``lower_complete`` when its exploration
    completed, then it is the optimum) and ``upper`` (belief discretization at ``resolution``), floats; the sizes of
    the two belief MDPs Storm built."""

    horizon: int
    lower: float
    lower_complete: bool
    lower_beliefs: int
    upper: float
    resolution: int
    upper_beliefs: int

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def belief_bounds(
    product: ProductPOMDP,
    actions: tuple[str, ...],
    horizon: int,
    *,
    resolution: int = 2,
    max_exploration_time: int = BELIEF_EXPLORATION_SECONDS,
) -> BeliefBounds:
    """Storm's lower and upper bounds (module docstring) on max P(W_T = 1) over the observation-based policies
    choosing among ``actions``, on the split POMDP unrolled to ``horizon`` (floats; Storm's default environment)."""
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
    """The bounds of the module docstring over policies choosing among ``actions``; ``exact``: the fully
    observable bound in the product's exact numbers (``product.exact``), else in floats; ``belief=False`` skips the belief unfolding."""
    pomdp = split_pomdp(product, actions, horizon=horizon, exact=exact)
    model = build_model(pomdp_drn(pomdp), "drn", exact=pomdp.exact, pomdp=True)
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
