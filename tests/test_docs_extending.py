"""docs/extending.md: its tested examples run as they stand (each in a fresh namespace, with the
tables it extends restored afterwards)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from hipose_bop.eval import error_types
from hipose_bop.solvers import variants

DOC = Path(__file__).resolve().parents[1] / "docs" / "extending.md"
EXAMPLE = re.compile(r"<!-- example: (?P<name>[\w-]+) -->\n```python\n(?P<code>.*?)\n```", re.S)


def _examples() -> dict[str, str]:
    return {m["name"]: m["code"] for m in EXAMPLE.finditer(DOC.read_text())}


def test_the_doc_has_its_tested_examples() -> None:
    assert set(_examples()) == {"solver-variant", "metric"}


@pytest.mark.parametrize("name", ["solver-variant", "metric"])
def test_example_runs(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    # The examples extend the package's tables; the originals come back after the test.
    monkeypatch.setattr(variants, "VARIANT_PATTERNS", variants.VARIANT_PATTERNS)
    monkeypatch.setattr(error_types, "ERROR_TYPES", dict(error_types.ERROR_TYPES))
    exec(compile(_examples()[name], f"{DOC}:{name}", "exec"), {"__name__": f"extending_{name}"})
