"""Command line: ``exact-perception evaluate | optimize`` (also ``python -m exact``).

The only module that parses arguments, prints, draws progress bars and writes files; it composes the others.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from .enumeration import DEFAULT_MAX_SEQUENCES, evaluate
from .errors import ExactError
from .examples import EXAMPLES, load_example
from .examples.uav_ground_robot import GOALS, SEMANTICS
from .optimize import minimize_objective
from .problem import Problem
from .result import Evaluation


class UsageError(ExactError):
    """A command-line argument is wrong."""


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="exact-perception",
        description="Exact evaluation and optimisation of H(Z_T|Y) - alpha*P(W_T=1) for finite-state controllers.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for name, help_text in [
        ("evaluate", "exact H, P and their gradients at one theta"),
        ("optimize", "fixed-step gradient descent on exact gradients (paper, eq. 4)"),
    ]:
        p = sub.add_parser(name, help=help_text)
        src = p.add_argument_group("problem (a built-in example, or a JSON model file)")
        src.add_argument("--example", choices=sorted(EXAMPLES), help="built-in example (default: uav-ground-robot)")
        src.add_argument("--goals", choices=sorted(GOALS), help="example goal setting (default: overlapping)")
        src.add_argument("--semantics", choices=SEMANTICS, help="example semantics (default: paper)")
        src.add_argument("--model", type=Path, help="JSON model file (docs/model-format.md)")
        p.add_argument("--horizon", type=int, help="horizon T (default: the problem's, 5 for the example)")
        p.add_argument("--memory", type=int, help="controller memory K (last K observations; default 2)")
        p.add_argument("--alpha", type=float, help="weight of P(W_T=1) in the objective (default 1)")
        p.add_argument("--entropy-unit", choices=("bits", "nats"), default="bits", help="unit of H in the objective")
        p.add_argument("--theta", type=Path, help="parameter array (.npy or .json nested list); default 0 (uniform)")
        p.add_argument("--max-sequences", type=int, default=DEFAULT_MAX_SEQUENCES,
                       help=f"refuse enumerations larger than this (default {DEFAULT_MAX_SEQUENCES:,})")
        p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
        p.add_argument("--out", type=Path, help="directory to write results into")
        if name == "optimize":
            p.add_argument("--step", type=float, help="fixed step eta (default 0.5)")
            p.add_argument("--iterations", type=int, help="number of descent steps (default 1000)")
            p.add_argument("--gtol", type=float, help="stop when every gradient entry is below this")
            p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def _problem(args) -> Problem:
    if args.model is not None:
        if args.example or args.goals or args.semantics:
            raise UsageError("--model cannot be combined with --example, --goals or --semantics")
        from .io import load_problem

        return load_problem(args.model)
    options = {"goals": args.goals or "overlapping", "semantics": args.semantics or "paper"}
    return load_example(args.example or "uav-ground-robot", **options)


def _theta(args, shape) -> np.ndarray:
    if args.theta is None:
        return np.zeros(shape)
    path = args.theta
    if not path.exists():
        raise UsageError(f"--theta: no such file {str(path)!r}")
    try:
        theta = np.load(path) if path.suffix == ".npy" else np.array(json.loads(path.read_text()), dtype=float)
    except (ValueError, OSError) as err:
        raise UsageError(f"--theta: cannot read {str(path)!r} as .npy or a JSON nested list ({err})") from None
    if theta.shape != tuple(shape):
        raise UsageError(f"--theta: {str(path)!r} has shape {theta.shape}; this controller needs {tuple(shape)}")
    return theta


def _describe(problem: Problem, horizon: int, memory: int, shape) -> dict:
    return {
        "problem": problem.name,
        "product_states": problem.product.n_states,
        "convention": problem.convention.value,
        "horizon": horizon,
        "memory": memory,
        "parameter_shape": list(shape),
    }


def _table(info: dict, ev: Evaluation) -> str:
    deficit = 1.0 - ev.total_probability
    return "\n".join([
        f"problem        {info['problem']} ({info['product_states']} product states, {info['convention']})",
        f"settings       T = {info['horizon']}, K = {info['memory']}, theta shape {tuple(info['parameter_shape'])}, "
        f"alpha = {ev.alpha:g}",
        f"H(Z_T | Y)     {ev.entropy_bits:.12f} bits   ({ev.entropy_nats:.12f} nats)",
        f"P(W_T = 1)     {ev.success_probability:.12f}",
        f"P(Z_T = 1)     {ev.secret_probability:.12f}",
        f"objective      {ev.objective:.12f}   (H in {ev.entropy_unit} - alpha * P)",
        f"sequences      {ev.sequences}   (sum_y P(y) = 1 - {deficit:.1e})",
        f"|grad H|_max   {np.max(np.abs(ev.entropy_gradient)):.6g} ({ev.entropy_unit})",
        f"|grad P|_max   {np.max(np.abs(ev.success_gradient)):.6g}",
    ])


def _write_json(path: Path, data) -> None:
    path.write_text(json.dumps(data, indent=2) + "\n")


def _progress(total: int, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc="descent", unit="it", file=sys.stderr)


def run(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    problem = _problem(args)
    horizon = problem.horizon if args.horizon is None else args.horizon
    memory = problem.memory if args.memory is None else args.memory
    alpha = problem.alpha if args.alpha is None else args.alpha
    controller = problem.controller(memory)
    theta = _theta(args, controller.parameter_shape)
    info = _describe(problem, horizon, memory, controller.parameter_shape)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)

    if args.command == "evaluate":
        ev = evaluate(problem.product, controller, theta, horizon, convention=problem.convention, alpha=alpha,
                      entropy_unit=args.entropy_unit, max_sequences=args.max_sequences)
        payload = {**info, **ev.to_dict()}
        if args.out is not None:
            _write_json(args.out / "evaluation.json", payload)
        print(json.dumps(payload) if args.json else _table(info, ev))
        return 0

    iterations = problem.iterations if args.iterations is None else args.iterations
    step = problem.step if args.step is None else args.step
    bar = _progress(iterations, not (args.json or args.no_progress) and sys.stderr.isatty())
    callback = (lambda r: bar.update(1) if r.nit > 0 else None) if bar is not None else None
    try:
        result = minimize_objective(
            problem.product, controller, horizon, convention=problem.convention, theta0=theta, alpha=alpha,
            step=step, iterations=iterations, entropy_unit=args.entropy_unit, gtol=args.gtol,
            callback=callback, max_sequences=args.max_sequences,
        )
    finally:
        if bar is not None:
            bar.close()
    ev = result.evaluation
    payload = {
        **info, **ev.to_dict(), "step": step, "iterations": result.nit, "status": int(result.status),
        "message": result.message, "history": result.history,
    }
    if args.out is not None:
        _write_json(args.out / "result.json", payload)
        np.save(args.out / "theta.npy", result.x)
        with open(args.out / "history.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(result.history[0]))
            writer.writeheader()
            writer.writerows(result.history)
        from .plotting import plot_history

        plot_history(result.history, args.out / "convergence.png", title=problem.description or problem.name)
    if args.json:
        print(json.dumps(payload))
    else:
        first = result.history[0]
        print(_table(info, ev))
        print(f"descent        {result.nit} steps of {step:g}: {result.message}")
        print(f"from theta_0   H = {first['entropy_bits']:.6f} bits, P = {first['success_probability']:.6f}, "
              f"objective = {first['objective']:.6f}")
        if args.out is not None:
            print(f"written        {args.out}/result.json, theta.npy, history.csv, convergence.png")
    return 0


def main(argv: list[str] | None = None) -> int:
    try:
        return run(argv)
    except ExactError as err:
        print(f"exact-perception: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
