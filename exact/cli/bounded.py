"""``--bound N`` and ``--bound-width W`` of ``evaluate`` and ``optimize``: the certified interval of
:mod:`exact.engines.bounds.compiled` (at most N nodes a layer; H between two bounds, P exact)."""

from __future__ import annotations

import argparse
import json

import numpy as np
from scipy.optimize import OptimizeResult

from ..engines.bounds.compiled import BoundedEvaluation
from ..engines.bounds.cut import CUT_RULES, DEFAULT_CUT_RULE
from ..engines.bounds.width import DEFAULT_START_BOUND, WidthSearch, bound_to_width
from ..engines.dispatch import check_bounded, evaluate
from ..engines.options import DEFAULT_SAMPLES, EngineOptions, SamplingOptions
from ..errors import InvalidArgument
from ..optimize.upper_bound import DEFAULT_BOUND_ROUNDS, minimize_upper_bound
from .engine_options import asked_for
from .options import UsageError
from .output import Described, problem_line, progress_bar, secret_lines, settings_line, write_json
from .problems import Settings


def add_bound_options(p: argparse.ArgumentParser, *, optimize: bool = False) -> None:
    """--bound N, --bound-rule and --bound-width W (evaluate) or --bound-rounds R (``optimize``)."""
    group = p.add_argument_group("certified interval beyond the exact reach (docs/bounds.md)")
    group.add_argument(
        "--bound",
        type=int,
        metavar="N",
        help="keep at most N nodes a layer and cut the rest: H(C|Y) between two certified bounds, "
        "P(W_T = 1) and P(C = c) exact",
    )
    group.add_argument(
        "--bound-rule",
        choices=CUT_RULES,
        help="which nodes to keep: width (the largest p_r (U_r - L_r), default) or mass (the heaviest)",
    )
    if optimize:
        group.add_argument(
            "--bound-rounds",
            type=int,
            metavar="R",
            help=f"descents, each on a graph cut where the last ended (default {DEFAULT_BOUND_ROUNDS})",
        )
    else:
        group.add_argument(
            "--bound-width",
            type=float,
            metavar="W",
            help=f"grow N (from --bound, default {DEFAULT_START_BOUND:,}) until upper - lower <= W "
            f"(in --entropy-unit) or the memory budget is reached",
        )


def bound_given(args: argparse.Namespace) -> bool:
    """Whether a --bound option was given (--bound-rule alone is refused: it needs --bound)."""
    given = args.bound is not None or getattr(args, "bound_width", None) is not None
    for name in ("bound_rule", "bound_rounds"):
        if getattr(args, name, None) is not None and not given:
            raise UsageError(
                f"--{name.replace('_', '-')} needs --bound N"
                + ("" if name == "bound_rounds" else " (or --bound-width W)")
            )
    return given


def checked_bound(args: argparse.Namespace, s: Settings) -> None:
    """Refuse what the interval does not support, by name."""
    if args.bound is not None and args.bound < 1:
        raise UsageError(f"--bound must be a whole number >= 1; got {args.bound}")
    width = getattr(args, "bound_width", None)
    if width is not None and not width > 0:
        raise UsageError(f"--bound-width must be positive; got {width}")
    try:
        check_bounded(EngineOptions(observer=s.observer), s.controller)  # first: the engine defaults to per-call there
    except InvalidArgument as err:
        raise UsageError(str(err)) from None
    if args.engine not in ("merged", None):
        raise UsageError(f"--bound is built on the merged engine's graph; --engine is {args.engine}")


