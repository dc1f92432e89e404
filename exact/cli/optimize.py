"""``exact-perception optimize``: fixed-step gradient descent on exact gradients (paper, eq. 4)."""

from __future__ import annotations

import csv
import json

import numpy as np

from ..optimize import minimize_objective
from .common import Settings, add_problem_options, evaluation_table, progress_bar, write_json


def register(sub) -> None:
    p = sub.add_parser("optimize", help="fixed-step gradient descent on exact gradients (paper, eq. 4)")
    add_problem_options(p)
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
    bar = progress_bar(iterations, not (args.json or args.no_progress))
    callback = (lambda r: bar.update(1) if r.nit > 0 else None) if bar is not None else None
    try:
        result = minimize_objective(
            pr.product, s.controller, s.horizon, convention=pr.convention, theta0=s.theta, alpha=s.alpha,
            step=step, iterations=iterations, entropy_unit=args.entropy_unit, gtol=args.gtol,
            callback=callback, max_sequences=args.max_sequences,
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
    print(evaluation_table(info, ev))
    print(f"descent        {result.nit} steps of {step:g}: {result.message}")
    print(f"from theta_0   H = {first['entropy_bits']:.6f} bits, P = {first['success_probability']:.6f}, "
          f"objective = {first['objective']:.6f}")
    if args.out is not None:
        print(f"written        {args.out}/result.json, theta.npy, history.csv, convergence.png")
    return 0
