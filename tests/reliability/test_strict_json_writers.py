"""Every JSON the toolkit writes is strict JSON (issue #16, class 3): no `NaN` / `Infinity` tokens.

Checked on the source: each `json.dump` / `json.dumps` call in the package, the benchmarks and the
scripts passes `allow_nan=False`, or goes through `hipose_bop.data.io.dumps_strict` (which maps
non-finite numbers to null). Calls whose text only feeds a hash (`.encode()`, `h.update(...)`,
`hashlib.sha256(...)`) write nothing and are exempt.
"""

from __future__ import annotations

import ast
import json
import math
from pathlib import Path

import pytest

from hipose_bop.data.io import dumps_strict, save_json_atomic

REPO = Path(__file__).resolve().parents[2]
SOURCES = sorted([*REPO.joinpath("hipose_bop").rglob("*.py"), *REPO.joinpath("benchmarks").glob("*.py"),
                  *REPO.joinpath("scripts").rglob("*.py")])
HASH_CALLS = {"update", "sha256", "md5", "blake2b"}


def _non_strict_json_calls(path: Path) -> list[int]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    parents: dict[ast.AST, ast.AST] = {}
    for node in ast.walk(tree):
        for child in ast.iter_child_nodes(node):
            parents[child] = node
    bad = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and node.func.attr in ("dump", "dumps") and isinstance(node.func.value, ast.Name)
                and node.func.value.id == "json"):
            continue
        strict = any(k.arg == "allow_nan" and isinstance(k.value, ast.Constant) and k.value.value is False
                     for k in node.keywords)
        parent = parents.get(node)
        hashed = (isinstance(parent, ast.Attribute) and parent.attr == "encode") or (
            isinstance(parent, ast.Call) and isinstance(parent.func, (ast.Attribute, ast.Name))
            and getattr(parent.func, "attr", getattr(parent.func, "id", None)) in HASH_CALLS)
        if not strict and not hashed:
            bad.append(node.lineno)
    return bad


def test_every_json_writer_is_strict() -> None:
    offenders = [f"{p.relative_to(REPO)}:{line}" for p in SOURCES if p.name != "io.py" or p.parent.name != "data"
                 for line in _non_strict_json_calls(p)]
    assert not offenders, f"json.dump(s) without allow_nan=False (use dumps_strict): {offenders}"


def test_the_scan_finds_a_non_strict_call(tmp_path: Path) -> None:
    sample = tmp_path / "sample.py"
    sample.write_text("import json, hashlib\njson.dumps({})\nhashlib.sha256(json.dumps([]).encode())\n"
                      "json.dump({}, f, allow_nan=False)\n")
    assert _non_strict_json_calls(sample) == [2]


@pytest.mark.parametrize("value", [math.inf, -math.inf, math.nan])
def test_non_finite_numbers_become_null_or_are_refused(tmp_path: Path, value: float) -> None:
    assert json.loads(dumps_strict({"time": value})) == {"time": None}
    with pytest.raises(ValueError, match="where.json"):
        dumps_strict({"time": value}, nonfinite="error", where="where.json")
    out = tmp_path / "scores.json"
    save_json_atomic(out, {"a": [1.0, value]})
    json.loads(out.read_text(), parse_constant=lambda token: pytest.fail(f"non-strict token {token}"))
