"""The sizes the house limits: modules over 500 lines and functions over 60 lines, in exact/ and model_export/.

A function's size is its lines from ``def`` to its last line, without its docstring (a numpydoc docstring with its
formula and Examples is not what makes a function hard to read); nested functions count in their parent and again
on their own. Prints two Markdown tables (CONTRIBUTING.md, "Current state") and exits 1 when a limit is exceeded
by a function not named in ALLOWED.

    python tools/sizes.py
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

MODULE_LINES = 500
FUNCTION_LINES = 60
# Table-driven parsers, which read their grammar's table in one loop and are clearer whole (CONTRIBUTING.md).
ALLOWED = {"exact/logic/_grammar.py:parse_postfix"}


def function_sizes(path: Path) -> list[tuple[int, int, str]]:
    """``(lines without the docstring, first line, qualified name)`` of every function in ``path``."""
    sizes = []

    def walk(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                name = prefix + child.name
                if not isinstance(child, ast.ClassDef):
                    assert child.end_lineno is not None
                    size = child.end_lineno - child.lineno + 1
                    first = child.body[0]
                    if (
                        isinstance(first, ast.Expr)
                        and isinstance(first.value, ast.Constant)
                        and isinstance(first.value.value, str)
                    ):
                        assert first.end_lineno is not None
                        size -= first.end_lineno - first.lineno + 1
                    sizes.append((size, child.lineno, name))
                walk(child, name + ".")

    walk(ast.parse(path.read_text()), "")
    return sizes


def main() -> int:
    root = Path(__file__).resolve().parents[1]
    paths = sorted(p for folder in ("exact", "model_export") for p in (root / folder).rglob("*.py"))
    modules = [(len(p.read_text().splitlines()), p.relative_to(root).as_posix()) for p in paths]
    long_modules = sorted((m for m in modules if m[0] > MODULE_LINES), reverse=True)
    functions = sorted(
        (
            (size, f"{p.relative_to(root).as_posix()}:{line}", name, f"{p.relative_to(root).as_posix()}:{name}")
            for p in paths
            for size, line, name in function_sizes(p)
            if size > FUNCTION_LINES
        ),
        reverse=True,
    )
    print(f"Modules over {MODULE_LINES} lines: {len(long_modules)}\n\n| module | lines |\n|---|---|")
    for lines, path in long_modules:
        print(f"| `{path}` | {lines} |")
    print(f"\nFunctions over {FUNCTION_LINES} lines (without the docstring): {len(functions)}\n")
    print("| function | where | lines |\n|---|---|---|")
    for size, where, name, key in functions:
        print(f"| `{name}`{' (allowed: a table-driven parser)' if key in ALLOWED else ''} | `{where}` | {size} |")
    return int(bool(long_modules) or any(key not in ALLOWED for *_, key in functions))


if __name__ == "__main__":
    sys.exit(main())
