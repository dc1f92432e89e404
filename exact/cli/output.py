"""What the subcommands write: the tables they print, JSON and CSV files, the output paths (checked before the
work starts) and the progress bar."""

from __future__ import annotations

import csv
import json
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, TypedDict

import numpy as np

from ..engines.result import Evaluation
from ..model.secret import BINARY_CLASSES
from .options import UsageError

if TYPE_CHECKING:
    from tqdm import tqdm


def near_one(total: float) -> str:
    """``total`` (a sum of probabilities, 1 up to rounding) as ``1``, ``1 + 2.2e-16`` or ``1 - 2.2e-16``."""
    deviation = total - 1.0
    if deviation == 0:
        return "1"
    return f"1 {'+' if deviation > 0 else '-'} {abs(deviation):.2g}"


class Described(TypedDict):
    """The settings of a run as the tables and the JSON objects show them
    (:meth:`exact.cli.problems.Settings.describe`)."""

    problem: str
    product_states: int
    convention: str
    horizon: int
    memory: int
    parameter_shape: list[int]
    observer: str
    controller: str
    policy: str | None


class _Secret(Protocol):
    """What the tables read of a result's secret."""

    @property
    def class_names(self) -> tuple[str, ...]: ...
    @property
    def class_probabilities(self) -> tuple[float, ...]: ...
    @property
    def secret_probability(self) -> float: ...


def problem_line(info: Described) -> str:
    """The first line of every table: the problem, its product states and its time convention."""
    return f"problem        {info['problem']} ({info['product_states']} product states, {info['convention']})"


def settings_line(info: Described, alpha: float) -> str:
    """The second line: T, K, the shape of theta and alpha."""
    shape = tuple(info["parameter_shape"])
    return f"settings       T = {info['horizon']}, K = {info['memory']}, theta shape {shape}, alpha = {alpha:g}"


def secret_lines(ev: _Secret) -> tuple[str, list[str]]:
    """The secret's symbol (``Z_T`` for the paper's bit, ``C`` for classes) and the lines of its probabilities."""
    if ev.class_names in ((), BINARY_CLASSES):
        return "Z_T", [f"P(Z_T = 1)     {ev.secret_probability:.12f}"]
    pairs = zip(ev.class_names, ev.class_probabilities, strict=True)
    return "C", [f"P(C = {name})".ljust(14) + f" {p:.12f}" for name, p in pairs]


def evaluation_table(info: Described, ev: Evaluation) -> str:
    """The float engines' result as lines of text: the problem and settings, H, P, the objective, the sequences
    and the largest gradient entries."""
    secret, classes = secret_lines(ev)
    gradients = (
        [
            f"|grad H|_max   {np.max(np.abs(ev.entropy_gradient)):.6g} ({ev.entropy_unit})",
            f"|grad P|_max   {np.max(np.abs(ev.success_gradient)):.6g}",
        ]
        if np.size(ev.entropy_gradient)
        else ["gradients      none (a fixed policy has no parameters)"]
    )
    return "\n".join(
        [
            problem_line(info),
            settings_line(info, ev.alpha)
            + ("" if ev.observer == "observations+actions" else ", observer sees observations only")
            + (", controller on the state" if info.get("controller") == "state" else "")
            + (f", policy {info['policy']}" if info.get("policy") else ""),
            f"H({secret} | Y)".ljust(14) + f" {ev.entropy_bits:.12f} bits   ({ev.entropy_nats:.12f} nats)",
            f"P(W_T = 1)     {ev.success_probability:.12f}",
            *classes,
            f"objective      {ev.objective:.12f}   (H in {ev.entropy_unit} - alpha * P)",
            f"sequences      {ev.sequences}   (sum_y P(y) = {near_one(ev.total_probability)}; {ev.engine} engine"
            + (f", {ev.nodes} nodes)" if ev.nodes is not None else ")"),
            *gradients,
        ]
    )


def write_json(path: Path, data: object) -> None:
    """``data`` as indented JSON text in the file ``path``."""
    path.write_text(json.dumps(data, indent=2) + "\n")


def write_history(path: Path, history: Sequence[Mapping[str, object]]) -> None:
    """A descent's history (one dict an iteration, the same keys each) as a CSV file."""
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(history[0]))
        writer.writeheader()
        writer.writerows(history)


def progress_bar(total: float | None, enabled: bool, desc: str = "descent") -> tqdm | None:
    """A tqdm bar on stderr, or None when disabled or stderr is not a terminal."""
    if not enabled or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="it", file=sys.stderr)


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
