"""Options and helpers shared by the subcommands: choosing the problem, reading theta, tables, files, progress."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import stat
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from .._validation import parameter_array, real_number, shown
from ..engines.graph.compiled import DEFAULT_MAX_NODES
from ..engines.options import DEFAULT_ENGINE, ENGINES, EngineOptions
from ..engines.percall import OBSERVERS, beliefs_depend_on_theta
from ..engines.rational import RATIONAL_MAX_NODES
from ..engines.result import Evaluation
from ..engines.tree import DEFAULT_MAX_SEQUENCES
from ..errors import ExactError
from ..examples import EXAMPLES, load_example
from ..examples.uav_ground_robot import GOALS, SEMANTICS
from ..logic.ltlf import task_secret_dfa
from ..model.problem import Problem
from ..model.product import build_product
from ..model.secret import BINARY_CLASSES
from ..model.time import TimeConvention


class UsageError(ExactError):
    """A command-line argument is wrong."""


def add_problem_options(p: argparse.ArgumentParser) -> None:
    """--example/--goals/--semantics or --model, optionally --task/--secret, and the controller and objective
    settings."""
    src = p.add_argument_group("problem (a built-in example, or a JSON model file)")
    src.add_argument("--example", choices=sorted(EXAMPLES), help="built-in example (default: uav-ground-robot)")
    src.add_argument("--goals", choices=sorted(GOALS), help="example goal setting (default: overlapping)")
    src.add_argument("--semantics", choices=SEMANTICS, help="example semantics (default: paper)")
    src.add_argument("--model", type=Path, help="JSON model file (docs/model-format.md)")
    add_import_options(src)
    src.add_argument(
        "--task",
        metavar="FORMULA",
        help="LTLf task formula in place of the problem's DFA (docs/ltlf.md), e.g. '(!tau -> F a) & "
        "(tau -> F p)'; with the example, paper semantics only",
    )
    src.add_argument("--secret", metavar="FORMULA", help="LTLf secret formula (with --task), e.g. 'tau'")
    p.add_argument("--horizon", type=int, help="horizon T (default: the problem's, 5 for the example)")
    p.add_argument("--memory", type=int, help="controller memory K (last K observations; default 2)")
    p.add_argument("--alpha", type=float, help="weight of P(W_T=1) in the objective (default 1)")
    p.add_argument("--entropy-unit", choices=("bits", "nats"), default="bits", help="unit of H in the objective")
    p.add_argument("--theta", type=Path, help="parameter array (.npy or .json nested list); default 0 (uniform)")
    p.add_argument(
        "--engine",
        choices=ENGINES,
        help="exact engine: merged prefixes (default, fast), the tree of sequences (the oracle), or "
        "per-call / per-call-tree (recomputed at each theta; the default, and the only ones, where "
        "the observer's beliefs depend on theta: --observer observations, --controller state)",
    )
    p.add_argument(
        "--observer",
        choices=OBSERVERS,
        help="what the observer sees (default: the problem's, observations+actions as in the paper)",
    )
    p.add_argument(
        "--controller",
        choices=("observations", "state"),
        help="the controller: the last K observations (softmax), or a softmax policy on the product "
        "state (default: the problem's)",
    )
    p.add_argument(
        "--policy",
        type=Path,
        metavar="FILE.json",
        help='a fixed policy by names, {"memory or state name": {"action": probability}} '
        "(docs/model-format.md); replaces --theta",
    )
    p.add_argument(
        "--max-sequences",
        type=int,
        default=DEFAULT_MAX_SEQUENCES,
        help=f"tree engine: refuse enumerations larger than this (default {DEFAULT_MAX_SEQUENCES:,})",
    )
    p.add_argument(
        "--max-nodes",
        type=int,
        help=f"merged engine: refuse graphs larger than this (default {DEFAULT_MAX_NODES:,}; "
        f"{RATIONAL_MAX_NODES:,} for the rational engine of evaluate --exact)",
    )
    p.add_argument(
        "--max-memory",
        type=memory_size,
        metavar="SIZE",
        help="merged engine: refuse graphs projected to need more memory than this, e.g. 8GB or 500MB "
        "(default: half the memory available when the build starts)",
    )
    p.add_argument(
        "--force", action="store_true", help="lift the size budgets (--max-nodes, --max-memory, --max-sequences)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.add_argument("--out", type=Path, help="directory to write results into")


def add_import_options(group, *, sources: bool = True) -> None:
    """--prism / --pomdp (a model of another tool, docs/real-models.md; with ``sources``) and --constants, --label."""
    if sources:
        group.add_argument(
            "--prism", type=Path, metavar="FILE", help="PRISM POMDP, read through stormpy (needs --task)"
        )
        group.add_argument("--pomdp", type=Path, metavar="FILE", help="Cassandra .pomdp file (needs --task)")
    group.add_argument("--constants", metavar="N=3,...", help="values of the PRISM program's undefined constants")
    group.add_argument(
        "--label",
        action="append",
        default=[],
        metavar="NAME=EXPR",
        help="a proposition: a PRISM expression over the state variables, or for .pomdp a "
        "comma-separated list of states (repeatable)",
    )


def _labels(args) -> dict:
    out = {}
    for item in args.label:
        name, sep, expression = item.partition("=")
        if not sep or not name.strip() or not expression.strip():
            raise UsageError(f"--label {item!r}: write NAME=EXPR")
        out[name.strip()] = expression.strip()
    return out


def imported_problem(path: Path, kind: str, args) -> Problem:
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


def problem_from_args(args) -> Problem:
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

    def __init__(self, args):
        self.problem = problem_from_args(args)
        self.args_policy = args.policy
        pr = self.problem
        self.horizon = TimeConvention(pr.convention).check_horizon(pr.horizon if args.horizon is None else args.horizon)
        self.memory = pr.memory if args.memory is None else args.memory
        self.alpha = real_number(pr.alpha if args.alpha is None else args.alpha, "alpha")
        self.observer = args.observer or pr.observer
        if args.controller is not None:
            pr = self.problem = replace(pr, controller_reads=args.controller)
        self.controller = pr.controller(self.memory)
        if args.policy is not None:
            if args.theta is not None:
                raise UsageError("--policy is a fixed policy: it replaces --theta (give one of them)")
            from ..io.model_file import load_policy

            self.controller = load_policy(input_file(args.policy, "--policy"), self.controller, pr)
        self.theta = theta_from_args(args, self.controller.parameter_shape)
        if args.engine is None:
            args.engine = "per-call" if beliefs_depend_on_theta(self.controller, self.observer) else DEFAULT_ENGINE
        if args.out is not None:
            output_directory(args.out)

    def refuse_theta_dependent_beliefs(self, command: str) -> None:
        """Refuse (UsageError) an observer without actions or a state controller in a command that only handles
        the paper's setting, rather than ignore it."""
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

    def describe(self) -> dict:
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


