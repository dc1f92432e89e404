"""``exact-perception optimize``: minimise H - alpha P with L-BFGS-B (default) or any method of
:data:`exact.optimize.minimize.METHODS` on exact gradients (multi-start: :data:`DEFAULT_STARTS` starts by default,
``--starts N --seed S``), or the paper's fixed-step descent (``--method fixed-step``, one start by default), on exact
or sampled gradients (``--gradient sampled --samples M --seed S``, the paper's algorithm; implies ``--method
fixed-step``).

Below its result it prints, and writes into ``result.json`` as ``optimum``, the optimum over all observation-based
controllers (the belief DP of :mod:`exact.optimize.belief_dp`, with its H and P) and the gap of the result to it, so
that a local optimum, or a controller whose memory is too short, shows as such (``--no-optimum`` skips it; it is
skipped, saying why, where the DP does not apply or would not fit its budgets)."""

from __future__ import annotations

import argparse
import functools
import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypedDict

import numpy as np
from scipy.optimize import OptimizeResult

from ..engines.options import DEFAULT_SAMPLES, EngineOptions, SamplingOptions
from ..engines.percall import beliefs_depend_on_theta
from ..engines.sampled import SampledEvaluation
from ..errors import EnumerationTooLarge, InvalidArgument
from ..model.problem import Problem
from ..optimize.belief_dp import optimal_policy
from ..optimize.minimize import DEFAULT_METHOD, METHODS, ControllerOptimizeResult, minimize_objective
from .bounded import add_bound_options, bound_given, run_bounded_optimize
from .engine_options import (
    ClusterOptions,
    add_cluster_options,
    cluster_options,
    engine_options,
    graph_budgets,
    stopped_on_sigterm,
)
from .options import Subparsers, UsageError, add_problem_options
from .output import (
    Described,
    evaluation_table,
    problem_line,
    progress_bar,
    settings_line,
    write_history,
    write_json,
)
from .problems import Settings

#: Starts of the scipy methods by default: theta_0, then 20 random ones (seed 0). On the paper's example (T = 5,
#: K = 2, alpha = 1) one start stops at the local optimum +0.019149; 11 or more reach -0.095292 (about 0.8 s for 21).
DEFAULT_STARTS = 21


def register(sub: Subparsers) -> None:
    p = sub.add_parser(
        "optimize",
        help="minimise H - alpha P (L-BFGS-B on exact gradients; or the paper's "
        "fixed-step descent, eq. 3, on exact or sampled gradients)",
    )
    add_problem_options(p)
    p.add_argument(
        "--method", choices=METHODS, help=f"optimizer (default {DEFAULT_METHOD}; fixed-step with --gradient sampled)"
    )
    p.add_argument(
        "--starts",
        type=int,
        help=f"multi-start: theta_0 first, then N - 1 random starts (default "
        f"{DEFAULT_STARTS} for the scipy methods, 1 for --method fixed-step)",
    )
    p.add_argument(
        "--gradient",
        choices=("exact", "sampled"),
        default="exact",
        help="exact gradients (default), or the paper's Monte-Carlo estimates from fresh samples",
    )
    p.add_argument(
        "--samples", type=int, help=f"with --gradient sampled: sequences per iteration (default {DEFAULT_SAMPLES})"
    )
    p.add_argument(
        "--seed", type=int, help="seed of the random starts and of the draws of --gradient sampled (default 0)"
    )
    p.add_argument("--step", type=float, help="with --method fixed-step: the step eta (default 0.5)")
    p.add_argument(
        "--iterations", type=int, help="iteration limit (fixed-step: default 1000 steps; scipy methods: their maxiter)"
    )
    p.add_argument("--gtol", type=float, help="stop when the gradient is below this (the method's gtol)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--no-optimum",
        action="store_true",
        help="do not compute the optimum over all observation-based controllers (the belief DP) and the gap to it",
    )
    add_cluster_options(p)
    # --- the certified objective beyond the exact reach (exact.cli.bounded) ---
    add_bound_options(p, optimize=True)
    # --- end of the certified objective's options ---
    p.set_defaults(handler=run)


