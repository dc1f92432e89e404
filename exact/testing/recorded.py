"""Comparing numbers computed now with numbers recorded on another machine: floats under one stated tolerance,
everything else exactly.

The last bits of a floating-point sum belong to the machine, not to the package: numpy vectorises its reductions
differently on AVX-512, AVX2 and SSE paths, and BLAS chooses its kernels by CPU, so the same code gives results that
differ by a few units in the last place (5.6e-16 is the largest difference seen between an AVX-512 and an AVX2
machine on the golden outputs). A recorded float therefore matches a fresh one when

    |fresh - expected| <= RECORDED_TOLERANCE * max(1, |expected|),      RECORDED_TOLERANCE = 1e-12,

a relative bound for numbers above 1 and an absolute one below (a probability's or an entropy's rounding is
absolute: it comes from summing terms of size up to 1, so a gradient entry of 1e-19 against 0.0 is rounding too).
The bound is about 4,500 times the largest rounding difference measured between vector paths, and a thousand times
smaller than any change of the computed mathematics seen so far (a 1e-9 relative change is caught). Keys, shapes,
integers, booleans, strings (but those that are the shortest repr of a float) and the layout of text files compare
exactly.

Bit-for-bit claims (one seed gives the same samples for any number of workers; a two-class secret reproduces the
bit) are not checked here: both sides of such a claim run on the same machine, in the same test.

Examples
--------
>>> differences({"p": 0.1 + 0.2, "n": 3}, {"p": 0.3, "n": 3})
[]
>>> differences({"p": 0.3}, {"p": 0.3 * (1 + 1e-9)})
['p: 0.3000000003 differs from the recorded 0.3 by 3e-10 (tolerance 1e-12)']
"""

from __future__ import annotations

import math
import platform
import re
from typing import Any

#: The tolerance of a recorded float: ``|fresh - expected| <= RECORDED_TOLERANCE * max(1, |expected|)``.
RECORDED_TOLERANCE = 1e-12

# A number in a text file (PRISM, DRN): an optional sign, digits, and a fraction or an exponent or both.
_FLOAT_TOKEN = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


def close(expected: float, fresh: float, tolerance: float = RECORDED_TOLERANCE) -> bool:
    """Whether ``fresh`` matches the recorded ``expected`` float: ``|fresh - expected| <= tolerance * max(1,
    |expected|)``; non-finite values match only themselves (nan matches nan).

    Examples
    --------
    >>> close(1.0, 1.0 + 2.2e-16), close(0.0, 1.08e-19), close(0.5, 0.5 + 1e-9)
    (True, True, False)
    """
    if math.isnan(expected) or math.isnan(fresh):
        return math.isnan(expected) and math.isnan(fresh)
    if math.isinf(expected) or math.isinf(fresh):
        return expected == fresh
    return abs(fresh - expected) <= tolerance * max(1.0, abs(expected))


def _float_text(value: str) -> float | None:
    """The float a string is the shortest repr of, else None (``"0.1"`` yes; ``"1/3"``, 40 digits, ``"abc"`` no)."""
    try:
        number = float(value)
    except ValueError:
        return None
    return number if repr(number) == value.strip() and not math.isnan(number) else None