def input_file(path: Path, option: str) -> Path:
    """``path`` checked to be a regular file (not missing, a directory or a FIFO, which would block the read)."""
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise UsageError(f"{option}: no such file {str(path)!r}") from None
    except OSError as err:
        raise UsageError(f"{option}: cannot read {str(path)!r} ({err.strerror or err})") from None
    if not stat.S_ISREG(mode):
        raise UsageError(f"{option}: {str(path)!r} is not a regular file")
    return path


def output_directory(path: Path, option: str = "--out") -> Path:
    """``path`` as a directory to write into, created (with its parents) if missing; an existing file, a path
    under a file or an unwritable place is refused naming ``option``."""
    if path.exists() and not path.is_dir():
        raise UsageError(f"{option}: {str(path)!r} exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UsageError(f"{option}: cannot create the directory {str(path)!r} ({err.strerror or err})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise UsageError(f"{option}: the directory {str(path)!r} is not writable")
    return path


def output_file(path: Path, option: str = "--out") -> Path:
    """``path`` as a file to (over)write: not a directory, its folder created if missing and writable."""
    if path.is_dir():
        raise UsageError(f"{option}: {str(path)!r} is a directory; give the file to write")
    if path.exists() and not os.access(path, os.W_OK):
        raise UsageError(f"{option}: the file {str(path)!r} is not writable")
    output_directory(path.parent, option)
    return path


def theta_from_args(args, shape) -> np.ndarray:
    if args.theta is None:
        return np.zeros(shape)
    path = input_file(args.theta, "--theta")
    try:
        raw = np.load(path, allow_pickle=False) if path.suffix == ".npy" else json.loads(path.read_text())
    except (ValueError, OSError, EOFError, RecursionError, UnicodeDecodeError) as err:
        reason = "nested too deeply" if isinstance(err, RecursionError) else shown(str(err))
        raise UsageError(f"--theta: cannot read {str(path)!r} as .npy or a JSON nested list ({reason})") from None
    theta = parameter_array(raw, "theta")
    if theta.shape != tuple(shape):
        raise UsageError(f"--theta: {str(path)!r} has shape {theta.shape}; this controller needs {tuple(shape)}")
    return theta


def memory_size(text: str) -> int:
    """``--max-memory``: a number of bytes, optionally with a unit KB, MB, GB or TB (powers of 1024)."""
    units = {"TB": 2**40, "GB": 2**30, "MB": 2**20, "KB": 2**10, "B": 1}
    raw = text.strip().upper()
    unit = next((u for u in units if raw.endswith(u)), "B")
    try:
        value = float(raw[: len(raw) - len(unit)] if raw.endswith(unit) else raw)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a size such as 8GB, 500MB or 1000000; got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"the size must be positive; got {text!r}")
    return int(value * units[unit])


