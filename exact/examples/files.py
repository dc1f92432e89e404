"""The shipped example files, ``exact/examples/<name>.json``: the built-in examples written as model files with their
exact fractions, and regenerated from the Python definitions by :func:`write_examples`."""

from __future__ import annotations

from pathlib import Path

from ..io.file_format import DEFAULT_FIELDS
from ..io.write import dumps, problem_to_dict
from .uav_ground_robot import uav_ground_robot

#: The shipped example files, ``exact/examples/<name>.json``, and the goal setting each one holds.
EXAMPLE_FILES = {"uav-ground-robot-overlapping": "overlapping", "uav-ground-robot-disjoint": "disjoint"}


def example_dict(goals: str) -> dict[str, object]:
    """The model file of the paper's UAV / ground-robot example (paper semantics) for ``goals``
    ('overlapping' | 'disjoint'), written from :mod:`exact.examples.uav_ground_robot` with its exact fractions (the
    model's ``exact``)."""
    problem = uav_ground_robot(goals=goals, semantics="paper")
    assert problem.model is not None and problem.dfa is not None  # the paper semantics builds both
    return problem_to_dict(
        problem.model,
        problem.dfa,
        name=problem.name,
        description=problem.description,
        convention=problem.convention,
        controller_actions=problem.controller_actions,
        defaults={k: getattr(problem, k) for k in DEFAULT_FIELDS},
    )


def write_examples(directory: str | Path | None = None) -> list[Path]:
    """(Re)write the shipped example files into ``directory`` (default: the ``exact/examples`` package folder);
    returns the paths written. Command:
    ``python -c "from exact.examples.files import write_examples; write_examples()"``."""
    folder = Path(directory) if directory is not None else Path(__file__).parent
    paths = []
    for stem, goals in EXAMPLE_FILES.items():
        path = folder / f"{stem}.json"
        path.write_text(dumps(example_dict(goals)), encoding="utf-8")
        paths.append(path)
    return paths


__all__ = ["EXAMPLE_FILES", "example_dict", "write_examples"]
