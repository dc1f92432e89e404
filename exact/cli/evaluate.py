"""``exact-perception evaluate``: exact H, P and their gradients at one theta."""

from __future__ import annotations

import json

from ..enumeration import evaluate
from .common import Settings, add_problem_options, evaluation_table, write_json


def register(sub) -> None:
    p = sub.add_parser("evaluate", help="exact H, P and their gradients at one theta")
    add_problem_options(p)
    p.set_defaults(handler=run)


def run(args) -> int:
    s = Settings(args)
    ev = evaluate(s.problem.product, s.controller, s.theta, s.horizon, convention=s.problem.convention,
                  alpha=s.alpha, entropy_unit=args.entropy_unit, max_sequences=args.max_sequences)
    info = s.describe()
    payload = {**info, **ev.to_dict()}
    if args.out is not None:
        write_json(args.out / "evaluation.json", payload)
    print(json.dumps(payload) if args.json else evaluation_table(info, ev))
    return 0
