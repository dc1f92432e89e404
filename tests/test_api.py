"""The public surface: ``exact.__all__`` lists exactly the public names the package exposes."""

import types

import exact


def test_all_matches_the_public_names():
    public = {n for n, v in vars(exact).items() if not n.startswith("_") and not isinstance(v, types.ModuleType)}
    assert set(exact.__all__) == public
    assert len(exact.__all__) == len(set(exact.__all__))