def run_bounded(args: argparse.Namespace, s: Settings) -> int:
    """``evaluate --bound N`` / ``--bound-width W``."""
    checked_bound(args, s)
    rule = args.bound_rule or DEFAULT_CUT_RULE
    budget = None if args.force else ("auto" if args.max_memory is None else args.max_memory)
    steps = None
    if args.bound_width is not None:
        steps = _to_width(args, s, rule, budget)
        ev = steps.evaluation
    else:
        layers = s.problem.convention.decisions(s.horizon) - 1
        bar = progress_bar(layers, not args.json and s.horizon >= 9, desc="layers")
        try:
            result = evaluate(
                s.problem.product,
                s.controller,
                s.theta,
                s.horizon,
                alpha=s.alpha,
                entropy_unit=args.entropy_unit,
                engine=EngineOptions(
                    observer=s.observer,
                    bound=args.bound,
                    bound_rule=rule,
                    max_memory=budget,
                    progress=(lambda layer, nodes: bar.update(1)) if bar else None,
                ),
            )
        finally:
            if bar is not None:
                bar.close()
        ev = asked_for(result, BoundedEvaluation)
    info = s.describe()
    payload = {**info, **ev.to_dict()}
    if steps is not None:
        payload.update(
            bound_width=args.bound_width,
            width_reached=steps.reached,
            width_steps=list(steps.steps),
            width_stopped=steps.stopped,
        )
    if args.out is not None:
        write_json(args.out / "evaluation.json", payload)
    print(json.dumps(payload) if args.json else bounded_table(info, ev, steps))
    return 0


def _to_width(args: argparse.Namespace, s: Settings, rule: str, budget: int | str | None) -> WidthSearch:
    """``--bound-width W``: N grown from --bound until the interval is at most W wide, with a progress bar."""
    bar = progress_bar(None, not args.json, desc="bound")

    def report(step: dict) -> None:
        if bar is not None:
            bar.set_postfix_str(f"N = {step['bound']:,}, width {step['width']:.3g}")
            bar.update(1)

    try:
        found = bound_to_width(
            s.problem.product,
            s.controller,
            s.theta,
            s.horizon,
            args.bound_width,
            start=args.bound or DEFAULT_START_BOUND,
            rule=rule,
            alpha=s.alpha,
            entropy_unit=args.entropy_unit,
            max_memory=budget,
            report=report,
        )
    finally:
        if bar is not None:
            bar.close()
    return found


def bounded_table(info: Described, ev: BoundedEvaluation, steps: WidthSearch | None = None) -> str:
    """The interval, the exact probabilities and what was cut, as lines of text."""
    secret, classes = secret_lines(ev)
    cut = (
        "nothing cut: the interval is the exact value"
        if ev.exact
        else (
            f"{ev.cut_nodes:,} nodes cut (residual mass {ev.residual_mass:.3g}), {ev.nodes:,} kept, at most "
            f"{ev.kept_per_layer:,} a layer (rule {ev.rule})"
        )
    )
    lines = [
        problem_line(info),
        settings_line(info, ev.alpha) + f", --bound {ev.bound:,}",
        f"H({secret} | Y)".ljust(14) + f" in [{ev.entropy_bits_lower:.12f}, {ev.entropy_bits_upper:.12f}] bits"
        f"   (width {ev.entropy_bits_upper - ev.entropy_bits_lower:.3g})",
        f"               in [{ev.entropy_nats_lower:.12f}, {ev.entropy_nats_upper:.12f}] nats",
        f"P(W_T = 1)     {ev.success_probability:.12f}   (exact)",
        *classes,
        f"objective      in [{ev.objective_lower:.12f}, {ev.objective_upper:.12f}]   (H in {ev.entropy_unit} - "
        f"alpha * P)",
        f"cut            {cut}",
    ]
    if steps is not None:
        tries = ", ".join(f"N = {st['bound']:,}: {st['width']:.3g} ({st['seconds']:.1f} s)" for st in steps.steps)
        lines.append(
            f"--bound-width  {'reached' if steps.reached else 'not reached'}: {tries}"
            + (f"; stopped: {steps.stopped}" if steps.stopped else "")
        )
    return "\n".join(lines)


