"""The problem of a command: a built-in example, a JSON model file or a model of another tool, with LTLf formulas in
place of its DFA, and the :class:`Settings` resolved from the options and the problem's defaults."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from typing import cast

from .._validation import real_number
from ..engines.options import DEFAULT_ENGINE
from ..engines.percall import beliefs_depend_on_theta
from ..errors import InvalidModel
from ..examples import load_example
from ..logic.ltlf import task_secret_dfa
from ..model.controllers import SoftmaxController
from ..model.problem import Problem
from ..model.product import ProductPOMDP, build_product
from ..model.tabular import TabularController
from ..model.time import TimeConvention
from .options import UsageError, input_file, theta_from_args
from .output import Described, output_directory


def _labels(args: argparse.Namespace) -> dict:
    out = {}
    for item in args.label:
        name, sep, expression = item.partition("=")
        if not sep or not name.strip() or not expression.strip():
            raise UsageError(f"--label {item!r}: write NAME=EXPR")
        out[name.strip()] = expression.strip()
    return out


def imported_problem(path: Path, kind: str, args: argparse.Namespace) -> Problem:
    """The problem of a model of another tool (``kind``: prism, drn, pomdp or jani) with the --task, --secret,
    --constants and --label arguments."""
    if args.task is None:
        raise UsageError(
            f"--{'prism' if kind == 'prism' else kind} needs --task (an LTLf formula over the model's "
            f"labels and --label propositions)"
        )
    if not path.exists():
        raise UsageError(f"no such file {str(path)!r}")
    labels = _labels(args)
    if kind == "pomdp":
        from ..io.cassandra import load_cassandra

        if args.constants:
            raise UsageError("--constants applies to PRISM programs only")
        states = {name: [s.strip() for s in value.split(",")] for name, value in labels.items()}
        return load_cassandra(path, task=args.task, secret=args.secret, labels=states)
    from ..io.storm import from_drn, from_jani, from_prism

    if kind == "jani":
        return from_jani(path)  # refuses, naming why
    if kind == "drn":
        if args.constants or labels:
            raise UsageError("--constants and --label apply to PRISM programs (a DRN file has no variables)")
        return from_drn(path, task=args.task, secret=args.secret)
    return from_prism(path, task=args.task, secret=args.secret, constants=args.constants, labels=labels)


def problem_from_args(args: argparse.Namespace) -> Problem:
    sources = [name for name in ("model", "prism", "pomdp") if getattr(args, name, None) is not None]
    if len(sources) > 1:
        raise UsageError(f"give one of --model, --prism, --pomdp (got {', '.join('--' + n for n in sources)})")
    if sources and sources[0] != "model":
        if args.example or args.goals or args.semantics:
            raise UsageError(f"--{sources[0]} cannot be combined with --example, --goals or --semantics")
        return imported_problem(getattr(args, sources[0]), sources[0], args)
    if args.constants or args.label:
        raise UsageError("--constants and --label go with --prism or --pomdp")
    if args.model is not None:
        if args.example or args.goals or args.semantics:
            raise UsageError("--model cannot be combined with --example, --goals or --semantics")
        from ..io.model_file import load_problem

        problem = load_problem(args.model)
    else:
        name = args.example or "uav-ground-robot"
        if name == "uav-ground-robot":
            problem = load_example(name, goals=args.goals or "overlapping", semantics=args.semantics or "paper")
        elif args.goals or args.semantics:
            raise UsageError(f"--goals and --semantics are options of the uav-ground-robot example, not {name}")
        else:
            problem = load_example(name)
    if args.task is None and args.secret is None:
        return problem
    if args.semantics == "authors-code":
        raise UsageError(
            "--task needs --semantics paper: the authors-code product is built for the states of the "
            "Fig. 2 DFA (docs/conventions.md)"
        )
    return with_formulas(problem, args.task, args.secret)


def with_formulas(problem: Problem, task: str | None, secret: str | None) -> Problem:
    """``problem`` with its DFA replaced by the minimal DFA of the LTLf ``task`` and ``secret``
    (:func:`exact.logic.ltlf.task_secret_dfa` over the model's AP), and the product rebuilt (paper, Definition 4)."""
    if task is None:
        raise UsageError("--secret needs --task (the task formula whose DFA it joins)")
    if problem.model is None:
        raise UsageError(f"--task needs the labeled POMDP of the problem; {problem.name} does not keep one")
    dfa = task_secret_dfa(task, secret, problem.model.propositions)
    described = f"task {task}" + (f", secret {secret}" if secret is not None else "")
    product = build_product(problem.model, dfa, convention=problem.convention)  # the problem keeps its convention
    return replace(
        problem,
        name=f"{problem.name} [{described}]",
        product=product,
        dfa=dfa,
        description=f"{problem.description} ({described})".strip(),
    )


class Settings:
    """The problem and the settings resolved from the arguments and the problem's defaults."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.problem = problem_from_args(args)
        self.args_policy = args.policy
        pr = self.problem
        self.horizon = TimeConvention(pr.convention).check_horizon(pr.horizon if args.horizon is None else args.horizon)
        self.memory = pr.memory if args.memory is None else args.memory
        self.alpha = real_number(pr.alpha if args.alpha is None else args.alpha, "alpha")
        self.observer = args.observer or pr.observer
        if args.controller is not None:
            pr = self.problem = replace(pr, controller_reads=args.controller)
        self.controller: SoftmaxController | TabularController = pr.controller(self.memory)
        if args.policy is not None:
            if args.theta is not None:
                raise UsageError("--policy is a fixed policy: it replaces --theta (give one of them)")
            from ..io.policy_file import load_policy

            self.controller = load_policy(input_file(args.policy, "--policy"), self.controller, pr)
        self.theta = theta_from_args(args, self.controller.parameter_shape)
        if args.engine is None:
            args.engine = "per-call" if beliefs_depend_on_theta(self.controller, self.observer) else DEFAULT_ENGINE
        if args.out is not None:
            output_directory(args.out)

    def refuse_theta_dependent_beliefs(self, command: str) -> SoftmaxController:
        """Refuse (UsageError) an observer without actions, a state controller or ``--policy`` in a command that
        only handles the paper's setting, rather than ignore it; the controller, the problem's softmax one."""
        if beliefs_depend_on_theta(self.controller, self.observer) or self.args_policy is not None:
            what = (
                "--policy"
                if self.args_policy is not None
                else ("the observer without actions" if self.observer == "observations" else "the state controller")
            )
            raise UsageError(
                f"{command} handles the paper's setting only (observations and actions observed, a "
                f"last-K controller); {what} needs evaluate or optimize"
            )
        # without --policy (refused above) the controller is the problem's own, Problem.controller's softmax one
        return cast(SoftmaxController, self.controller)

    def describe(self) -> Described:
        """The settings, for the tables and the JSON objects."""
        return {
            "problem": self.problem.name,
            "product_states": self.problem.product.n_states,
            "convention": self.problem.convention.value,
            "horizon": self.horizon,
            "memory": self.memory,
            "parameter_shape": list(self.controller.parameter_shape),
            "observer": self.observer,
            "controller": self.problem.controller_reads,
            "policy": None if self.args_policy is None else str(self.args_policy),
        }


def rational_twin(args: argparse.Namespace, s: Settings) -> tuple[ProductPOMDP | None, str | None]:
    """``(product, reason)``: the problem's product when it carries its exact numbers (the model file's fractions,
    or the example's; :meth:`exact.model.problem.Problem.exact_product`), or None and why not (float arithmetic;
    under 'auto', numbers that are not exact). Under 'exact' the error is raised."""
    if args.arithmetic == "float":
        return None, "float arithmetic was asked for"
    try:
        return s.problem.exact_product(), None
    except InvalidModel as err:
        if args.arithmetic == "exact":
            raise
        return None, str(err)
