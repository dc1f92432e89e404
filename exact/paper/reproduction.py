"""The paper's experiment (Section V), re-run exactly: which of its numbers the method explains, and how.

For each goal setting (``overlapping``, ``disjoint``) three descents from theta = 0 with the paper's settings
(T = 5, K = 2, alpha = 1, entropy in bits, fixed step 0.5, 1000 iterations):

- ``authors-code`` semantics, descending the exact expectation of the authors' *biased* gradient estimator (DIFF 8);
- ``authors-code`` semantics, descending the *true* exact gradient;
- ``paper`` semantics, descending the true exact gradient.

Every run's final policy is then evaluated exactly under the paper's prior (1/2 adversary) and under the two
single-type priors mu_0^0 (nominal only) and mu_0^1 (adversary only). P(W_T = 1) is linear in the prior, so
P(mu_0) = (P(mu_0^0) + P(mu_0^1)) / 2 must hold; the paper's 0.667 and 0.852 would need P(mu_0) = 0.7595, not its
0.468 (AMBIG 4). DIFF n and AMBIG n are the differences between paper and code that docs/reproduction.md lists.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import OptimizeResult

from ..engines.dispatch import evaluate
from ..engines.options import SamplingOptions
from ..engines.result import Evaluation
from ..examples import load_example
from ..optimize.minimize import minimize_objective

#: The paper's reported figures (Section V; final single iteration of a sampled run, M = 1000).
PAPER_FIGURES = {
    "overlapping": {
        "entropy_bits": 0.127,
        "success_probability": 0.468,
        "nominal_only": 0.667,
        "adversary_only": 0.852,
    },
    "disjoint": {"entropy_bits": 0.056, "success_probability": 0.501},
}
#: The runs of the reproduction: (semantics, gradient).
RUNS = (("authors-code", "biased"), ("authors-code", "true"), ("paper", "true"))


@dataclass
class Run:
    """One descent: its setting, its history, final theta and exact finals. ``method`` is 'exact' (the history
    holds the true exact values per iteration) or 'sampled' (the authors' algorithm: the history holds the
    per-iteration estimates from M fresh samples, with their standard errors; ``final`` is still exact)."""

    setting: str
    semantics: str
    gradient: str
    history: list[dict[str, Any]]
    theta: NDArray[np.float64]
    final: dict[str, Any] = field(default_factory=dict)
    method: str = "exact"

    def paper_figure(self) -> dict[str, float]:
        """The paper's reported H and P for this run's goal setting."""
        return {k: v for k, v in PAPER_FIGURES[self.setting].items() if k in ("entropy_bits", "success_probability")}

    def to_dict(self) -> dict[str, Any]:
        """The run as a JSON-ready dict."""
        return {
            "setting": self.setting,
            "semantics": self.semantics,
            "gradient": self.gradient,
            "method": self.method,
            "history": self.history,
            "final": self.final,
            "paper": self.paper_figure(),
        }


def single_prior_values(
    setting: str, semantics: str, theta: NDArray[np.float64], horizon: int = 5
) -> dict[str, dict[str, float]]:
    """Exact P(W_T = 1) and H(Z_T | Y) of the policy ``theta`` under the priors P(adversary) = 0, 1/2, 1."""
    out = {}
    for key, prior in (("nominal_only", 0.0), ("paper_prior", 0.5), ("adversary_only", 1.0)):
        problem = load_example("uav-ground-robot", goals=setting, semantics=semantics, adversary_prior=prior)
        ev = cast(Evaluation, evaluate(problem.product, problem.controller(), theta, horizon))  # gradients, no bound
        out[key] = {"success_probability": ev.success_probability, "entropy_bits": ev.entropy_bits}
    return out


def linearity_gap(values: dict[str, dict[str, float]]) -> float:
    """P(mu_0) - (P(mu_0^0) + P(mu_0^1)) / 2, zero up to rounding for exact values (P is linear in the prior)."""
    return values["paper_prior"]["success_probability"] - 0.5 * (
        values["nominal_only"]["success_probability"] + values["adversary_only"]["success_probability"]
    )


def paper_single_prior_consistency() -> dict[str, float | bool]:
    """What the paper's own single-prior figures imply for its 50/50 figure, by linearity (AMBIG 4)."""
    fig = PAPER_FIGURES["overlapping"]
    implied = 0.5 * (fig["nominal_only"] + fig["adversary_only"])
    return {
        "implied_success_probability": implied,
        "reported_success_probability": fig["success_probability"],
        "consistent": abs(implied - fig["success_probability"]) < 0.01,
    }


def run_descent(
    setting: str,
    semantics: str,
    gradient: str,
    *,
    iterations: int = 1000,
    callback: Callable[[OptimizeResult], None] | None = None,
    samples: int | None = None,
    seed: int | None = None,
) -> Run:
    """One run of the reproduction (see the module docstring); with ``samples`` (M) the authors' sampled algorithm
    itself, M fresh sequences an iteration drawn from a generator seeded with ``seed``, their estimator (with the
    spurious term when ``gradient="biased"``)."""
    problem = load_example("uav-ground-robot", goals=setting, semantics=semantics)
    controller = problem.controller()
    sampling = None if samples is None else SamplingOptions(samples=samples, rng=0 if seed is None else seed)
    result = minimize_objective(
        problem.product,
        controller,
        problem.horizon,
        method="fixed-step",
        alpha=problem.alpha,
        options={"step": problem.step, "maxiter": iterations},
        gradient=gradient,
        callback=callback,
        sampling=sampling,
    )
    # the true exact values at the final theta
    ev = cast(Evaluation, evaluate(problem.product, controller, result.x, problem.horizon))  # gradients, no bound
    run = Run(setting, semantics, gradient, result.history, result.x, method=result.estimator)
    run.final = {
        "entropy_bits": ev.entropy_bits,
        "success_probability": ev.success_probability,
        "objective": ev.objective,
        "secret_probability": ev.secret_probability,
        "priors": single_prior_values(setting, semantics, result.x),
    }
    return run


def reproduce(
    *,
    iterations: int = 1000,
    settings: Sequence[str] = ("overlapping", "disjoint"),
    callback: Callable[[OptimizeResult], None] | None = None,
    samples: int | None = None,
    seed: int | None = None,
) -> list[Run]:
    """All exact runs of the reproduction, in the order of :data:`RUNS`, for each goal setting; with ``samples``,
    each followed by its sampled twin (the authors' algorithm with M = ``samples``, seeded with ``seed``)."""
    runs = []
    for setting in settings:
        for semantics, gradient in RUNS:
            runs.append(run_descent(setting, semantics, gradient, iterations=iterations, callback=callback))
            if samples is not None:
                runs.append(
                    run_descent(
                        setting,
                        semantics,
                        gradient,
                        iterations=iterations,
                        callback=callback,
                        samples=samples,
                        seed=seed,
                    )
                )
    return runs
