"""The public surface: ``exact.__all__`` lists exactly the public names the package exposes."""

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
