"""The structure of the package, checked on the source with :mod:`ast` (every Python file of the tree is read):

- no module of the project imports a private name (``_x``) of another (a name that starts with an underscore is
  its module's own business; third-party private names, such as scipy's compiled kernels, are not ours to rule on);
- each subpackage imports only the layers below it (:data:`LAYERS`), and only the command line and the test kit
  import model_export;
- the examples reach no engine; model_export reads a product's numbers only through the one table.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FOLDERS = ("exact", "exact_pytest", "model_export", "tests", "benchmarks", "tools")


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
                    found.append(
                        f"{path.relative_to(root)}:{node.lineno}: from {'.' * node.level}"
                        f"{node.module or ''} import {alias.name}"
                    )
        elif isinstance(node, ast.Import):
            for alias in node.names:
                parts = alias.name.split(".")
                if parts[0] in ("exact", "model_export") and any(
                    p.startswith("_") and not p.startswith("__") for p in parts
                ):
                    found.append(f"{path.relative_to(root)}:{node.lineno}: import {alias.name}")
    return found


def test_the_checker_sees_a_private_import(tmp_path):
    """The check itself: a relative and an absolute private import are found, a public one and a third-party
    private one are not."""
    source = tmp_path / "sample.py"
    source.write_text(
        "from .graph import _times, compile_graph\nfrom exact.io.model_file import _Reader\n"
        "from scipy.sparse import _sparsetools\nimport exact._hidden\n"
    )
    assert private_imports(source, tmp_path) == [
        "sample.py:1: from .graph import _times",
        "sample.py:2: from exact.io.model_file import _Reader",
        "sample.py:4: import exact._hidden",
    ]


def test_no_module_imports_a_private_name_of_another():
    files = _python_files()
    assert len(files) > 100  # the tree was found
    found = [line for path in files for line in private_imports(path)]
    assert found == []


# ---------------------------------------------------------------------------------------------------- layers

#: The subpackages that compute (an example reaches none of them).
ENGINE_PACKAGES = ("exact.engines", "exact.optimize")


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def project_imports(path: Path) -> set[str]:
    """The project modules ``path`` imports (relative imports resolved; ``from pkg import name`` counts pkg.name
    when that is a module, else pkg)."""
    package = _module_name(path).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            module = ".".join(base + (node.module.split(".") if node.module else []))
            for alias in node.names:
                candidate = f"{module}.{alias.name}"
                is_module = (ROOT / Path(*candidate.split("."))).with_suffix(".py").exists() or (
                    ROOT / Path(*candidate.split(".")) / "__init__.py"
                ).exists()
                found.add(candidate if is_module else module)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
    return {m for m in found if m.split(".")[0] in ("exact", "model_export")}


def reached_modules(start: str) -> set[str]:
    """The project modules reached from ``start`` by imports, not through package ``__init__`` files (which
    re-export the whole package)."""
    files = {_module_name(p): p for p in _python_files()}
    seen, todo = set(), [start]
    while todo:
        module = todo.pop()
        if module in seen or module not in files:
            continue
        seen.add(module)
        todo.extend(m for m in project_imports(files[module]) if not files.get(m, Path("x")).name == "__init__.py")
    return seen


def test_the_examples_import_no_engine():
    """exact/examples defines problems: it reaches the model, the product, the tables and the controllers, no
    engine (so an example can be built without the engines, and the engines never depend on an example)."""
    for path in sorted((ROOT / "exact" / "examples").glob("*.py")):
        reached = reached_modules(_module_name(path))
        engines = sorted(m for m in reached if m.startswith(ENGINE_PACKAGES))
        assert not engines, (path.name, engines)
    assert "exact.model.tables" in reached_modules("exact.examples.uav_ground_robot")  # the checker follows imports


def test_model_export_reads_a_products_numbers_only_through_the_one_table():
    """No model_export module reads a product's transition, emission or initial arrays: the numbers come from
    exact.model.tables (tables_of: product.exact, or its floats as rows)."""
    for path in sorted((ROOT / "model_export").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if (
                isinstance(node, ast.Attribute)
                and node.attr in ("transition", "emission", "initial")
                and isinstance(node.value, ast.Name)
                and node.value.id == "product"
            ):
                raise AssertionError(f"{path.name}:{node.lineno} reads product.{node.attr}")


# ---------------------------------------------------------------------------------------------------- layers

#: What each subpackage of exact may import besides itself and the base modules (exact.errors, exact._validation):
#: the problem (logic, model) below the engines, the engines below the optimizers, files, examples, the paper's
#: experiment, the test kit and the command line on top. model_export stands beside cli: it reads problems and
#: results and is read by the command line and the test kit only.
LAYERS = {
    "logic": set(),
    "model": {"logic"},
    "engines": {"logic", "model"},
    "optimize": {"logic", "model", "engines"},
    "io": {"logic", "model"},
    "examples": {"logic", "model", "io"},
    "paper": {"logic", "model", "engines", "optimize", "io", "examples"},
    "model_export": {"logic", "model", "engines", "optimize", "io"},
    "testing": {"logic", "model", "engines", "optimize", "io", "examples", "model_export", "cli"},
    "cli": {"logic", "model", "engines", "optimize", "io", "examples", "paper", "model_export"},
}
BASE = {"exact", "exact.errors", "exact._validation"}


def layer_of(module: str) -> str:
    """The layer of a project module: its subpackage of exact (``exact.engines.graph.build`` -> ``engines``),
    ``model_export``, or ``exact`` for the base modules."""
    parts = module.split(".")
    if parts[0] == "model_export":
        return "model_export"
    return parts[1] if len(parts) > 1 and parts[1] in LAYERS else "exact"


def layer_violations(files: list[Path]) -> list[str]:
    """``module -> imported`` for every import of ``files`` that its layer does not allow (:data:`LAYERS`)."""
    found = []
    for path in files:
        module = _module_name(path)
        layer = layer_of(module)
        if module == "exact" or layer not in LAYERS:
            continue
        allowed = LAYERS[layer] | {layer}
        for imported in sorted(project_imports(path)):
            if imported in BASE or imported.startswith("exact._validation"):
                continue
            if layer_of(imported) not in allowed:
                found.append(f"{module} -> {imported}")
    return found


def test_the_layer_checker_sees_an_upward_import(tmp_path, monkeypatch):
    """The check itself: a model module importing an engine is a violation, importing logic is not."""
    package = tmp_path / "exact" / "model"
    package.mkdir(parents=True)
    (tmp_path / "exact" / "__init__.py").write_text("")
    (package / "__init__.py").write_text("")
    (package / "bad.py").write_text("from ..engines.result import Evaluation\nfrom ..logic.dfa import DFA\n")
    monkeypatch.setattr(__import__(__name__), "ROOT", tmp_path)
    assert layer_violations([package / "bad.py"]) == ["exact.model.bad -> exact.engines.result"]


def test_every_subpackage_imports_only_the_layers_below_it():
    files = [p for p in _python_files() if p.relative_to(ROOT).parts[0] in ("exact", "model_export")]
    assert {layer_of(_module_name(p)) for p in files} >= set(LAYERS)  # every layer was found
    assert layer_violations(files) == []


def test_only_the_command_line_and_the_test_kit_import_model_export():
    users = {
        _module_name(p)
        for p in (ROOT / "exact").rglob("*.py")
        if any(m.split(".")[0] == "model_export" for m in project_imports(p))
    }
    assert users and all(layer_of(m) in ("cli", "testing") for m in users), sorted(users)


#: Inside the engines: the graph below the bounded and sharded graphs, the one entry point (dispatch) on top.
ENGINE_LAYERS = {
    "exact.engines.graph": ("exact.engines.bounds", "exact.engines.distributed", "exact.engines.dispatch"),
    "exact.engines.bounds": ("exact.engines.distributed", "exact.engines.dispatch"),
    "exact.engines.distributed": ("exact.engines.bounds", "exact.engines.dispatch"),
}


def test_the_graph_sits_below_the_bounded_and_sharded_graphs():
    for package, above in ENGINE_LAYERS.items():
        for path in (ROOT / Path(*package.split("."))).rglob("*.py"):
            upward = sorted(m for m in project_imports(path) if m.startswith(above))
            assert not upward, (_module_name(path), upward)