def differences(expected: Any, fresh: Any, path: str = "", tolerance: float = RECORDED_TOLERANCE) -> list[str]:
    """The places where the parsed JSON value ``fresh`` differs from the recorded ``expected``: floats (and strings
    that are a float's shortest repr) under :func:`close`, everything else exactly; one line per difference, naming
    its path.

    Parameters
    ----------
    expected, fresh : JSON values (dict, list, str, int, float, bool, None)
        The recorded value and the one computed now.
    path : str
        The name of the value, prefixed to the paths of the differences.
    tolerance : float
        The tolerance of :func:`close`.

    Returns
    -------
    list of str
        Empty when the two match.

    Examples
    --------
    >>> differences({"a": [1.0, 2]}, {"a": [1.0, 3], "b": 0})
    ['a[1]: 3 differs from the recorded 2', 'b: not recorded']
    """
    where = path or "<top>"
    if isinstance(expected, bool) or isinstance(fresh, bool) or expected is None or fresh is None:
        return (
            []
            if expected is fresh or (type(expected) is type(fresh) and expected == fresh)
            else [f"{where}: {fresh!r} differs from the recorded {expected!r}"]
        )
    if isinstance(expected, float) and isinstance(fresh, float):
        if close(expected, fresh, tolerance):
            return []
        return [
            f"{where}: {fresh!r} differs from the recorded {expected!r} by {abs(fresh - expected):.3g} "
            f"(tolerance {tolerance:.3g})"
        ]
    if isinstance(expected, str) and isinstance(fresh, str):
        a, b = _float_text(expected), _float_text(fresh)
        if a is not None and b is not None:
            return differences(a, b, path, tolerance)
        return [] if expected == fresh else [f"{where}: {fresh!r} differs from the recorded {expected!r}"]
    if isinstance(expected, dict) and isinstance(fresh, dict):
        out: list[str] = []
        for key in sorted(set(expected) | set(fresh), key=str):
            name = f"{path}.{key}" if path else str(key)
            if key not in fresh:
                out.append(f"{name}: recorded, not made")
            elif key not in expected:
                out.append(f"{name}: not recorded")
            else:
                out.extend(differences(expected[key], fresh[key], name, tolerance))
        return out
    if isinstance(expected, list) and isinstance(fresh, list):
        if len(expected) != len(fresh):
            return [f"{where}: {len(fresh)} entries, recorded {len(expected)}"]
        return [
            line
            for i, (e, f) in enumerate(zip(expected, fresh, strict=True))
            for line in differences(e, f, f"{path}[{i}]", tolerance)
        ]
    if type(expected) is type(fresh) and expected == fresh:
        return []
    return [f"{where}: {fresh!r} differs from the recorded {expected!r}"]


def text_differences(expected: str, fresh: str, name: str = "", tolerance: float = RECORDED_TOLERANCE) -> list[str]:
    """The differences of a text file (a PRISM program, a DRN file) from its recorded version: the same lines with
    the same words, numbers with a fraction or an exponent under :func:`close`, integers exactly.

    Examples
    --------
    >>> text_differences("s 0\\n 1 : 0.3", "s 0\\n 1 : 0.30000000000000004")
    []
    >>> text_differences("s 0", "s 1", "m.drn")
    ['m.drn line 1: integer 1 differs from the recorded 0']
    """
    lines_e, lines_f = expected.splitlines(), fresh.splitlines()
    if len(lines_e) != len(lines_f):
        return [f"{name}: {len(lines_f)} lines, recorded {len(lines_e)}"]
    out = []
    for number, (e, f) in enumerate(zip(lines_e, lines_f, strict=True), start=1):
        where = f"{name} line {number}"
        if _FLOAT_TOKEN.sub("#", e) != _FLOAT_TOKEN.sub("#", f):
            out.append(f"{where}: {f!r} differs from the recorded {e!r}")
            continue
        for te, tf in zip(_FLOAT_TOKEN.findall(e), _FLOAT_TOKEN.findall(f), strict=True):
            if re.fullmatch(r"[-+]?\d+", te) or re.fullmatch(r"[-+]?\d+", tf):
                if te != tf:
                    out.append(f"{where}: integer {tf} differs from the recorded {te}")
            elif not close(float(te), float(tf), tolerance):
                out.append(f"{where}: {tf} differs from the recorded {te} (tolerance {tolerance:.3g})")
    return out


def environment() -> dict[str, Any]:
    """Where numbers are made: Python, numpy, scipy, the BLAS libraries and the CPU's SIMD features that numpy
    dispatches to (those found, and those switched off by ``NPY_DISABLE_CPU_FEATURES``).

    Examples
    --------
    >>> sorted(environment())[:3]
    ['blas', 'machine', 'npy_disable_cpu_features']
    """
    import importlib
    import os

    import numpy as np
    import scipy
    from threadpoolctl import threadpool_info

    try:  # numpy >= 2 (where numpy.show_runtime reads them)
        umath = importlib.import_module("numpy._core._multiarray_umath")
    except ImportError:  # numpy 1.26
        umath = importlib.import_module("numpy.core._multiarray_umath")

    return {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "simd_baseline": list(umath.__cpu_baseline__),
        "simd_dispatched": sorted(f for f in umath.__cpu_dispatch__ if umath.__cpu_features__.get(f)),
        "npy_disable_cpu_features": os.environ.get("NPY_DISABLE_CPU_FEATURES", ""),
        "blas": [
            {key: info.get(key) for key in ("internal_api", "version", "architecture", "num_threads")}
            for info in threadpool_info()
            if info.get("user_api") == "blas"
        ],
    }