class _Estimator(TypedDict, total=False):
    """The estimator of the gradients, as keywords of :func:`~exact.optimize.minimize.minimize_objective`: exact
    (``engine``) or sampled (``sampling``), one of the two."""

    engine: EngineOptions
    sampling: SamplingOptions


def _minimize(
    args: argparse.Namespace,
    s: Settings,
    method: _Method,
    distributed: ClusterOptions,
    engine: _Estimator,
    callback: Callable[[OptimizeResult], None] | None,
) -> ControllerOptimizeResult:
    """:func:`~exact.optimize.minimize.minimize_objective` by ``method`` with the estimator and engine of ``engine``;
    for ``--engine distributed``, on a graph compiled once over the cluster of ``distributed`` (closed, and a local
    cluster stopped, on the way out)."""
    descent = functools.partial(
        minimize_objective,
        s.problem.product,
        s.controller,
        s.horizon,
        method=method.name,
        theta0=s.theta,
        alpha=s.alpha,
        options=method.options,
        entropy_unit=args.entropy_unit,
        callback=callback,
        starts=method.starts,
        seed=method.seed,
    )
    if not distributed:
        return descent(**engine)
    from ..engines.distributed.cluster import RayCluster
    from ..engines.distributed.graph import compile_distributed_graph

    chosen = engine["engine"]
    on_graph = EngineOptions(observer=chosen.observer)
    with RayCluster(distributed["workers"], address=distributed["address"]) as cluster:
        graph = compile_distributed_graph(
            s.problem.product,
            s.controller,
            s.horizon,
            cluster,
            max_nodes=chosen.max_nodes,
            max_memory=chosen.max_memory,
        )
        try:
            return descent(graph=graph, engine=on_graph)
        finally:
            graph.close()


def belief_optimum(s: Settings, args: argparse.Namespace, objective: float) -> dict:
    """The optimum of H - alpha P over all observation-based controllers (belief DP), its H and P and the gap of
    ``objective`` to it; or ``{"skipped": reason}`` where the DP does not apply or would not fit its budgets."""
    if args.no_optimum:
        return {"skipped": "--no-optimum"}
    if beliefs_depend_on_theta(s.controller, s.observer) or s.args_policy is not None:
        return {"skipped": "the belief DP covers controllers that see the observations and actions"}
    pr = s.problem
    try:
        dp = optimal_policy(
            pr.product,
            s.horizon,
            objective="combined",
            alpha=s.alpha,
            entropy_unit=args.entropy_unit,
            controller_actions=pr.controller_actions,
            **graph_budgets(args),
        )
    except (EnumerationTooLarge, InvalidArgument) as error:
        return {"skipped": str(error)}
    return {
        "value": dp.value,
        "entropy_bits": dp.entropy_bits,
        "entropy_nats": dp.entropy_nats,
        "success_probability": dp.success_probability,
        "nodes": dp.nodes,
        "gap": objective - dp.value,
    }


@dataclass(frozen=True)
class _Method:
    """The optimizer as the options choose it: its name, starts, seed and options (``step``, ``maxiter``,
    ``gtol``)."""

    name: str
    starts: int
    seed: int
    options: dict[str, float]


def run(args: argparse.Namespace) -> int:
    s = Settings(args)
    # --- the certified objective beyond the exact reach (exact.cli.bounded) ---
    if bound_given(args):
        return run_bounded_optimize(args, s)
    # --- end of the certified objective ---
    method = _method(args, s.problem)
    distributed = cluster_options(args)
    engine = _estimator(args, s, method, distributed)
    result = _descend(args, s, method, distributed, engine)
    payload = _payload(args, s, method, result)
    if args.out is not None:
        pr = s.problem
        write_json(args.out / "result.json", payload)
        np.save(args.out / "theta.npy", result.x)
        write_history(args.out / "history.csv", result.history)
        from ..paper.plotting import plot_history

        plot_history(result.history, args.out / "convergence.png", title=pr.description or pr.name)
    if args.json:
        print(json.dumps(payload))
        return 0
    print(_report(args, s, method, result, payload, estimates="sampling" in engine))
    return 0


