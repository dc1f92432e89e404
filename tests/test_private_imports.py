"""No module of the project imports a private name (``_x``) of another (issue 13): a name that starts with an
underscore is its module's own business. Found by reading every Python file of the tree with :mod:`ast`; third-party
modules' private names (scipy's compiled kernels in :mod:`exact.graph`) are not the project's to rule on.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FOLDERS = ("exact", "model_export", "tests", "benchmarks", "tools")


def _python_files() -> list[Path]:
    return sorted(p for folder in FOLDERS for p in (ROOT / folder).rglob("*.py"))


def _ours(module: str | None, level: int, folder: Path) -> bool:
    """Whether ``from <module> import ...`` (``level`` dots) names a module of the project: relative, in a
    package of the tree, or a sibling script of the importing file (benchmarks import each other by name)."""
    if level > 0 or module is None:
        return True
    top = module.split(".")[0]
    return top in ("exact", "model_export") or (folder / f"{top}.py").exists()


def private_imports(path: Path, root: Path = ROOT) -> list[str]:
    """``file:line: from module import _name`` (the file relative to ``root``) for every private name ``path``
    imports from the project."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.ImportFrom) and _ours(node.module, node.level, path.parent):
            for alias in node.names:
                if alias.name.startswith("_") and not alias.name.startswith("__"):
                    found.append(f"{path.relative_to(root)}:{node.lineno}: from {'.' * node.level}"
                                 f"{node.module or ''} import {alias.name}")
        elif isinstance(node, ast.Import):
            for alias in node.names:
                parts = alias.name.split(".")
                if parts[0] in ("exact", "model_export") and any(p.startswith("_") and not p.startswith("__")
                                                                  for p in parts):
                    found.append(f"{path.relative_to(root)}:{node.lineno}: import {alias.name}")
    return found


def test_the_checker_sees_a_private_import(tmp_path):
    """The check itself: a relative and an absolute private import are found, a public one and a third-party
    private one are not."""
    source = tmp_path / "sample.py"
    source.write_text("from .graph import _times, compile_graph\nfrom exact.io import _Reader\n"
                      "from scipy.sparse import _sparsetools\nimport exact._hidden\n")
    assert private_imports(source, tmp_path) == ["sample.py:1: from .graph import _times",
                                                 "sample.py:2: from exact.io import _Reader",
                                                 "sample.py:4: import exact._hidden"]


def test_no_module_imports_a_private_name_of_another():
    files = _python_files()
    assert len(files) > 100  # the tree was found
    found = [line for path in files for line in private_imports(path)]
    assert found == []
