"""``exact-perception export``: the product POMDP (observation-splitting encoding) or the DTMC a controller induces
on it, as a PRISM program or a DRN file (:mod:`model_export`; docs/storm.md)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path

from model_export import (
    InducedDTMC,
    SplitPOMDP,
    dtmc_drn,
    dtmc_prism,
    induced_dtmc,
    pomdp_drn,
    pomdp_prism,
    split_pomdp,
)
from model_export.checks import exact_inputs

from .options import Subparsers, add_arithmetic_option, add_problem_options
from .output import output_file
from .problems import Settings, rational_twin

WRITERS: dict[tuple[str, str], Callable[..., str]] = {
    ("dtmc", "prism"): dtmc_prism,
    ("dtmc", "drn"): dtmc_drn,
    ("pomdp", "prism"): pomdp_prism,
    ("pomdp", "drn"): pomdp_drn,
}


def register(sub: Subparsers) -> None:
    p = sub.add_parser(
        "export",
        conflict_handler="resolve",
        help="write the product POMDP or the induced DTMC as a PRISM program or a DRN file",
    )
    add_problem_options(p)
    p.add_argument("--format", choices=("prism", "drn"), required=True, help="PRISM program or Storm's DRN")
    p.add_argument(
        "--what",
        choices=("pomdp", "dtmc"),
        required=True,
        help="pomdp: the product POMDP with observations split into the state; dtmc: the chain the "
        "controller at --theta induces over --horizon",
    )
    add_arithmetic_option(p)
    p.add_argument(
        "--unroll",
        action="store_true",
        help="pomdp: add the step counter t = 0..--horizon and the label 'read' at t = T",
    )
    p.add_argument("--out", dest="out_file", type=Path, required=True, help="the file to write")
    p.set_defaults(handler=run, out=None)


def run(args: argparse.Namespace) -> int:
    s = Settings(args)
    controller = s.refuse_theta_dependent_beliefs("export")
    pr = s.problem
    twin, skipped = rational_twin(args, s)
    policy = None
    if twin is not None:
        given = controller if args.what == "dtmc" else None
        policy, twin, skipped = exact_inputs(twin, given, s.theta, arithmetic=args.arithmetic)
    exact = twin is not None
    exported: InducedDTMC | SplitPOMDP
    if args.what == "dtmc":
        # exact_inputs gives the exact policy of the controller when it gives the exact twin, and neither otherwise
        chain, theta = (policy, None) if policy is not None else (controller, s.theta)
        exported = induced_dtmc(pr.product, chain, theta, s.horizon, exact=exact)
    else:
        exported = split_pomdp(
            pr.product, pr.controller_actions, horizon=s.horizon if args.unroll else None, exact=exact
        )
    output_file(args.out_file).write_text(WRITERS[(args.what, args.format)](exported))
    payload = {
        **s.describe(),
        "what": args.what,
        "format": args.format,
        "file": str(args.out_file),
        "states": exported.n_states,
        "exact": exported.exact,
        "exact_skipped": skipped,
    }
    if args.json:
        print(json.dumps(payload))
    else:
        arithmetic = "exact rationals" if exported.exact else f"floats ({skipped})"
        print(f"wrote {args.out_file}: {args.what} with {exported.n_states} states, {args.format}, {arithmetic}")
    return 0
