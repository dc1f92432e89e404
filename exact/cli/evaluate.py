"""``exact-perception evaluate``: exact H, P and their gradients at one theta; with ``--exact``, in exact rational
arithmetic (P as a fraction, H to ``--digits`` digits; see :mod:`exact.engines.rational`)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from typing import TYPE_CHECKING

from ..engines.dispatch import evaluate
from ..engines.graph.budgets import BuildProjection, format_bytes
from ..engines.graph.build import project_compile
from ..engines.graph.forward import ValueEvaluation, ValueProjection, project_value_pass
from ..engines.options import EngineOptions
from ..engines.percall import beliefs_depend_on_theta
from ..engines.rational import (
    MAX_DIGITS,
    RATIONAL_MAX_NODES,
    RationalEvaluation,
    check_digits,
    decimal_digits,
    evaluate_rational,
)
from ..engines.result import Evaluation
from ..model.tables import decimal_fraction
from ..model.tabular import TabularController
from .bounded import add_bound_options, bound_given, run_bounded
from .engine_options import add_cluster_options, asked_for, cluster_options, engine_options, stopped_on_sigterm
from .options import Subparsers, UsageError, add_problem_options
from .output import Described, evaluation_table, problem_line, progress_bar, write_json
from .problems import Settings

if TYPE_CHECKING:
    from tqdm import tqdm

    from ..engines.distributed.graph import LayerReport


def register(sub: Subparsers) -> None:
    p = sub.add_parser("evaluate", help="exact H, P and their gradients at one theta")
    add_problem_options(p)
    p.add_argument(
        "--exact",
        action="store_true",
        help="exact rational arithmetic: P as a fraction, H to --digits digits, no gradients (needs "
        "rational model data and a theta whose rows are constant, e.g. the default 0; --max-nodes "
        "bounds its merged pass)",
    )
    p.add_argument(
        "--digits",
        type=int,
        default=30,
        help=f"with --exact: significant digits of H (default 30, at most {MAX_DIGITS:,})",
    )
    p.add_argument(
        "--no-gradient",
        action="store_true",
        help="values only, by a forward pass that keeps only the frontier (no graph, no gradients); "
        "a fixed policy (--policy) or a tabular controller uses it by itself",
    )
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="build only the first layers and print the projected nodes, peak memory (bytes) and CPU "
        "seconds of the compile and one evaluation",
    )
    add_cluster_options(p)
    add_bound_options(p)
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    s = Settings(args)
    if args.exact:
        if bound_given(args):
            raise UsageError(
                "--exact is the exact rational engine; --bound / --bound-width are the certified "
                "interval of the float engine (give one of them)"
            )
        return run_exact(args, s)
    if bound_given(args):
        return run_bounded(args, s)
    fixed = args.policy is not None or isinstance(s.controller, TabularController)
    values = args.no_gradient or (
        fixed
        and args.engine in (None, "merged")
        and not cluster_options(args)
        and not beliefs_depend_on_theta(s.controller, s.observer)
    )
    if args.dry_run:
        return run_dry(args, s, values)
    if values:
        return run_values(args, s)
    layers = s.problem.convention.decisions(s.horizon) - 1
    distributed = cluster_options(args)
    bar = progress_bar(
        layers, (distributed or args.engine == "merged") and not args.json and s.horizon >= 9, desc="layers"
    )
    try:
        with stopped_on_sigterm(bool(distributed)):
            result = evaluate(
                s.problem.product,
                s.controller,
                s.theta,
                s.horizon,
                alpha=s.alpha,
                entropy_unit=args.entropy_unit,
                engine=engine_options(
                    args,
                    observer=s.observer,
                    **distributed,
                    progress=_layer_progress(bar, bool(distributed)) if bar is not None else None,
                ),
            )
    finally:
        if bar is not None:
            bar.close()
    ev = asked_for(result, Evaluation)
    info = s.describe()
    return report(args, {**info, **ev.to_dict()}, evaluation_table(info, ev))


def run_dry(args: argparse.Namespace, s: Settings, values: bool) -> int:
    """``--dry-run``: the projection of the compile and one evaluation
    (:func:`exact.engines.graph.build.project_compile`), or of the value-only pass when that is what would run
    (:func:`exact.engines.graph.forward.project_value_pass`)."""
    projection: ValueProjection | BuildProjection
    if values:
        projection = project_value_pass(s.problem.product, s.controller, s.theta, s.horizon)
        stored, work = "", "the value-only pass"
    else:
        compiled = projection = project_compile(s.problem.product, s.controller, s.horizon)
        stored, work = f" ({format_bytes(compiled.graph_bytes)} of graph)", "compile and one evaluation"
    if args.json:
        print(json.dumps({**s.describe(), **projection.to_dict()}))
        return 0
    per_layer = ", ".join(f"{n:,}" for n in projection.nodes)
    print(
        "\n".join(
            [
                f"projected nodes   {projection.total_nodes:,} ({per_layer} per layer; "
                f"the first {projection.built} built)",
                f"projected peak    {format_bytes(projection.peak_bytes)} resident{stored}",
                f"projected CPU     {projection.seconds:.3g} s ({work})",
            ]
        )
    )
    return 0


def run_values(args: argparse.Namespace, s: Settings) -> int:
    """The value-only pass (``--no-gradient``, ``--policy``, a tabular controller): :func:`exact.engines.graph.forward.
    evaluate_values`."""
    if args.engine not in (None, "merged") or cluster_options(args):
        raise UsageError(
            "--no-gradient (and a fixed policy) runs the value-only pass; drop --engine and the cluster options"
        )
    result = evaluate(
        s.problem.product,
        s.controller,
        s.theta,
        s.horizon,
        alpha=s.alpha,
        entropy_unit=args.entropy_unit,
        gradient=False,
        engine=EngineOptions(observer=s.observer, max_memory=engine_options(args).max_memory),
    )
    ev = asked_for(result, ValueEvaluation)
    info = s.describe()
    return report(
        args,
        {**info, **ev.to_dict()},
        "\n".join(
            [
                problem_line(info),
                f"P(W_T = 1)     {ev.success_probability:.12g}",
                f"H(C | Y)       {ev.entropy_bits:.12g} bits",
                f"objective      {ev.objective:.12g}   (H in {args.entropy_unit} - alpha * P)",
                f"nodes          {ev.nodes:,} (value-only pass: no gradients)",
            ]
        ),
    )


def report(args: argparse.Namespace, payload: dict, table: str) -> int:
    """Write ``payload`` to ``--out``/evaluation.json when asked, print it as JSON (``--json``) or ``table``."""
    if args.out is not None:
        write_json(args.out / "evaluation.json", payload)
    print(json.dumps(payload) if args.json else table)
    return 0


def _layer_progress(bar: tqdm, distributed: bool) -> Callable[..., None]:
    """The progress callback: one step a layer; for the distributed engine, nodes per worker and bytes moved."""
    if not distributed:
        return lambda layer, nodes: bar.update(1)

    def report(layer: LayerReport) -> None:
        bar.set_postfix_str(
            f"nodes per worker {'/'.join(f'{n:,}' for n in layer.nodes)}, moved {layer.bytes / 2**20:.1f} MB"
        )
        bar.update(1)

    return report


def exact_payload(info: Described, ev: RationalEvaluation, digits: int) -> dict[str, object]:
    """The JSON object of ``evaluate --exact``: exact values as strings (``*_exact`` fractions, ``*_digits``
    decimals), their floats under the float engine's keys."""
    objective = ev.objective_value(digits)
    return {
        **info,
        "engine": "rational",
        "digits": digits,
        "alpha": float(ev.alpha),
        "entropy_unit": ev.entropy_unit,
        "success_probability_exact": str(ev.success_probability),
        "success_probability": float(ev.success_probability),
        "secret_probability_exact": str(ev.secret_probability),
        "secret_probability": float(ev.secret_probability),
        "total_probability_exact": str(ev.total_probability),
        "entropy_bits_digits": ev.entropy_digits(digits, "bits"),
        "entropy_bits": ev.entropy_bits,
        "entropy_nats_digits": ev.entropy_digits(digits, "nats"),
        "entropy_nats": ev.entropy_nats,
        "entropy_nats_expression": str(ev.entropy_expression("nats")),
        "objective_digits": decimal_digits(objective, digits),
        "objective": float(objective),
        "sequences": ev.sequences,
        "posterior_values": len(ev.posterior_law),
        "nodes": ev.nodes,
    }


