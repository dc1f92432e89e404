"""Fuzz surfaces of files: model files mutated as JSON text and as dicts, and theta files (``.npy``, ``.json``)."""

from __future__ import annotations

import copy
import io as stdio
import json
import random
import re
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from ._fuzz_base import BASES, check_problem, deep_list, doc_example, refusal, run_cli

#: Numbers as they may be written in a model file (JSON text).
NUMBER_TEXTS = (
    "1e999",
    "-0",
    "1e-400",
    "NaN",
    "Infinity",
    "-Infinity",
    "7" * 5000,
    "1" + "0" * 400,
    "0.5000000001",
    "1.0000000001",
    '"\u0661/\u0662"',
    '"\uff11/\uff12"',
    '"1_0/2_0"',
    '"1/0"',
    '" 1/2"',
    "[[[0.5]]]",
    "null",
    "true",
    '"1e-999999"',
    "{}",
    "[]",
    '"0.5"',
    "0.5",
    "1",
    "0",
    '"1/3"',
    "2",
    "-1",
    '"0x1p-1"',
    '"nan"',
    '"inf"',
    '"1/2/3"',
    '"1e5/1e5"',
    "1E-3",
    '"." ',
    "0.25",
)
#: Strings as they may be written in a model file (JSON text).
STRING_TEXTS = (
    '""',
    '" "',
    '"goal "',
    '" goal"',
    '"\\u0000"',
    '"\\ud800"',
    '"X"',
    '"G"',
    '"true"',
    '"U"',
    '"a|b"',
    '"*"',
    '"' + "x" * 1000 + '"',
    '"goal|x"',
    '"\\t"',
    '"q0"',
    '"nominal"',
    '"look"',
    '"tau"',
    '"g"',
    '"F a"',
    '"g &"',
    '"!" ',
    '"(((("',
    '"' + "!" * 500 + 'g"',
    '"exact-perception/2"',
)
#: Python values a dict-shaped model file may hold.
VALUES: tuple[object, ...] = (
    None,
    True,
    False,
    0,
    1,
    -1,
    2,
    10**400,
    0.5,
    1 + 1e-10,
    float("nan"),
    float("inf"),
    -0.0,
    "1e999",
    "1e-400",
    "",
    " ",
    "goal ",
    "\x00",
    "\ud800",
    "X",
    "true",
    "1/3",
    "1/0",
    [],
    {},
    [[[[]]]],
    [0.5],
    {"a": 1},
    "nominal",
    "q0",
    "tau",
    "g",
    "*",
    "!g",
    "g & tau",
    "(" * 200 + "g" + ")" * 200,
    "!" * 500 + "g",
)

#: Numbers a valid file may hold in place of another (a mutation that keeps many files valid).
BENIGN_NUMBERS = ("0.5", '"1/2"', "1", "0", '"0.50"', "5e-1", '"2/4"')


def generate_model_text(rng: random.Random) -> str:
    text = json.dumps(rng.choice(BASES)(), indent=1)
    if rng.random() < 0.3:  # benign: swap numbers for equal or other valid ones, so that some files stay valid
        spots = _token_spans(text, number=True)
        lo, hi = rng.choice(spots)
        return text[:lo] + rng.choice(BENIGN_NUMBERS) + text[hi:]
    for _ in range(rng.randint(1, 3)):
        text = _mutate_text(rng, text)
    return text


def _mutate_text(rng: random.Random, text: str) -> str:
    kind = rng.randrange(9)
    if kind <= 2:  # a number replaced by a hostile one
        spots = [m for m in _token_spans(text, number=True)]
        if spots:
            lo, hi = rng.choice(spots)
            return text[:lo] + rng.choice(NUMBER_TEXTS) + text[hi:]
    if kind <= 4:  # a string replaced
        spots = [m for m in _token_spans(text, number=False)]
        if spots:
            lo, hi = rng.choice(spots)
            return text[:lo] + rng.choice(STRING_TEXTS) + text[hi:]
    at = rng.randrange(len(text) + 1)
    if kind == 5:
        return text[:at] + text[at + rng.randint(1, 20) :]
    if kind == 6:
        return text[:at] + rng.choice('[]{}",:0123456789.e-/ \\x\u00e9\x00') + text[at:]
    if kind == 7:
        depth = rng.choice((3, 100, 1000, 100_000))
        return (
            text[:at] + "[" * depth + text[at:]
            if rng.random() < 0.5
            else text[:at] + "[" * depth + "]" * depth + text[at:]
        )
    return text[: rng.randrange(len(text) + 1)]  # truncated


