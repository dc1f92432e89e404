"""``exact-perception optimum``: the best any observation-based controller can do (the belief DP of
:mod:`exact.optimize.belief_dp`), the fully observable bound on P, and, with ``--memory K``, the best last-K
controller the optimizer finds (``--starts N`` multi-start) and its gap to the optimum. ``--objective entropy
--min-success p``: the constrained form min H s.t. P >= p, with the Lagrangian lower bound over all controllers (the
convex envelope, :func:`exact.optimize.entropy_bound.entropy_lower_bound`) in place of the optimum. ``--exact`` adds max
P as a fraction; ``--out DIR`` writes ``optimum.json`` and ``policy.json`` (each belief node the optimal policy
reaches: its action, its probability and an observation-action prefix that reaches it)."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from ..engines.options import EngineOptions
from ..engines.rational import RATIONAL_MAX_NODES
from ..optimize.belief_dp import OBJECTIVES, OptimalPolicy, optimal_policy
from ..optimize.constrained import FEASIBILITY_TOLERANCE, maximize_success, minimize_entropy
from ..optimize.entropy_bound import entropy_lower_bound
from ..optimize.minimize import minimize_objective
from ..optimize.success_optimum import fully_observable_success, optimal_success_rational
from .engine_options import graph_budgets
from .options import Subparsers, UsageError, add_problem_options
from .output import write_json
from .problems import Settings

#: What each objective optimises, for the table.
LABELS = {"combined": "min H - alpha P", "success": "max P(W_T = 1)", "entropy": "min H(Z_T | Y)"}


def register(sub: Subparsers) -> None:
    p = sub.add_parser(
        "optimum",
        help="the optimum over all observation-based controllers (belief DP), the fully "
        "observable bound, and the gap of the best last-K controller",
    )
    add_problem_options(p)
    p.add_argument(
        "--objective",
        choices=OBJECTIVES,
        default="combined",
        help="combined: min H - alpha P (default); success: max P(W_T = 1); entropy: min H(Z_T | Y)",
    )
    p.add_argument(
        "--min-success",
        type=float,
        metavar="P",
        help="with --objective entropy: min H s.t. P(W_T = 1) >= P; the bound is the Lagrangian one",
    )
    p.add_argument("--starts", type=int, default=1, help="with --memory K: starts of the last-K optimizer")
    p.add_argument("--seed", type=int, default=0, help="seed of the optimizer's random starts (default 0)")
    p.add_argument(
        "--exact",
        action="store_true",
        help="also max P over all controllers as an exact fraction (needs rational model data)",
    )
    p.set_defaults(handler=run)


def json_ready(value: object) -> object:
    """``value`` with every non-finite float as None (JSON has no infinity: an unreachable bound, an infeasible
    run)."""
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def best_last_k(s: Settings, objective: str, args: argparse.Namespace) -> dict:
    """The optimizer's best last-K controller for ``objective``: its value, H, P."""
    common = dict(
        starts=args.starts, seed=args.seed, entropy_unit=args.entropy_unit, engine=EngineOptions(**graph_budgets(args))
    )
    pr = s.problem
    if objective == "combined":
        found = minimize_objective(pr.product, s.controller, s.horizon, alpha=s.alpha, **common)
        value = found.fun
    elif objective == "success":
        found = maximize_success(pr.product, s.controller, s.horizon, **common)
        value = found.success_probability
    else:
        found = minimize_entropy(pr.product, s.controller, s.horizon, min_success=args.min_success, **common)
        value = found.entropy
        if args.min_success is not None and found.constraint_violation > FEASIBILITY_TOLERANCE:
            value = float("inf")  # the constraint is not met: no certificate to compare
    ev = found.evaluation
    return {
        "memory": s.memory,
        "starts": args.starts,
        "seed": args.seed,
        "value": float(value),
        "entropy_bits": ev.entropy_bits,
        "success_probability": ev.success_probability,
        "success": bool(found.success),
        "message": str(found.message),
    }


def run(args: argparse.Namespace) -> int:
    _check(args)
    s = Settings(args)
    s.refuse_theta_dependent_beliefs("optimum")
    pr = s.problem
    actions = pr.controller_actions
    result = optimal_policy(
        pr.product,
        s.horizon,
        objective=args.objective,
        alpha=s.alpha,
        entropy_unit=args.entropy_unit,
        controller_actions=actions,
        **graph_budgets(args),
    )
    payload = {
        "problem": pr.name,
        "product_states": pr.product.n_states,
        **result.to_dict(),
        "fully_observable_success": fully_observable_success(pr.product, s.horizon, controller_actions=actions),
    }
    if args.min_success is not None:
        payload.update(_constrained(args, s, result.value))
    if args.exact:
        payload.update(_exact(args, s))
    if args.memory is not None:
        found = best_last_k(s, args.objective, args)
        better = 1.0 if args.objective == "success" else -1.0  # +1: larger is better
        found["gap"] = better * (result.value - found["value"])
        payload["controller"] = found
    if args.out is not None:
        _write(args.out, payload, result)
    if args.json:
        print(json.dumps(json_ready(payload)))
        return 0
    print(_table(args, s, result, payload))
    return 0