def run_exact(args: argparse.Namespace, s: Settings) -> int:
    check_digits(args.digits)
    if beliefs_depend_on_theta(s.controller, s.observer):
        raise UsageError(
            "evaluate --exact handles the paper's setting only (observations and actions observed, a "
            "finite-state controller); the observer without actions or the state controller needs the "
            "float engines (drop --exact)"
        )
    controller = (
        s.controller
        if isinstance(s.controller, TabularController)
        else TabularController.from_softmax(s.controller, s.theta)
    )  # a --policy table is used as it is
    # alpha as the decimal it was written in (exact.model.tables.decimal_fraction)
    ev = evaluate_rational(
        s.problem.exact_product(),
        controller,
        s.horizon,
        alpha=decimal_fraction(s.alpha),
        entropy_unit=args.entropy_unit,
        max_nodes=RATIONAL_MAX_NODES if args.max_nodes is None else args.max_nodes,
    )
    info = s.describe()
    payload = exact_payload(info, ev, args.digits)
    return report(
        args,
        payload,
        "\n".join(
            [
                problem_line(info),
                f"settings       T = {info['horizon']}, K = {info['memory']}, uniform policy (theta rows constant), "
                f"alpha = {payload['alpha']:g}, exact rational arithmetic",
                f"P(W_T = 1)     {ev.success_probability}   (= {decimal_digits(ev.success_probability, args.digits)})",
                f"P(Z_T = 1)     {ev.secret_probability}",
                f"H(Z_T | Y)     {payload['entropy_bits_digits']} bits",
                f"               {payload['entropy_nats_digits']} nats",
                f"objective      {payload['objective_digits']}   (H in {args.entropy_unit} - alpha * P)",
                f"sequences      {ev.sequences}   (sum_y P(y) = {ev.total_probability} exactly)",
                f"closed form    H = sum_r c_r log r over {len(ev.log_coefficients())} rationals r "
                f"({len(ev.posterior_law)} posterior values); --json prints it",
            ]
        ),
    )
