"""``exact-perception optimize``: fixed-step gradient descent (paper, eq. 4) on exact gradients, or on sampled
estimates (``--gradient sampled --samples M --seed S``, the paper's algorithm)."""

from __future__ import annotations

import csv
import json

import numpy as np

from ..estimators import SampledEvaluation
from ..optimize import DEFAULT_SAMPLES, minimize_objective
from .common import (Settings, UsageError, add_problem_options, engine_options, evaluation_table, progress_bar,
                     write_json)


def register(sub) -> None:
    p = sub.add_parser("optimize", help="fixed-step gradient descent on exact or sampled gradients (paper, eq. 4)")
    add_problem_options(p)
    p.add_argument("--gradient", choices=("exact", "sampled"), default="exact",
                   help="exact gradients (default), or the paper's Monte-Carlo estimates from fresh samples")
    p.add_argument("--samples", type=int, help=f"with --gradient sampled: sequences per iteration "
                                                f"(default {DEFAULT_SAMPLES})")
    p.add_argument("--seed", type=int, help="with --gradient sampled: seed of the draws (default 0)")
    p.add_argument("--step", type=float, help="fixed step eta (default 0.5)")
    p.add_argument("--iterations", type=int, help="number of descent steps (default 1000)")
    p.add_argument("--gtol", type=float, help="stop when every gradient entry is below this")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=run)


def write_history(path, history) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(history[0]))
        writer.writeheader()
        writer.writerows(history)


def run(args) -> int:
    s = Settings(args)
    pr = s.problem
    iterations = pr.iterations if args.iterations is None else args.iterations
    step = pr.step if args.step is None else args.step
    if args.gradient == "exact":
        if args.samples is not None or args.seed is not None:
            raise UsageError("--samples and --seed need --gradient sampled")
        method = dict(method="exact", **engine_options(args))
    else:
        if args.seed is not None and args.seed < 0:
            raise UsageError(f"--seed must be a whole number >= 0; got {args.seed}")
        method = dict(method="sampled", samples=DEFAULT_SAMPLES if args.samples is None else args.samples,
                      rng=0 if args.seed is None else args.seed)
    bar = progress_bar(iterations, not (args.json or args.no_progress))
    callback = (lambda r: bar.update(1) if r.nit > 0 else None) if bar is not None else None
    try:
        result = minimize_objective(
            pr.product, s.controller, s.horizon, convention=pr.convention, theta0=s.theta, alpha=s.alpha,
            step=step, iterations=iterations, entropy_unit=args.entropy_unit, gtol=args.gtol,
            callback=callback, **method,
        )
    finally:
        if bar is not None:
            bar.close()
    ev = result.evaluation
    info = s.describe()
    payload = {
        **info, **ev.to_dict(), "step": step, "iterations": result.nit, "status": int(result.status),
        "message": result.message, "history": result.history,
    }
    if "rng" in method:
        payload["seed"] = method["rng"]
    if args.out is not None:
        write_json(args.out / "result.json", payload)
        np.save(args.out / "theta.npy", result.x)
        write_history(args.out / "history.csv", result.history)
        from ..plotting import plot_history

        plot_history(result.history, args.out / "convergence.png", title=pr.description or pr.name)
    if args.json:
        print(json.dumps(payload))
        return 0
    first = result.history[0]
    print(sampled_table(info, ev, method["rng"]) if isinstance(ev, SampledEvaluation) else evaluation_table(info, ev))
    print(f"descent        {result.nit} steps of {step:g}: {result.message}")
    print(f"from theta_0   H = {first['entropy_bits']:.6f} bits, P = {first['success_probability']:.6f}, "
          f"objective = {first['objective']:.6f}" + ("   (estimates)" if "rng" in method else ""))
    if args.out is not None:
        print(f"written        {args.out}/result.json, theta.npy, history.csv, convergence.png")
    return 0


def sampled_table(info: dict, ev: SampledEvaluation, seed: int) -> str:
    """The last iteration's estimates, each with its standard error."""
    return "\n".join([
        f"problem        {info['problem']} ({info['product_states']} product states, {info['convention']})",
        f"settings       T = {info['horizon']}, K = {info['memory']}, theta shape {tuple(info['parameter_shape'])}, "
        f"alpha = {ev.alpha:g}",
        f"estimates      from M = {ev.samples} sequences sampled at the final theta (seed {seed}), +- 1 standard error",
        f"H(Z_T | Y)     {ev.entropy_bits:.6f} +- {ev.entropy_bits_se:.6f} bits",
        f"P(W_T = 1)     {ev.success_probability:.6f} +- {ev.success_probability_se:.6f}",
        f"P(Z_T = 1)     {ev.secret_probability:.6f} +- {ev.secret_probability_se:.6f}",
        f"objective      {ev.objective:.6f} +- {ev.objective_se:.6f}   (H in {ev.entropy_unit} - alpha * P)",
    ])
