"""Every dotted reference to a module of the project in the docstrings, docs, README, CONTRIBUTING, notebooks,
benchmarks and tools names something that exists (``exact.engines.graph.compiled.compile_graph``, ``model_export.
crosscheck``), so that a moved or renamed name cannot leave a reader pointed at nothing. Names are resolved by
importing the longest module prefix and reading the rest as attributes."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: Where references are read: the package's docstrings and comments, and the prose around it (the tests name
#: modules of their own making, in temporary directories, so they are not read).
SOURCES = ("exact", "model_export", "benchmarks", "tools", "docs", "notebooks")
#: The first component after ``exact.`` that makes a dotted word a reference to the package (a variable named
#: ``exact`` holding a result, ``exact.entropy_bits``, is not one).
LAYERS = ("model", "logic", "engines", "optimize", "io", "paper", "examples", "testing", "cli", "errors")
REFERENCE = re.compile(r"(?<![\w./-])((?:exact\.(?:" + "|".join(LAYERS) + r")|model_export)(?:\.[A-Za-z_]\w*)*)")


def resolves(name: str) -> bool:
    """Whether ``name`` is a module, or an attribute (path) of the longest importable module prefix."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        try:
            found: object = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for attribute in parts[i:]:
            if not hasattr(found, attribute):
                return False
            found = getattr(found, attribute)
        return True
    return False


def references(path: Path) -> list[tuple[int, str]]:
    """``(line, name)`` of every reference in ``path``."""
    found = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        found += [(number, m.group(1).rstrip(".")) for m in REFERENCE.finditer(line)]
    return found


def test_the_reader_finds_references_and_leaves_variables_alone(tmp_path):
    text = "see :func:`~exact.engines.graph.compiled.compile_graph`, exact.entropy_bits and model_export.nowhere.\n"
    (tmp_path / "page.md").write_text(text)
    found = references(tmp_path / "page.md")
    assert found == [(1, "exact.engines.graph.compiled.compile_graph"), (1, "model_export.nowhere")]
    assert [resolves(name) for _, name in found] == [True, False]


def test_every_reference_names_something_that_exists():
    files = [
        p
        for folder in SOURCES
        for p in sorted((ROOT / folder).rglob("*"))
        if p.suffix in (".py", ".md", ".rst", ".ipynb") and "generated" not in p.parts and ".hypothesis" not in p.parts
    ] + [ROOT / "README.md", ROOT / "CONTRIBUTING.md"]
    assert len(files) > 150  # the tree was found
    cache: dict[str, bool] = {}
    missing = [
        f"{path.relative_to(ROOT)}:{line}: {name}"
        for path in files
        for line, name in references(path)
        if not cache.setdefault(name, resolves(name))
    ]
    assert missing == []
