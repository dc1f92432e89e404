"""``exact-perception evaluate``: exact H, P and their gradients at one theta."""

from __future__ import annotations

import json

from ..engines import evaluate
from .common import Settings, add_problem_options, engine_options, evaluation_table, progress_bar, write_json


def register(sub) -> None:
    p = sub.add_parser("evaluate", help="exact H, P and their gradients at one theta")
    add_problem_options(p)
    p.set_defaults(handler=run)


def run(args) -> int:
    s = Settings(args)
    layers = s.problem.convention.decisions(s.horizon) - 1
    bar = progress_bar(layers, args.engine == "merged" and not args.json and s.horizon >= 9, desc="layers")
    try:
        ev = evaluate(s.problem.product, s.controller, s.theta, s.horizon, convention=s.problem.convention,
                      alpha=s.alpha, entropy_unit=args.entropy_unit, **engine_options(args),
                      progress=(lambda layer, nodes: bar.update(1)) if bar is not None else None)
    finally:
        if bar is not None:
            bar.close()
    info = s.describe()
    payload = {**info, **ev.to_dict()}
    if args.out is not None:
        write_json(args.out / "evaluation.json", payload)
    print(json.dumps(payload) if args.json else evaluation_table(info, ev))
    return 0