def _check(args: argparse.Namespace) -> None:
    """Refuse the options that do not go together, before the work starts."""
    if args.starts < 1:
        raise UsageError(f"--starts must be a whole number >= 1; got {args.starts}")
    if args.seed < 0:
        raise UsageError(f"--seed must be a whole number >= 0; got {args.seed}")
    if args.theta is not None:
        raise UsageError("--theta does not apply to optimum (it optimises over all controllers)")
    if args.min_success is not None and (args.objective != "entropy" or not 0 <= args.min_success <= 1):
        raise UsageError(
            f"--min-success needs --objective entropy and a probability in [0, 1]; got objective "
            f"{args.objective}, {args.min_success}"
        )


def _constrained(args: argparse.Namespace, s: Settings, unconstrained: float) -> dict[str, object]:
    """min H s.t. P >= --min-success: the Lagrangian bound over all controllers and the envelope vertex that
    achieves the constraint."""
    pr, actions = s.problem, s.problem.controller_actions
    bound = entropy_lower_bound(
        pr.product, s.horizon, entropy_unit=args.entropy_unit, controller_actions=actions, **graph_budgets(args)
    )
    return {
        "min_success": args.min_success,
        "unconstrained_value": unconstrained,
        "value": bound.at(args.min_success),
        "achieved": bound.achieved(args.min_success),
        "envelope": [list(v) for v in bound.vertices],
    }


def _exact(args: argparse.Namespace, s: Settings) -> dict[str, object]:
    """max P over all observation-based controllers and over the fully observable ones, as exact fractions."""
    pr, actions = s.problem, s.problem.controller_actions
    exact_product = pr.exact_product()
    budget = None if args.force else (RATIONAL_MAX_NODES if args.max_nodes is None else args.max_nodes)
    rational = optimal_success_rational(exact_product, s.horizon, controller_actions=actions, max_nodes=budget)
    return {
        "success_optimum_exact": str(rational.value),
        "fully_observable_success_exact": str(
            fully_observable_success(exact_product, s.horizon, controller_actions=actions, exact=True)
        ),
    }


def _write(out: Path, payload: dict[str, object], result: OptimalPolicy) -> None:
    """``optimum.json`` and ``policy.json`` (each belief node the optimal policy reaches) into ``out``."""
    write_json(out / "optimum.json", json_ready(payload))
    write_json(
        out / "policy.json",
        {
            "actions": list(result.actions),
            "horizon": result.horizon,
            "convention": result.convention.value,
            "nodes": result.reached(),
        },
    )


def _table(args: argparse.Namespace, s: Settings, result: OptimalPolicy, payload: dict[str, Any]) -> str:
    """The optimum, its H and P, the fully observable bound, and what the options added, as lines of text."""
    pr = s.problem
    unit = args.entropy_unit
    lines = [
        f"problem        {pr.name} ({pr.product.n_states} product states, {result.convention.value})",
        f"settings       T = {s.horizon}, objective {LABELS[args.objective]}"
        + (f", alpha = {s.alpha:g}" if args.objective == "combined" else "")
        + (f" s.t. P(W_T = 1) >= {args.min_success:g}" if args.min_success is not None else "")
        + f", H in {unit}",
        f"{'unconstrained' if args.min_success is not None else 'optimum':<14} {result.value:.12f}   over all "
        f"observation-based controllers (belief DP, {result.nodes} belief nodes)",
        f"  its H, P     H = {result.entropy:.12f} {unit}, P(W_T = 1) = {result.success_probability:.12f}",
        f"fully observ.  max P(W_T = 1) = {payload['fully_observable_success']:.12f}   (a policy that sees the state)",
    ]
    if args.min_success is not None:
        lines.append(
            f"bound          {payload['value']:.12f}   min H s.t. P >= {args.min_success:g} over all "
            f"controllers is at least this (Lagrangian: the envelope of {len(payload['envelope'])} vertices; exact for "
            f"randomised ones)"
        )
        lines.append(
            f"achieved       {payload['achieved']:.12f}   by a deterministic belief policy with P >= "
            f"{args.min_success:g} (an envelope vertex): the constrained optimum lies between the two"
        )
    if args.exact:
        lines.append(
            f"exact          max P(W_T = 1) = {payload['success_optimum_exact']} over observation-based "
            f"controllers, {payload['fully_observable_success_exact']} fully observable"
        )
    if args.memory is not None:
        c = payload["controller"]
        lines.append(
            f"last-{c['memory']} best    {c['value']:.12f}   (H = {c['entropy_bits']:.6f} bits, "
            f"P = {c['success_probability']:.6f}; {c['starts']} start(s), seed {c['seed']})"
        )
        target = "the bound" if args.min_success is not None else "the optimum"
        lines.append(f"gap            {c['gap']:.3g}   (how far the last-{c['memory']} controller is from {target})")
    if args.out is not None:
        lines.append(f"written        {args.out}/optimum.json, policy.json")
    return "\n".join(lines)