def _method(args: argparse.Namespace, pr: Problem) -> _Method:
    """The method (L-BFGS-B by default, fixed-step for sampled gradients), its starts, seed and options."""
    method_name = args.method or ("fixed-step" if args.gradient == "sampled" else DEFAULT_METHOD)
    starts = args.starts if args.starts is not None else (1 if method_name == "fixed-step" else DEFAULT_STARTS)
    if args.seed is not None and args.seed < 0:
        raise UsageError(f"--seed must be a whole number >= 0; got {args.seed}")
    if args.step is not None and method_name != "fixed-step":
        raise UsageError(f"--step is the step of --method fixed-step; {method_name} chooses its own steps")
    options: dict[str, float] = {}
    if method_name == "fixed-step":
        options.update(
            step=pr.step if args.step is None else args.step,
            maxiter=pr.iterations if args.iterations is None else args.iterations,
        )
    elif args.iterations is not None:
        options["maxiter"] = args.iterations
    if args.gtol is not None:
        options["gtol"] = args.gtol
    seed = 0 if args.seed is None else args.seed
    return _Method(method_name, starts, seed, options)


def _estimator(args: argparse.Namespace, s: Settings, method: _Method, distributed: ClusterOptions) -> _Estimator:
    """The estimator of the gradients and its engine: exact (with the engine options) or sampled."""
    method_name, seed = method.name, method.seed
    if distributed and args.gradient != "exact":
        raise UsageError(
            "--engine distributed evaluates the exact gradients; --gradient sampled draws its samples in "
            "this process (drop --engine distributed)"
        )
    if args.gradient == "exact":
        if args.samples is not None:
            raise UsageError("--samples needs --gradient sampled")
        return {"engine": engine_options(args, observer=s.observer)}
    else:
        if method_name != "fixed-step":
            raise UsageError(
                f"--gradient sampled is the paper's fixed-step algorithm; --method {method_name} needs "
                f"exact values for its line searches"
            )
        samples = DEFAULT_SAMPLES if args.samples is None else args.samples
        return {"sampling": SamplingOptions(samples=samples, rng=seed)}


def _descend(
    args: argparse.Namespace,
    s: Settings,
    method: _Method,
    distributed: ClusterOptions,
    engine: _Estimator,
) -> ControllerOptimizeResult:
    """The descent, with a progress bar on a terminal (and SIGTERM stopping a local cluster)."""
    bar = progress_bar(method.options.get("maxiter"), not (args.json or args.no_progress))
    callback = (lambda r: bar.update(1) if r.nit > 0 else None) if bar is not None else None
    try:
        with stopped_on_sigterm(bool(distributed)):
            result = _minimize(args, s, method, distributed, engine, callback)
    finally:
        if bar is not None:
            bar.close()
    return result


def _payload(
    args: argparse.Namespace, s: Settings, method: _Method, result: ControllerOptimizeResult
) -> dict[str, object]:
    """The JSON object of the run: the settings, the final evaluation, the descent and the belief DP's optimum."""
    payload = {
        **s.describe(),
        **result.evaluation.to_dict(),
        "method": method.name,
        "options": method.options,
        "iterations": int(result.nit),
        "evaluations": int(result.nfev),
        "status": int(result.status),
        "success": bool(result.success),
        "message": str(result.message),
        "seed": method.seed,
        "starts": method.starts,
        "history": result.history,
    }
    if "deterministic" in result:
        payload.update(
            deterministic=bool(result.deterministic),
            determinism_gap=result.determinism_gap,
            rounding_change=result.rounding_change,
        )
    if "runs" in result:
        payload["runs"] = result.runs
    payload["optimum"] = belief_optimum(s, args, float(result.fun))
    return payload


