"""The layout of the command line, checked on the source with :mod:`ast`: no subcommand module imports another
(what two subcommands share lives in the shared modules: options, problems, engine_options, output, bounded).
The subcommand modules are those :func:`exact.cli.commands` registers."""

from __future__ import annotations

import ast
from pathlib import Path

import exact.cli
from exact.cli import COMMAND_MODULES, commands

PACKAGE = "exact.cli"
FOLDER = Path(exact.cli.__file__).resolve().parent


def imported_modules(node: ast.Import | ast.ImportFrom, package: str) -> list[str]:
    """The absolute names of the modules an import statement in a module of ``package`` may load: the module it
    names and, for ``from m import x``, ``m.x`` too (``x`` may be a submodule)."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    if node.level == 0:
        base = node.module or ""
    else:
        parts = package.split(".")
        parts = parts[: len(parts) - (node.level - 1)]
        base = ".".join(parts + ([node.module] if node.module else []))
    return [base] + [f"{base}.{alias.name}" for alias in node.names]


def subcommand_imports(path: Path, subcommands: set[str], package: str = PACKAGE) -> list[str]:
    """``file:line: module`` for every import in ``path`` (a module of ``package``) that names a subcommand module
    of ``package`` other than ``path`` itself."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if not isinstance(node, ast.Import | ast.ImportFrom):
            continue
        heads = {
            m[len(package) + 1 :].split(".")[0] for m in imported_modules(node, package) if m.startswith(package + ".")
        }
        found += [f"{path.name}:{node.lineno}: {package}.{h}" for h in sorted(heads & subcommands - {path.stem})]
    return found


def test_the_checker_sees_every_form_of_import(tmp_path: Path) -> None:
    """Relative (of a name and of the module itself), absolute and plain imports of another subcommand are found;
    a shared module, the module itself and a third-party module are not."""
    source = tmp_path / "evaluate.py"
    source.write_text(
        "from .export import rational_twin\nfrom . import optimize, options\nfrom exact.cli.front import run\n"
        "import exact.cli.dfa\nfrom .options import UsageError\nfrom .evaluate import run\nfrom ..cli import importer\n"
        "import numpy\n"
    )
    subcommands = {"evaluate", "export", "optimize", "front", "dfa", "importer"}
    assert subcommand_imports(source, subcommands) == [
        "evaluate.py:1: exact.cli.export",
        "evaluate.py:2: exact.cli.optimize",
        "evaluate.py:3: exact.cli.front",
        "evaluate.py:4: exact.cli.dfa",
        "evaluate.py:7: exact.cli.importer",
    ]


def test_no_subcommand_imports_another() -> None:
    modules = commands()
    subcommands = {module.__name__.rsplit(".", 1)[1] for module in modules}
    assert subcommands == set(COMMAND_MODULES)  # every listed subcommand was found and registered
    found = [line for name in sorted(subcommands) for line in subcommand_imports(FOLDER / f"{name}.py", subcommands)]
    assert found == []
