"""``exact-perception reproduce``: the paper's experiment re-run exactly (see :mod:`exact.paper.reproduction`)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..paper.reproduction import PAPER_FIGURES, Run, linearity_gap, paper_single_prior_consistency, reproduce
from .options import Subparsers, UsageError
from .output import output_directory, progress_bar, write_history


def register(sub: Subparsers) -> None:
    p = sub.add_parser("reproduce", help="the paper's experiment (Section V), exactly, under both semantics")
    p.add_argument("--iterations", type=int, default=1000, help="descent steps per run (default 1000, the paper's)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    p.add_argument("--out", type=str, help="directory for each run's history.csv, theta.npy and plot")
    p.add_argument(
        "--sampled",
        action="store_true",
        help="also run the authors' sampled algorithm itself beside each exact run (M fresh samples an "
        "iteration, their estimator), for plotting its noisy trajectory over the exact one",
    )
    p.add_argument("--samples", type=int, default=1000, help="with --sampled: M, samples per iteration (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="with --sampled: seed of the draws (default 0)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=run)


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.4f}"


def run(args: argparse.Namespace) -> int:
    if args.samples < 1 or args.seed < 0:
        raise UsageError(f"--samples must be >= 1 and --seed >= 0; got {args.samples} and {args.seed}")
    out = output_directory(Path(args.out)) if args.out else None
    total = args.iterations * (12 if args.sampled else 6)
    bar = progress_bar(total, not (args.json or args.no_progress), desc="reproduce")
    callback = (lambda r: bar.update(1) if r.nit > 0 else None) if bar is not None else None
    sampling = {"samples": args.samples, "seed": args.seed} if args.sampled else {}
    try:
        runs = reproduce(iterations=args.iterations, callback=callback, **sampling)
    finally:
        if bar is not None:
            bar.close()
    consistency = paper_single_prior_consistency()
    if out is not None:
        _write_runs(out, runs, args.samples)
    if args.json:
        print(
            json.dumps(
                {
                    "iterations": args.iterations,
                    "runs": [r.to_dict() for r in runs],
                    "paper_single_prior_consistency": consistency,
                }
            )
        )
        return 0
    print(_table(args, runs, consistency))
    return 0


def _write_runs(out: Path, runs: Sequence[Run], samples: int) -> None:
    """Each run's history (CSV) and theta (.npy), and a plot of each exact run with its sampled twin."""
    from ..paper.plotting import plot_history

    exact_runs = [r for r in runs if r.method == "exact"]
    for r in runs:
        stem = f"{r.setting}-{r.semantics}-{r.gradient}" + ("-sampled" if r.method == "sampled" else "")
        write_history(out / f"{stem}.csv", r.history)
        np.save(out / f"{stem}.npy", r.theta)
    for r in exact_runs:
        twin = next(
            (
                t
                for t in runs
                if t.method == "sampled"
                and (t.setting, t.semantics, t.gradient) == (r.setting, r.semantics, r.gradient)
            ),
            None,
        )
        plot_history(
            r.history,
            out / f"{r.setting}-{r.semantics}-{r.gradient}.png",
            reference=r.paper_figure(),
            title=f"{r.setting} goals, {r.semantics} semantics, {r.gradient} gradient",
            overlay=None if twin is None else (twin.history, f"sampled, M = {samples}"),
            best_objective=False,
        )


def _table(args: argparse.Namespace, runs: Sequence[Run], consistency: dict[str, Any]) -> str:
    """The final values of every run beside the paper's, and the consistency of the paper's figures."""
    lines = [
        f"exact final values after {args.iterations} iterations from theta = 0 (T = 5, K = 2, alpha = 1, step 0.5)"
        + (f"; sampled runs: M = {args.samples}, seed {args.seed}" if args.sampled else ""),
        f"{'setting':12} {'semantics':13} {'gradient':8} {'method':8} {'H bits':>7} {'paper':>6} {'P(W=1)':>7} "
        f"{'paper':>6} {'objective':>9} {'P nominal':>9} {'P adv.':>7} {'lin. gap':>9}",
    ]
    for r in runs:
        f, paper, priors = r.final, PAPER_FIGURES[r.setting], r.final["priors"]
        lines.append(
            f"{r.setting:12} {r.semantics:13} {r.gradient:8} {r.method:8} {_fmt(f['entropy_bits']):>7} "
            f"{_fmt(paper['entropy_bits']):>6} {_fmt(f['success_probability']):>7} "
            f"{_fmt(paper['success_probability']):>6} {f['objective']:9.4f} "
            f"{_fmt(priors['nominal_only']['success_probability']):>9} "
            f"{_fmt(priors['adversary_only']['success_probability']):>7} {linearity_gap(priors):9.1e}"
        )
    fig = PAPER_FIGURES["overlapping"]
    lines.append(
        f"\npaper's single-prior figures (overlapping): nominal-only {fig['nominal_only']}, adversary-only "
        f"{fig['adversary_only']}; by linearity in the prior they imply P = "
        f"{consistency['implied_success_probability']:.4f} under the 50/50 prior, but the paper reports "
        f"{fig['success_probability']}: {'consistent' if consistency['consistent'] else 'NOT consistent'}."
    )
    if args.out:
        lines.append(f"written: {args.out}/<setting>-<semantics>-<gradient>.csv|.npy|.png")
    return "\n".join(lines)
