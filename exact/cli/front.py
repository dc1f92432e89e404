"""``exact-perception front``: the exact H-P front of the last-K controllers (:func:`exact.optimize.front.trace_front`).

The constrained form over a grid of p (default), or the alpha sweep (``--alphas``); beside it, on the plot, the
points of an alpha sweep (``--sweep-alphas``, default 0, 0.5, ..., 4 when the front is constrained), the paper's
fixed-step descent at the problem's alpha (``--no-fixed-step`` to skip it) and, for the built-in example, the
paper's published figures. Writes ``front.json``, ``front.csv`` (level, H, P, objective H - alpha P at the
problem's alpha, theta file), ``thetas/point_NN.npy`` and ``front.png`` into ``--out``.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from ..engines.options import EngineOptions
from ..optimize.front import Front, trace_front
from ..optimize.minimize import minimize_objective
from ..paper.reproduction import PAPER_FIGURES
from .engine_options import graph_budgets
from .options import Subparsers, UsageError, add_problem_options
from .output import progress_bar, write_json
from .problems import Settings


def register(sub: Subparsers) -> None:
    p = sub.add_parser("front", help="the exact H-P front: min H s.t. P >= p over a grid of p, or an alpha sweep")
    add_problem_options(p)
    p.add_argument("--points", type=int, default=21, help="levels of p (constrained form; default 21)")
    p.add_argument("--alphas", help="comma-separated alphas: trace the front by the alpha sweep instead")
    p.add_argument(
        "--sweep-alphas",
        default="0,0.5,1,1.5,2,2.5,3,3.5,4",
        help="alphas of the sweep drawn beside a constrained front ('' for none)",
    )
    p.add_argument("--no-fixed-step", action="store_true", help="do not run the paper's fixed-step descent")
    p.add_argument("--starts", type=int, default=1, help="starts of the anchor runs (least H, largest P)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random starts")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=run)


def _alphas(text: str, flag: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise UsageError(f"{flag} must be comma-separated numbers; got {text!r}") from None
    if not all(np.isfinite(values)):
        raise UsageError(f"{flag} must be finite numbers; got {text!r}")
    return values


def run(args: argparse.Namespace) -> int:
    s = Settings(args)
    s.refuse_theta_dependent_beliefs("front")
    pr = s.problem
    if args.points < 2:
        raise UsageError(f"--points must be >= 2; got {args.points}")
    if args.engine != "merged":
        raise UsageError("front runs on the compiled sequence graph (--engine merged)")
    mode, alphas = ("alpha", _alphas(args.alphas, "--alphas")) if args.alphas else ("constrained", None)
    if alphas is not None and not alphas:
        raise UsageError("--alphas needs at least one value")
    front, sweep, fixed = _traced(args, s, mode, alphas)
    published = None
    if pr.name.startswith("uav-ground-robot/"):
        published = {
            k: v
            for k, v in PAPER_FIGURES[pr.name.split("/")[1]].items()
            if k in ("entropy_bits", "success_probability")
        }
    info = s.describe()
    payload = {
        **info,
        "front": front.to_dict(),
        "alpha": s.alpha,
        "alpha_sweep": sweep.to_dict() if sweep is not None else None,
        "fixed_step": fixed,
        "published": published,
    }
    if args.out is not None:
        write_outputs(args.out, front, sweep, fixed, published, s.alpha, pr.description or pr.name, payload)
    if args.json:
        print(json.dumps(payload))
        return 0
    print(_table(args, s, front, sweep, fixed, published))
    return 0


def _traced(
    args: argparse.Namespace, s: Settings, mode: str, alphas: list[float] | None
) -> tuple[Front, Front | None, dict[str, float] | None]:
    """The front, the alpha sweep drawn beside a constrained one, and the paper's fixed-step descent, with a
    progress bar on a terminal."""
    pr = s.problem
    engine = EngineOptions(**graph_budgets(args))
    bar = progress_bar(None, not (args.json or args.no_progress), desc="front")
    progress = (lambda done, total: bar.update(1)) if bar is not None else None
    try:
        front = trace_front(
            pr.product,
            s.controller,
            s.horizon,
            mode=mode,
            points=args.points,
            alphas=alphas,
            starts=args.starts,
            seed=args.seed,
            progress=progress,
            engine=engine,
        )
        sweep = None
        if mode == "constrained" and args.sweep_alphas:
            sweep = trace_front(
                pr.product,
                s.controller,
                s.horizon,
                mode="alpha",
                alphas=_alphas(args.sweep_alphas, "--sweep-alphas"),
                progress=progress,
                engine=engine,
            )
        fixed = None
        if not args.no_fixed_step:
            result = minimize_objective(
                pr.product,
                s.controller,
                s.horizon,
                method="fixed-step",
                alpha=s.alpha,
                options={"step": pr.step, "maxiter": pr.iterations},
            )
            fixed = {
                "entropy_bits": result.evaluation.entropy_bits,
                "success_probability": result.evaluation.success_probability,
                "alpha": s.alpha,
                "iterations": int(result.nit),
            }
    finally:
        if bar is not None:
            bar.close()
    return front, sweep, fixed


def _table(
    args: argparse.Namespace,
    s: Settings,
    front: Front,
    sweep: Front | None,
    fixed: dict[str, float] | None,
    published: dict[str, float] | None,
) -> str:
    """The front's table, the sweep, the fixed step and the published figures, as lines of text."""
    info = s.describe()
    lines = [
        f"problem        {info['problem']} ({info['convention']}), T = {info['horizon']}, K = {info['memory']}",
        f"front          {front.mode}: {len(front.points)} non-dominated points of {len(front.candidates)} solved",
        front.table(),
    ]
    if sweep is not None:
        lines.append(
            f"alpha sweep    {len(sweep.points)} distinct points: "
            + ", ".join(f"(H {p.entropy_bits:.4f}, P {p.success_probability:.4f})" for p in sweep.points)
        )
    if fixed is not None:
        lines.append(
            f"fixed step     {fixed['iterations']} steps at alpha = {s.alpha:g}: H {fixed['entropy_bits']:.4f}, "
            f"P {fixed['success_probability']:.4f}"
        )
    if published is not None:
        lines.append(
            f"published      H {published['entropy_bits']}, P {published['success_probability']} (paper, Sec. V)"
        )
    if args.out is not None:
        lines.append(f"written        {args.out}/front.json, front.csv, thetas/, front.png")
    return "\n".join(lines)


def write_outputs(
    out: Path,
    front: Front,
    sweep: Front | None,
    fixed: dict[str, float] | None,
    published: dict[str, float] | None,
    alpha: float,
    title: str,
    payload: dict[str, Any],
) -> None:
    """The points (CSV, and each theta as .npy), the JSON object and the plot, into ``out``."""
    (out / "thetas").mkdir(parents=True, exist_ok=True)
    rows = []
    for i, p in enumerate(front.points):
        name = f"thetas/point_{i:02d}.npy"
        np.save(out / name, p.theta)
        rows.append(
            {
                "level": p.level,
                "entropy_bits": p.entropy_bits,
                "success_probability": p.success_probability,
                "objective": p.entropy_bits - alpha * p.success_probability,
                "theta": name,
            }
        )
    with open(out / "front.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    payload["front"]["theta_files"] = [r["theta"] for r in rows]
    write_json(out / "front.json", payload)
    from ..paper.plotting import plot_front

    plot_front(front, out / "front.png", sweep=sweep, fixed_step=fixed, published=published, title=title)