def _token_spans(text: str, *, number: bool) -> list[tuple[int, int]]:

    pattern = r"-?[0-9][0-9.eE+-]*" if number else r'"(?:[^"\\]|\\.)*"'
    return [m.span() for m in re.finditer(pattern, text)]


def check_model_text(text: str) -> str:
    from ..io.model_file import load_problem

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "m.json"
        path.write_text(text, encoding="utf-8", errors="surrogatepass")
        return refusal(lambda: check_problem(load_problem(path)))


def generate_model_dict(rng: random.Random) -> dict:
    data = rng.choice(BASES)()
    if rng.random() < 0.2:  # benign: the horizon or memory changed, a row written another way
        data["defaults"][rng.choice(("horizon", "memory"))] = rng.choice((0, 1, 2))
        data["initial"] = rng.choice(({"nominal": "1/2", "adversary": "1/2"}, {"adversary": 1}, {"goal": 1.0}))
        return data
    for _ in range(rng.randint(1, 3)):
        _mutate_tree(rng, data)
    return data


def _mutate_tree(rng: random.Random, data: dict[str, Any]) -> None:
    """Walk down a random path of ``data`` and delete, duplicate or replace what it ends on."""
    node: Any = data
    path: list[tuple[Any, Any]] = []
    while isinstance(node, (dict, list)) and node and (not path or rng.random() < 0.7):
        key = rng.choice(list(node)) if isinstance(node, dict) else rng.randrange(len(node))
        path.append((node, key))
        node = node[key]
    if not path:
        return
    parent, key = path[-1]
    kind = rng.randrange(6)
    if kind == 0 and isinstance(parent, dict):
        del parent[key]
    elif kind == 1 and isinstance(parent, dict):
        parent[rng.choice(("extra", f"{key} ", str(key).upper(), "*"))] = copy.copy(parent[key])
    elif kind == 2:
        parent[key] = deep_list(rng.choice((5, 5000)))
    else:
        parent[key] = copy.deepcopy(rng.choice(VALUES))


def check_model_dict(data: dict) -> str:
    from ..io.model_file import problem_from_dict

    return refusal(lambda: check_problem(problem_from_dict(data)))


def generate_theta_file(rng: random.Random) -> tuple[str, bytes]:
    kind = rng.randrange(8)
    if kind <= 2:  # an .npy array
        shape = rng.choice(((4, 2), (4, 2), (2, 4), (0,), (), (4, 2, 1), (8, 3)))
        dtype = rng.choice((float, float, int, complex, bool, np.float32, "U3"))
        array = np.zeros(shape, dtype=dtype) if rng.random() < 0.5 else np.ones(shape, dtype=dtype)
        if rng.random() < 0.2 and array.size and array.dtype.kind == "f":
            array.flat[0] = rng.choice((np.nan, np.inf, 1e308))
        buffer = stdio.BytesIO()
        np.save(buffer, array)
        data = buffer.getvalue()
        if rng.random() < 0.2:
            data = data[: rng.randrange(len(data) + 1)]
        return ".npy", data
    if kind == 3:
        return rng.choice((".npy", ".json")), bytes(rng.randrange(256) for _ in range(rng.randint(0, 200)))
    values = rng.choice(
        (
            '"x"',
            '{"a": 1}',
            "[" * 100_000 + "]" * 100_000,
            "[[1e999, 0], [0, 0], [0, 0], [0, 0]]",
            "[[0, 0], [0, 0], [0, 0], [0, 0]]",
            "[[0, 0], [0], [0, 0], [0, 0]]",
            "",
            "null",
            "[[NaN]]",
            "[[" + "9" * 5000 + ", 0], [0, 0], [0, 0], [0, 0]]",
            '[["0", "0"]]',
            "[[true, false]]",
            "[[0.5, -0.5], [1, 2], [3, 4], [5, 6]]",
            "\u00e9",
            "[[1e-400, 0], [0, 0], [0, 0], [0, 0]]",
        )
    )
    return ".json", values.encode("utf-8")


def check_theta_file(item: tuple[str, bytes]) -> str:
    suffix, data = item
    with tempfile.TemporaryDirectory() as folder:
        model = Path(folder) / "m.json"
        model.write_text(json.dumps(doc_example()))
        theta = Path(folder) / f"theta{suffix}"
        theta.write_bytes(data)
        return run_cli(
            ["evaluate", "--model", str(model), "--horizon", "1", "--memory", "1", "--theta", str(theta), "--json"]
        )
