"""``exact-perception crosscheck``: Storm's P(W_T=1) and P(Z_T=1) against ours, and Storm's bounds on P(W_T=1)
(:func:`model_export.crosscheck`; docs/storm.md). Exit status 1 when a comparison fails."""

from __future__ import annotations

import argparse
import dataclasses
import json

from model_export import crosscheck
from model_export.checks import CrossCheck
from model_export.storm import FORMATS

from .engine_options import engine_options
from .options import Subparsers, add_arithmetic_option, add_problem_options
from .output import Described, problem_line, write_json
from .problems import Settings, rational_twin


def register(sub: Subparsers) -> None:
    p = sub.add_parser("crosscheck", help="Storm's P(W_T=1) and P(Z_T=1) against ours, and Storm's bounds")
    add_problem_options(p)
    add_arithmetic_option(p)
    p.add_argument("--format", choices=FORMATS + ("both",), default="both", help="exports Storm reads (default both)")
    p.add_argument("--no-bounds", action="store_true", help="skip Storm's bounds on P(W_T=1)")
    p.add_argument("--no-belief", action="store_true", help="bounds without Storm's belief unfolding")
    p.set_defaults(handler=run)


def table(info: Described, result: CrossCheck) -> str:
    """The comparisons, the bounds and the verdict, as lines of text."""
    lines = [
        problem_line(info),
        f"settings       T = {info['horizon']}, K = {info['memory']}, theta shape {tuple(info['parameter_shape'])}; "
        f"induced DTMC: {result.dtmc_states} states",
        f"exact checks   {'yes' if result.exact else f'no: {result.exact_skipped}'}",
    ]
    for c in result.comparisons:
        ok = "ok" if c.agrees else "DISAGREES"
        lines.append(
            f"{c.quantity:<15}{float(c.ours):.17g} ({c.source})  {c.relation}  {float(c.judge):.17g} "
            f"({c.judge_source})   difference {float(c.difference):.3g}   {ok}"
        )
    if result.bounds is not None:
        b = result.bounds
        belief = (
            "belief unfolding incomplete"
            if b.observation_based is None
            else f"{float(b.observation_based):.12g} (best observation-based policy, {b.belief_states} beliefs)"
        )
        lines.append(
            f"bounds         P(W_T=1) = {result.success_probability:.12g} <= {belief} <= "
            f"{float(b.fully_observable):.12g} (fully observable MDP)"
        )
    failed = sum(not c.agrees for c in result.comparisons)
    lines.append(
        f"verdict        {'all' if not failed else failed} of {len(result.comparisons)} comparisons "
        f"{'agree' if not failed else 'DISAGREE'}"
    )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    s = Settings(args)
    controller = s.refuse_theta_dependent_beliefs("crosscheck")
    pr = s.problem
    twin, skipped = rational_twin(args, s)
    formats = FORMATS if args.format == "both" else (args.format,)
    result = crosscheck(
        pr.product,
        controller,
        s.theta,
        s.horizon,
        arithmetic=args.arithmetic if twin is not None else "float",
        formats=formats,
        bounds=not args.no_bounds,
        belief=not args.no_belief,
        engine=engine_options(args),
    )
    if twin is None:
        result = dataclasses.replace(result, exact_skipped=skipped)
    info = s.describe()
    payload = {**info, **result.to_dict()}
    if args.out is not None:
        write_json(args.out / "crosscheck.json", payload)
    print(json.dumps(payload) if args.json else table(info, result))
    return 0 if result.agrees else 1