def run_bounded_optimize(args: argparse.Namespace, s: Settings) -> int:
    """``optimize --bound N``: L-BFGS-B on the exact gradient of the certified upper bound of H - alpha P (one
    bounded graph, its cut chosen at theta_0), then the final theta's interval and a plain sampled estimate."""
    options, seed = _optimize_options(args, s)
    samples = DEFAULT_SAMPLES if args.samples is None else args.samples
    bar = progress_bar(options.get("maxiter"), not (args.json or args.no_progress))
    callback = (lambda r: bar.update(1)) if bar is not None else None
    try:
        result = minimize_upper_bound(
            s.problem.product,
            s.controller,
            s.horizon,
            EngineOptions(
                bound=args.bound,
                bound_rule=args.bound_rule or DEFAULT_CUT_RULE,
                max_memory=None if args.force else ("auto" if args.max_memory is None else args.max_memory),
            ),
            theta0=s.theta,
            alpha=s.alpha,
            entropy_unit=args.entropy_unit,
            options=options,
            callback=callback,
            sampling=SamplingOptions(samples=samples, rng=seed) if samples else None,
            rounds=DEFAULT_BOUND_ROUNDS if args.bound_rounds is None else args.bound_rounds,
        )
    finally:
        if bar is not None:
            bar.close()
    payload = _optimize_payload(s, options, seed, result)
    if args.out is not None:
        write_json(args.out / "result.json", payload)
        np.save(args.out / "theta.npy", result.x)
    if args.json:
        print(json.dumps(payload))
        return 0
    ev, sampled = result.evaluation, result.sampled
    info = s.describe()
    print(bounded_table(info, ev))
    print(
        f"L-BFGS-B       {result.nit} iterations, {result.nfev} evaluations of the upper bound in {result.rounds} "
        f"round(s), each cut where the last ended (the first at theta_0): "
        f"{'success' if result.success else 'no success'}: {result.message}"
    )
    if sampled is not None:
        print(
            f"sampled        H = {sampled.entropy_bits:.6f} +- {sampled.entropy_bits_se:.6f} bits, objective "
            f"{sampled.objective:.6f} +- {sampled.objective_se:.6f} (M = {sampled.samples:,}, seed {seed}, +- 1 "
            f"standard error)"
        )
    if args.out is not None:
        print(f"written        {args.out}/result.json, theta.npy")
    return 0


def _optimize_options(args: argparse.Namespace, s: Settings) -> tuple[dict[str, float], int]:
    """The descent's options (``maxiter``, ``gtol``) and seed; what ``optimize --bound`` does not do is refused."""
    checked_bound(args, s)
    if (
        args.gradient != "exact"
        or args.method not in (None, "L-BFGS-B")
        or args.starts not in (None, 1)
        or args.step is not None
    ):
        raise UsageError(
            "optimize --bound minimises the certified upper bound by L-BFGS-B on its exact gradient, "
            "from one start (drop --gradient sampled, --method, --starts and --step)"
        )
    if args.samples is not None and args.samples < 0:
        raise UsageError(f"--samples must be a whole number >= 0; got {args.samples}")
    if args.bound_rounds is not None and args.bound_rounds < 1:
        raise UsageError(f"--bound-rounds must be a whole number >= 1; got {args.bound_rounds}")
    options = {} if args.iterations is None else {"maxiter": args.iterations}
    if args.gtol is not None:
        options["gtol"] = args.gtol
    seed = 0 if args.seed is None else args.seed
    if seed < 0:
        raise UsageError(f"--seed must be a whole number >= 0; got {seed}")
    return options, seed


def _optimize_payload(s: Settings, options: dict[str, float], seed: int, result: OptimizeResult) -> dict[str, object]:
    """The JSON object of ``optimize --bound``: the settings, the final interval, the descent and the sampled
    estimate."""
    ev, sampled = result.evaluation, result.sampled
    return {
        **s.describe(),
        **ev.to_dict(),
        "method": "L-BFGS-B",
        "options": options,
        "iterations": int(result.nit),
        "evaluations": int(result.nfev),
        "success": bool(result.success),
        "message": str(result.message),
        "descent_objective_upper": float(result.fun),
        "rounds": result.rounds,
        "seed": seed,
        "history": result.history,
        "sampled": None if sampled is None else sampled.to_dict(),
    }
