"""Run the tests that depend on floating-point rounding under the other vector paths numpy has on this machine.

    python .ci/vector_paths.py PYTHON TEST [TEST ...]

For the interpreter PYTHON (a virtual environment's), the SIMD groups numpy dispatches to here are read; then the
tests run once per other path, with ``NPY_DISABLE_CPU_FEATURES`` switching off the dispatched groups above the
lowest one found (when there are two or more), and all of them (numpy's compiled baseline). Each run first checks,
in a fresh interpreter under the same setting, that the switched-off groups are really off, and prints numpy's
``show_runtime()`` SIMD report. OpenBLAS's own settings (``OPENBLAS_CORETYPE``, ``OPENBLAS_L2_SIZE``) are left as
the machine has them. Exits non-zero when a setting did not take effect or a run failed.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

FEATURES = """
import json, numpy
try:
    from numpy._core._multiarray_umath import __cpu_baseline__ as b, __cpu_dispatch__ as d, __cpu_features__ as f
except ImportError:
    from numpy.core._multiarray_umath import __cpu_baseline__ as b, __cpu_dispatch__ as d, __cpu_features__ as f
print(json.dumps({"numpy": numpy.__version__, "baseline": list(b), "found": [x for x in d if f.get(x)]}))
"""


def features(python: str, disabled: str) -> dict:
    env = {**os.environ, "NPY_DISABLE_CPU_FEATURES": disabled}
    return json.loads(
        subprocess.run([python, "-c", FEATURES], env=env, check=True, capture_output=True, text=True).stdout
    )


def plans(found: list[str]) -> list[list[str]]:
    """The groups to switch off for each other path: all above the lowest found, and all found."""
    out = []
    if len(found) > 1:
        out.append(found[1:])
    if found:
        out.append(found)
    return out


def main(argv: list[str]) -> int:
    python, tests = argv[0], argv[1:]
    here = features(python, "")
    print(f"numpy {here['numpy']}: baseline {' '.join(here['baseline'])}; dispatched here: {' '.join(here['found'])}")
    if not plans(here["found"]):
        print("numpy dispatches to no SIMD group above its baseline on this machine: no other vector path to run")
    failed = 0
    for off in plans(here["found"]):
        setting = " ".join(off)
        now = features(python, setting)
        still = sorted(set(off) & set(now["found"]))
        print(
            f"\n+ NPY_DISABLE_CPU_FEATURES='{setting}': dispatched now: {' '.join(now['found']) or '(baseline only)'}"
        )
        if still:
            print(f"the setting did not take effect: {', '.join(still)} still dispatched")
            return 1
        env = {**os.environ, "NPY_DISABLE_CPU_FEATURES": setting}
        subprocess.run([python, "-c", "import numpy; numpy.show_runtime()"], env=env, check=True)
        failed |= subprocess.run([python, "-m", "pytest", "-q", "-p", "no:cacheprovider", *tests], env=env).returncode
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
