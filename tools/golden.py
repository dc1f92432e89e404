"""Golden outputs: the CLI's JSON (and exported files) on the built-in example and on seeded random models, written
to a directory, so that a refactor can show that every number the package computes stays the same.

    python tools/golden.py tests/golden              # write tests/golden/outputs/ (models/ written once if missing)
    python tools/golden.py tests/golden --check      # compare a fresh run with tests/golden/outputs/

``tests/golden/models/`` holds the random model files (written by :func:`random_model` from
``numpy.random.default_rng(seed)`` the first time, then read back: the inputs are data, not code that may change).
Their probabilities mix JSON decimals (``0.3``: a user's decimal, 3/10 exactly) and fraction strings (``"2/7"``), so
both the float and the rational paths read them. ``outputs/<case>.json`` is the command's printed JSON; for
``export``, ``outputs/<case>.<ext>`` is the file it wrote. JSON floats are printed by ``repr``, the shortest text
that reads back to the same float, so equal text is equal numbers. The symbolic mode has no command: its case
records the expressions (``str``) and their values at two theta, from the library.

``tests/test_golden.py`` runs :func:`run_cases` and compares with the recorded files by :func:`compare`: floats under
:data:`exact.testing.recorded.RECORDED_TOLERANCE` (the last bits of a sum belong to the machine's vector unit and
BLAS), keys, integers, strings and the files' layout exactly. ``outputs/environment.json`` is not an output: it says
where the recorded numbers were made (numpy, scipy, BLAS, SIMD features), so that a failure report names both
machines.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

#: Number of random models and the seed of the first.
RANDOM_MODELS = 6
FIRST_SEED = 1300
TASKS = (("F p", "q"), ("G !q", "F q"), ("p U q", "p"), ("F (p & X q)", None), ("X F p", "q"), ("F q", "F p"))
EXAMPLES = (("overlapping", "paper"), ("disjoint", "paper"), ("overlapping", "authors-code"))


def _probability_row(rng: np.random.Generator, width: int, decimal: bool):
    """A random probability row: tenths as JSON numbers when ``decimal`` (a user's 0.1 means 1/10), else fraction
    strings over a small denominator; about one entry in three is 0 (left out of the file)."""
    denominator = 10 if decimal else int(rng.integers(3, 9))
    while True:
        mask = rng.random(width) < 0.67
        if mask.any():
            break
    cuts = np.sort(rng.integers(0, denominator + 1, size=int(mask.sum()) - 1))
    counts = np.diff(np.concatenate([[0], cuts, [denominator]]))
    if counts.sum() != denominator or (counts == 0).all():
        counts = np.zeros(int(mask.sum()), dtype=int)
        counts[0] = denominator
    row = np.zeros(width, dtype=int)
    row[np.flatnonzero(mask)] = counts
    if decimal:
        return [None if k == 0 else (1 if k == denominator else float(f"0.{k}")) for k in row]
    return [None if k == 0 else f"{k}/{denominator}" for k in row]


def random_model(seed: int) -> dict:
    """A random model file (format exact-perception/1) with an LTLf task and secret over p, q."""
    rng = np.random.default_rng(seed)
    n_states, n_actions, n_observations = int(rng.integers(3, 6)), int(rng.integers(1, 4)), int(rng.integers(2, 4))
    states = [f"s{i}" for i in range(n_states)]
    actions = [f"a{i}" for i in range(n_actions)]
    observations = [f"o{i}" for i in range(n_observations)]

    def sparse(names, decimal):
        return {n: v for n, v in zip(names, _probability_row(rng, len(names), decimal), strict=True) if v is not None}

    task, secret = TASKS[seed % len(TASKS)]
    data = {
        "format": "exact-perception/1",
        "name": f"random-{seed}",
        "states": states,
        "actions": actions,
        "observations": observations,
        "propositions": ["p", "q"],
        "initial": sparse(states, bool(rng.integers(0, 2))),
        "labels": {s: [p for p in ("p", "q") if rng.random() < 0.5] for s in states},
        "transitions": {a: {s: sparse(states, bool(rng.integers(0, 2))) for s in states} for a in actions},
        "emissions": {a: {s: sparse(observations, bool(rng.integers(0, 2))) for s in states} for a in actions},
        "task": task,
        "convention": "transition-last" if seed % 3 == 2 else "observe-last",
        "defaults": {"horizon": 3, "memory": 1},
    }
    if secret is not None:
        data["secret"] = secret
    return data


def interesting(data: dict) -> bool:
    """Whether the uniform controller leaves the secret uncertain and the task undecided (0 < H, 0 < P < 1)."""
    from exact import evaluate
    from exact.io.model_file import problem_from_dict

    problem = problem_from_dict(data)
    controller = problem.controller()
    ev = evaluate(problem.product, controller, controller.zero_parameters(), problem.horizon)
    return ev.entropy_bits > 1e-9 and 1e-9 < ev.success_probability < 1 - 1e-9


def write_models(models: Path) -> list[Path]:
    """The random model files in ``models``; when there are none, the first :data:`RANDOM_MODELS` seeds from
    :data:`FIRST_SEED` on whose model is :func:`interesting` are written."""
    paths = sorted(models.glob("random-*.json"))
    if paths:
        return paths
    models.mkdir(parents=True, exist_ok=True)
    seed = FIRST_SEED
    while len(paths) < RANDOM_MODELS:
        data = random_model(seed)
        if interesting(data):
            paths.append(models / f"random-{seed}.json")
            paths[-1].write_text(json.dumps(data, indent=1) + "\n")
        seed += 1
    return paths


def cases(models: Path) -> dict[str, list[str]]:
    """Case name -> the CLI arguments (without ``--json``; ``{out}`` is the export file's path)."""
    out: dict[str, list[str]] = {}
    for goals, semantics in EXAMPLES:
        source = ["--goals", goals, "--semantics", semantics]
        tag = f"example-{goals}-{semantics}"
        out[f"{tag}-merged"] = ["evaluate", *source]
        out[f"{tag}-tree"] = ["evaluate", *source, "--engine", "tree", "--horizon", "4"]
        out[f"{tag}-theta-merged"] = ["evaluate", *source, "--theta", "{theta}"]
        out[f"{tag}-rational"] = ["evaluate", *source, "--exact", "--horizon", "4", "--digits", "40"]
        out[f"{tag}-optimize"] = ["optimize", *source, "--horizon", "3", "--iterations", "3", "--starts", "1"]
    tag = "example-overlapping-paper"
    source = ["--goals", "overlapping", "--semantics", "paper"]
    out[f"{tag}-optimize-fixed"] = [
        "optimize",
        *source,
        "--horizon",
        "3",
        "--method",
        "fixed-step",
        "--iterations",
        "3",
        "--alpha",
        "0.7",
    ]
    out[f"{tag}-optimize-sampled"] = [
        "optimize",
        *source,
        "--horizon",
        "3",
        "--gradient",
        "sampled",
        "--samples",
        "40",
        "--seed",
        "5",
        "--iterations",
        "3",
    ]
    out[f"{tag}-ltlf-merged"] = ["evaluate", *source, "--task", "X F (a | p)", "--secret", "tau", "--horizon", "4"]
    for what in ("dtmc", "pomdp"):
        for fmt in ("prism", "drn"):
            for arithmetic in ("exact", "float"):
                extra = ["--horizon", "3"] + (["--unroll"] if what == "pomdp" and fmt == "prism" else [])
                out[f"{tag}-export-{what}-{fmt}-{arithmetic}"] = [
                    "export",
                    *source,
                    "--what",
                    what,
                    "--format",
                    fmt,
                    "--arithmetic",
                    arithmetic,
                    *extra,
                    "--out",
                    "{out}",
                ]
    for path in sorted(models.glob("random-*.json")):
        tag = path.stem
        source = ["--model", str(path)]
        out[f"{tag}-merged"] = ["evaluate", *source, "--memory", "2", "--alpha", "0.3"]
        out[f"{tag}-tree"] = ["evaluate", *source, "--memory", "2", "--alpha", "0.3", "--engine", "tree"]
        out[f"{tag}-rational"] = [
            "evaluate",
            *source,
            "--exact",
            "--entropy-unit",
            "nats",
            "--alpha",
            "0.1",
            "--horizon",
            "2",
        ]
        out[f"{tag}-optimize"] = ["optimize", *source, "--iterations", "2", "--starts", "1"]
        for what, fmt in (("dtmc", "drn"), ("pomdp", "prism")):
            out[f"{tag}-export-{what}-{fmt}"] = ["export", *source, "--what", what, "--format", fmt, "--out", "{out}"]
    return out


def _theta_file(directory: Path) -> Path:
    """A fixed theta for the example's K = 2 controller (shape (57, 3)), rows of three distinct values."""
    from exact.examples import load_example

    shape = load_example("uav-ground-robot").controller(2).parameter_shape
    theta = np.sin(np.arange(np.prod(shape), dtype=float)).reshape(shape)
    path = directory / "theta.json"
    path.write_text(json.dumps(theta.tolist()))
    return path


def run_cli(argv: list[str]) -> str:
    from exact.cli import main

    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        code = main(argv)
    if code != 0:
        raise RuntimeError(f"exact-perception {' '.join(argv)} returned {code}")
    return buffer.getvalue()


def symbolic_case(models: Path) -> str:
    """The symbolic mode at T = 2 on the random model with two or more actions and the fewest states, then actions (the
    first of those): expressions and values at theta = 0 and at theta[x, a] = (x - a) / 3."""
    import sympy

    from exact.engines.symbolic import symbolic_evaluation
    from exact.io.model_file import load_problem

    files = {p: json.loads(p.read_text()) for p in sorted(models.glob("random-*.json"))}
    path = min(
        (p for p, data in files.items() if len(data["actions"]) > 1),
        key=lambda p: (len(files[p]["states"]), len(files[p]["actions"])),
    )
    problem = load_problem(path)
    controller = problem.controller(1)
    ev = symbolic_evaluation(problem.exact_product(), controller, 2)
    point = [sympy.Rational(int(str(p).split("_")[1]) - int(str(p).split("_")[2]), 3) for p in ev.parameters]
    values = {}
    for name, expression in (
        ("entropy_nats", ev.entropy_nats),
        ("success_probability", ev.success_probability),
        ("secret_probability", ev.secret_probability),
    ):
        values[name] = str(expression)
        values[name + "_at_0"] = repr(float(expression.subs({p: 0 for p in ev.parameters})))
        values[name + "_at_point"] = repr(float(expression.subs(dict(zip(ev.parameters, point, strict=True)))))
    values["sequences"] = ev.sequences
    return json.dumps({"model": path.name, **values}, indent=1) + "\n"


def run_cases(root: Path) -> dict[str, str]:
    """File name -> text of every golden output, computed now (models read from ``root/models``)."""
    models = root / "models"
    outputs: dict[str, str] = {}
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        theta = _theta_file(scratch)
        for name, argv in cases(models).items():
            suffix = {"prism": ".prism", "drn": ".drn"}.get(
                argv[argv.index("--format") + 1] if "--format" in argv else "", ""
            )
            export_file = scratch / f"{name}{suffix}"
            argv = [str(export_file) if a == "{out}" else str(theta) if a == "{theta}" else a for a in argv]
            text = run_cli([*argv, "--json"]).replace(str(scratch), "<scratch>").replace(str(models), "<models>")
            outputs[f"{name}.json"] = json.dumps(json.loads(text), indent=1, sort_keys=True) + "\n"
            if argv[0] == "export":
                outputs[f"{name}{suffix}"] = export_file.read_text()
    outputs["symbolic.json"] = symbolic_case(models)
    return outputs


#: The file of the recorded outputs' environment (:func:`exact.testing.recorded.environment`), beside them.
ENVIRONMENT = "environment.json"


def compare(name: str, expected: str, fresh: str) -> list[str]:
    """The differences of the fresh output ``name`` from its recorded text: JSON outputs compared as parsed values
    (:func:`exact.testing.recorded.differences`), exported files line by line
    (:func:`exact.testing.recorded.text_differences`)."""
    from exact.testing.recorded import differences, text_differences

    if name.endswith(".json"):
        return [f"{name}: {line}" for line in differences(json.loads(expected), json.loads(fresh))]
    return text_differences(expected, fresh, name)


def recorded_outputs(recorded: Path) -> dict[str, str]:
    """File name -> recorded text of every golden output in ``recorded`` (its environment file left out)."""
    return {p.name: p.read_text() for p in sorted(recorded.iterdir()) if p.name != ENVIRONMENT}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("root", type=Path, help="directory holding models/ and outputs/ (tests/golden)")
    parser.add_argument("--check", action="store_true", help="compare with outputs/ instead of writing it")
    args = parser.parse_args(argv)
    write_models(args.root / "models")
    outputs = run_cases(args.root)
    recorded = args.root / "outputs"
    if args.check:
        old = recorded_outputs(recorded)
        differing = {
            name: compare(name, old[name], text) if name in old else [f"{name}: not recorded"]
            for name, text in outputs.items()
        }
        differing = {name: lines for name, lines in differing.items() if lines}
        extra = sorted(set(old) - set(outputs))
        for lines in differing.values():
            print("\n".join(lines))
        for name in extra:
            print(f"{name}: recorded, not made")
        print(f"{len(outputs) - len(differing)} of {len(outputs)} outputs match; {len(extra)} recorded not made")
        return 1 if differing or extra else 0
    from exact.testing.recorded import environment

    recorded.mkdir(parents=True, exist_ok=True)
    for name, text in outputs.items():
        (recorded / name).write_text(text)
    (recorded / ENVIRONMENT).write_text(json.dumps(environment(), indent=1, sort_keys=True) + "\n")
    print(f"wrote {len(outputs)} outputs to {recorded}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
