"""The public surface: ``exact.__all__`` lists exactly the public names the package exposes."""

import inspect
import re
import types

import exact


def test_all_matches_the_public_names():
    public = {n for n, v in vars(exact).items() if not n.startswith("_") and not isinstance(v, types.ModuleType)}
    assert set(exact.__all__) == public
    assert len(exact.__all__) == len(set(exact.__all__))


def test_all_is_grouped_like_the_catalogue_and_sorted_within_each_group():
    """exact.__all__ is written in the groups of the catalogue in exact/__init__.py's docstring (one comment a
    group), each group sorted (capitalised names first, as sorted() orders them), and names each public name once."""
    import ast
    import inspect

    import exact

    source = inspect.getsource(exact)
    block = source[source.index("__all__ = [") :]
    block = block[: block.index("]") + 1]
    groups: list[list[str]] = []
    for line in block.splitlines()[1:-1]:
        line = line.strip()
        if line.startswith("#"):
            groups.append([])
        elif line:
            groups[-1].extend(ast.literal_eval(f"[{line}]"))
    assert [g for g in groups if g != sorted(g)] == []
    names = [name for group in groups for name in group]
    assert names == list(exact.__all__) and len(set(names)) == len(names) and len(groups) == 7
    assert all(hasattr(exact, name) for name in names)


def _documentable(value: object) -> bool:
    """A function or a class: what carries a docstring of its own (a settings object or a tuple does not)."""
    return inspect.isroutine(value) or inspect.isclass(value)


def _public_objects() -> list[tuple[str, object]]:
    """Every exported name of the three public namespaces (``exact``, ``exact.testing``, ``model_export``) with
    its object; the ``strategies`` module of exact.testing is represented by its public functions and classes."""
    import importlib

    found = []
    for namespace in ("exact", "exact.testing", "model_export"):
        module = importlib.import_module(namespace)
        for name in module.__all__:
            value = getattr(module, name)
            if isinstance(value, types.ModuleType):  # its functions and classes (data has no docstring of its own)
                found += [(f"{namespace}.{name}.{n}", getattr(value, n)) for n in value.__all__]
                found = [(n, v) for n, v in found if not n.startswith(f"{namespace}.{name}.") or _documentable(v)]
            else:
                found.append((f"{namespace}.{name}", value))
    return found


def _examples(docstring: str) -> str:
    """The Examples section of a numpydoc docstring (its heading, a line of dashes, and the text up to the next
    heading), '' if there is none."""
    found = re.search(r"^Examples\n-{3,}\n(.*?)(?=^\S[^\n]*\n-{3,}\n|\Z)", docstring, re.M | re.S)
    return found.group(1) if found else ""


def test_the_examples_section_is_found_as_numpydoc_writes_it():
    doc = "Summary.\n\nParameters\n----------\nx : int\n\nExamples\n--------\n>>> 1 + 1\n2\n\nNotes\n-----\nEnd."
    assert _examples(doc).strip() == ">>> 1 + 1\n2"
    assert _examples("Summary.\n\n>>> 1 + 1\n2\n") == ""  # a doctest outside an Examples section does not count


def test_every_exported_name_has_an_example_that_runs_as_a_doctest():
    """Each public name's docstring has a numpydoc Examples section with doctest code (``>>>``); the doctest run
    of .ci/run (``pytest --doctest-modules exact model_export``) executes them where they are defined."""
    objects = _public_objects()
    assert len(objects) > 70  # the namespaces were read
    missing = [name for name, value in objects if ">>>" not in _examples(inspect.getdoc(value) or "")]
    assert missing == []