def _report(
    args: argparse.Namespace,
    s: Settings,
    method: _Method,
    result: ControllerOptimizeResult,
    payload: dict[str, Any],
    *,
    estimates: bool,
) -> str:
    """The table: the final evaluation, the descent, the starts, the policy, the start's values, the optimum."""
    ev, info, seed, starts = result.evaluation, s.describe(), method.seed, method.starts
    lines = [sampled_table(info, ev, seed) if isinstance(ev, SampledEvaluation) else evaluation_table(info, ev)]
    steps = (
        f"{result.nit} steps of {method.options['step']:g}"
        if method.name == "fixed-step"
        else f"{result.nit} iterations, {result.nfev} evaluations"
    )
    lines.append(f"{method.name:<14} {steps}: {'success' if result.success else 'no success'}: {result.message}")
    if "runs" in result:
        values = sorted(r["fun"] for r in result.runs)
        lines.append(
            f"starts         {starts} (seed {seed}); best is start {result.best_start}; objectives from "
            f"{values[0]:.6f} to {values[-1]:.6f}, {sum(v <= values[0] + 1e-6 for v in values)} at the best"
        )
    if "deterministic" in result:
        lines.append(
            f"policy         {'deterministic' if result.deterministic else 'stochastic'}: rounding to the "
            f"likeliest actions moves H or P by {result.rounding_change:.3g} (largest 1 - max psi over reached "
            f"memory: {result.determinism_gap:.3g})"
        )
    first = result.history[0]
    origin = "from theta_0" if result.get("best_start", 0) == 0 else f"from start {result.best_start}"
    lines.append(
        f"{origin:<14} H = {first['entropy_bits']:.6f} bits, P = {first['success_probability']:.6f}, "
        f"objective = {first['objective']:.6f}" + ("   (estimates)" if estimates else "")
    )
    lines.append(optimum_lines(payload["optimum"], args.entropy_unit, starts))
    if args.out is not None:
        lines.append(f"written        {args.out}/result.json, theta.npy, history.csv, convergence.png")
    return "\n".join(lines)


def optimum_lines(optimum: dict, unit: str, starts: int) -> str:
    """The belief DP's optimum and the gap, for the table (or why it was not computed)."""
    if "skipped" in optimum:
        return f"optimum        not computed: {optimum['skipped']}"
    gap = optimum["gap"]
    verdict = (
        "the result is the optimum over all observation-based controllers"
        if gap <= 1e-9
        else f"a better controller exists: more memory (--memory) or more starts (--starts, now {starts}) may close it"
    )
    return "\n".join(
        [
            f"optimum        {optimum['value']:.12f}   over all observation-based controllers (belief DP, "
            f"{optimum['nodes']} belief nodes): H = {optimum['entropy_bits']:.6f} bits, "
            f"P(W_T = 1) = {optimum['success_probability']:.6f}",
            f"gap            {gap:.6g}   ({verdict})",
        ]
    )


def sampled_table(info: Described, ev: SampledEvaluation, seed: int) -> str:
    """The last iteration's estimates, each with its standard error."""
    return "\n".join(
        [
            problem_line(info),
            settings_line(info, ev.alpha),
            f"estimates      from M = {ev.samples} sequences sampled at the final theta (seed {seed}), "
            "+- 1 standard error",
            f"H(Z_T | Y)     {ev.entropy_bits:.6f} +- {ev.entropy_bits_se:.6f} bits",
            f"P(W_T = 1)     {ev.success_probability:.6f} +- {ev.success_probability_se:.6f}",
            f"P(Z_T = 1)     {ev.secret_probability:.6f} +- {ev.secret_probability_se:.6f}",
            f"objective      {ev.objective:.6f} +- {ev.objective_se:.6f}   (H in {ev.entropy_unit} - alpha * P)",
        ]
    )
