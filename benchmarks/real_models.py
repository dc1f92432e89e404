"""Benchmark of the exact engine on the POMDPs stormpy ships (``stormpy.examples.files``), imported through
:mod:`exact.io.storm` with the tasks and secrets of docs/real-models.md.

Run:  OMP_NUM_THREADS=1 python benchmarks/real_models.py [--budget 20] [--max-horizon 30] [--memory 1 2] [--grid 40]
      [--paynt DIR] [--only NAME ...]

For each model and memory K, T = 1, 2, ... until one evaluation (value and both gradients, merged engine, theta = 0)
takes longer than ``--budget`` CPU seconds: H(Z_T|Y) in bits, P(W_T = 1), sequences, merged nodes, CPU seconds
(time.process_time: the machine is shared), nodes per CPU second, and the peak memory the evaluation allocates per
node (tracemalloc, numpy's allocations included; tracemalloc slows numpy's allocations down a little).
``--only`` keeps the models whose names contain one of the given strings. K = 0 is refused on these
models (their initial state offers only its own action: no action is available after every observation), and says
so.
"""

from __future__ import annotations

import argparse
import tempfile
import time
import tracemalloc
import warnings
from pathlib import Path

import stormpy.examples.files as storm_files

from exact import EngineOptions, evaluate
from exact.errors import EnumerationTooLarge, ExactError
from exact.io.storm import from_drn, from_prism

FOLDER = Path(storm_files.prism_pomdp_maze).parent
#: name -> (loader, its keyword arguments): the task, the secret and the label expressions they use.
MODELS = {
    "maze_2.prism": (
        from_prism,
        dict(path=FOLDER / "maze_2.prism", task="F goal", secret="X west", labels={"west": "s=0 | s=5 | s=8 | s=11"}),
    ),
    "3x3grid.prism": (
        from_prism,
        dict(path=FOLDER / "3x3grid.prism", task="F goal", secret="X left", labels={"left": "x=0"}),
    ),
    "maze-concise.prism": (
        from_prism,
        dict(
            path=FOLDER / "maze-concise.prism", task="F goal", secret="X west", labels={"goal": "goal", "west": "x=0"}
        ),
    ),
    "maze.drn": (from_drn, dict(path=storm_files.drn_pomdp_maze, task="F goal", secret=None)),
}


#: A synthetic slippery grid (N x N states, 4 observations x + y mod 4), written to a temporary file by
#: ``--grid N``: a model of thousands of states whose beliefs have a small support.
GRID = """pomdp
observables o endobservables
const int N = {n};
module grid
  x : [0..N-1] init 0;
  y : [0..N-1] init 0;
  o : [0..3] init 0;
  [e] true -> 0.8 : (x'=min(x+1,N-1)) & (o'=mod(min(x+1,N-1)+y,4)) + 0.2 : (y'=min(y+1,N-1)) & (o'=mod(x+min(y+1,N-1),4));
  [n] true -> 0.8 : (y'=min(y+1,N-1)) & (o'=mod(x+min(y+1,N-1),4)) + 0.2 : (x'=min(x+1,N-1)) & (o'=mod(min(x+1,N-1)+y,4));
  [w] true -> 0.9 : (x'=max(x-1,0)) & (o'=mod(max(x-1,0)+y,4)) + 0.1 : true;
endmodule
label "goal" = x=N-1 & y=N-1;
"""  # noqa: E501 - the PRISM program's commands, one a line


#: PAYNT's PRISM POMDPs (github.com/randriu/synthesis, models/.../pomdp), read from a local folder by ``--paynt DIR``:
#: file name -> the task, the secret and the label expressions they use.
PAYNT = {
    "crypt3.prism": dict(task="F goal", secret="F payer1", labels={"payer1": "pay=1"}),
}


def register_grid(n: int) -> str:
    """Write the synthetic n x n grid (GRID) to a temporary file and add it to MODELS; returns its name."""
    path = Path(tempfile.mkdtemp()) / f"grid{n}.prism"
    path.write_text(GRID.format(n=n))
    MODELS[path.name] = (from_prism, dict(path=path, task="F goal", secret="X X right", labels={"right": "x=1"}))
    return path.name


def load_grid(n: int):
    """The problem of the synthetic n x n grid (GRID)."""
    return load(register_grid(n))


def load_paynt(folder: Path) -> dict:
    """The problems of the PAYNT files of :data:`PAYNT` found in ``folder``, by file name."""
    return {name: load(name) for name in register_paynt(folder)}


def register_paynt(folder: Path) -> list[str]:
    """Add the PAYNT files of :data:`PAYNT` found in ``folder`` to MODELS; returns their names."""
    names = [name for name in PAYNT if (folder / name).exists()]
    for name in names:
        MODELS[name] = (from_prism, dict(path=folder / name, **PAYNT[name]))
    return names


def load(name: str):
    loader, options = MODELS[name]
    options = dict(options)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the reward models these files carry
        return loader(options.pop("path"), **options)


def measure(problem, memory: int, horizon: int) -> tuple:
    controller = problem.controller(memory)
    tracemalloc.start()
    t0 = time.process_time()
    ev = evaluate(
        problem.product,
        controller,
        controller.zero_parameters(),
        horizon,
        convention=problem.convention,
        engine=EngineOptions(max_nodes=None),
    )
    seconds = time.process_time() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return ev, seconds, peak


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget", type=float, default=20.0, help="stop a series after a run this long (s)")
    parser.add_argument("--max-horizon", type=int, default=30)
    parser.add_argument("--memory", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--grid", type=int, metavar="N", help="also the synthetic N x N grid (GRID)")
    parser.add_argument("--paynt", type=Path, metavar="DIR", help="also the PAYNT files of PAYNT found in DIR")
    parser.add_argument("--only", nargs="+", metavar="NAME", help="only the models whose names contain one of these")
    args = parser.parse_args()
    if args.grid:
        register_grid(args.grid)
    if args.paynt:
        register_paynt(args.paynt)
    if args.only:
        for name in [m for m in MODELS if not any(part in m for part in args.only)]:
            del MODELS[name]
    print(
        "| model | Storm states | our states | product states | K | T | H (bits) | P(W_T=1) | sequences | nodes "
        "| CPU s | nodes/s | KB/node |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name in MODELS:
        problem = load(name)
        storm_states = len({s.split("~")[0] for s in problem.model.states})  # the lookahead's s~j are one s
        sizes = f"| {name} | {storm_states} | {problem.model.n_states} | {problem.product.n_states} |"
        try:
            problem.controller(0)
        except ExactError:
            print(f"{sizes} 0 | - | refused: no action is available after every observation | | | | | | |")
        for memory in args.memory:
            for horizon in range(1, args.max_horizon + 1):
                try:
                    ev, seconds, peak = measure(problem, memory, horizon)
                except EnumerationTooLarge as err:  # the engine's own budget (e.g. its memory projection)
                    tracemalloc.stop()
                    print(f"{sizes} {memory} | {horizon} | refused: {err} | | | | | | |", flush=True)
                    break
                print(
                    f"{sizes} {memory} | {horizon} | {ev.entropy_bits:.6f} | {ev.success_probability:.6f} | "
                    f"{ev.sequences:.4g} | {ev.nodes} | {seconds:.3g} | {ev.nodes / max(seconds, 1e-9):,.0f} | "
                    f"{peak / 1024 / max(ev.nodes, 1):.2f} |",
                    flush=True,
                )
                if seconds > args.budget:
                    break


if __name__ == "__main__":
    main()