def graph_budgets(args) -> dict:
    """The compiled graph's budgets (``max_nodes``, ``max_memory``), as keyword arguments of
    :func:`exact.engines.graph.compiled.compile_graph` and of what builds one."""
    options = engine_options(args)
    return {"max_nodes": options.max_nodes, "max_memory": options.max_memory}


def add_cluster_options(p: argparse.ArgumentParser) -> None:
    """--workers / --address, the cluster of ``--engine distributed``."""
    cluster = p.add_argument_group("distributed engine (--engine distributed; needs the [distributed] extra)")
    cluster.add_argument(
        "--workers", type=int, help="a local Ray cluster of N worker processes, started and stopped by the command"
    )
    cluster.add_argument("--address", metavar="HOST:PORT", help="an existing Ray cluster (ray start --head ...)")


def cluster_options(args) -> dict:
    """--workers / --address as keywords of :func:`exact.engines.dispatch.evaluate` (empty for the other engines)."""
    given = [f"--{name}" for name in ("workers", "address") if getattr(args, name) is not None]
    if args.engine != "distributed":
        if given:
            raise UsageError(f"{' and '.join(given)} {'go' if len(given) > 1 else 'goes'} with --engine distributed")
        return {}
    if len(given) != 1:
        raise UsageError("--engine distributed needs one of --workers N (a local cluster) or --address HOST:PORT")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be a whole number >= 1; got {args.workers}")
    return {"workers": args.workers, "address": args.address}


@contextlib.contextmanager
def stopped_on_sigterm(active: bool):
    """While ``active``: SIGTERM raises KeyboardInterrupt, so that a local cluster is stopped on the way out."""
    if not active:
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def engine_options(args, **more) -> EngineOptions:
    """The engine and its budgets as :class:`~exact.engines.options.EngineOptions` (the engine as :class:`Settings`
    resolved it: ``--engine``, or the default for the problem's observer and controller), with the fields ``more``."""
    if args.force:
        return EngineOptions(engine=args.engine, max_sequences=None, max_nodes=None, max_memory=None, **more)
    max_nodes = DEFAULT_MAX_NODES if args.max_nodes is None else args.max_nodes
    max_memory = "auto" if args.max_memory is None else args.max_memory
    return EngineOptions(
        engine=args.engine, max_sequences=args.max_sequences, max_nodes=max_nodes, max_memory=max_memory, **more
    )


def near_one(total: float) -> str:
    """``total`` (a sum of probabilities, 1 up to rounding) as ``1``, ``1 + 2.2e-16`` or ``1 - 2.2e-16``."""
    deviation = total - 1.0
    if deviation == 0:
        return "1"
    return f"1 {'+' if deviation > 0 else '-'} {abs(deviation):.2g}"


def evaluation_table(info: dict, ev: Evaluation) -> str:
    binary = ev.class_names in ((), BINARY_CLASSES)
    secret = "Z_T" if binary else "C"
    classes = (
        [f"P(Z_T = 1)     {ev.secret_probability:.12f}"]
        if binary
        else [f"P(C = {name})".ljust(14) + f" {p:.12f}" for name, p in zip(ev.class_names, ev.class_probabilities)]
    )
    return "\n".join(
        [
            f"problem        {info['problem']} ({info['product_states']} product states, {info['convention']})",
            f"settings       T = {info['horizon']}, K = {info['memory']}, theta shape {tuple(info['parameter_shape'])}, "
            f"alpha = {ev.alpha:g}"
            + ("" if ev.observer == "observations+actions" else ", observer sees observations only")
            + (", controller on the state" if info.get("controller") == "state" else "")
            + (f", policy {info['policy']}" if info.get("policy") else ""),
            f"H({secret} | Y)".ljust(14) + f" {ev.entropy_bits:.12f} bits   ({ev.entropy_nats:.12f} nats)",
            f"P(W_T = 1)     {ev.success_probability:.12f}",
            *classes,
            f"objective      {ev.objective:.12f}   (H in {ev.entropy_unit} - alpha * P)",
            f"sequences      {ev.sequences}   (sum_y P(y) = {near_one(ev.total_probability)}; {ev.engine} engine"
            + (f", {ev.nodes} nodes)" if ev.nodes is not None else ")"),
            *(
                [
                    f"|grad H|_max   {np.max(np.abs(ev.entropy_gradient)):.6g} ({ev.entropy_unit})",
                    f"|grad P|_max   {np.max(np.abs(ev.success_gradient)):.6g}",
                ]
                if np.size(ev.entropy_gradient)
                else ["gradients      none (a fixed policy has no parameters)"]
            ),
        ]
    )


def write_json(path: Path, data) -> None:
    path.write_text(json.dumps(data, indent=2) + "\n")


def progress_bar(total: int, enabled: bool, desc: str = "descent"):
    """A tqdm bar on stderr, or None when disabled or stderr is not a terminal."""
    if not enabled or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="it", file=sys.stderr)
