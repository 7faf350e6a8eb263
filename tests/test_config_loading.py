"""The one mapping-to-dataclass loader: types, nesting, base values and one-line errors."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from hipose_bop.config_loading import check_value, load_dataclass


@dataclass(frozen=True)
class Inner:
    sigma_mm: float = 1.0
    count: int = 2

    def __post_init__(self) -> None:
        if self.sigma_mm < 0:
            raise ValueError(f"Inner.sigma_mm must be >= 0; got {self.sigma_mm}")


@dataclass(frozen=True)
class Outer:
    name: str = "x"
    flag: bool = False
    ids: list[int] | None = None
    K: tuple[float, ...] = (1.0,)
    pair: tuple[int, int] = (0, 1)
    weights: Path | str | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    inner: Inner = field(default_factory=Inner)


def test_values_are_checked_and_converted() -> None:
    cfg = load_dataclass(Outer, {"name": "a", "flag": True, "ids": [1, 2], "K": [1, 2.5], "pair": [3, 4],
                                 "weights": "timm", "extra": {"k": [1]}, "inner": {"sigma_mm": 2}}, source="f.yaml")
    assert cfg == Outer("a", True, [1, 2], (1.0, 2.5), (3, 4), "timm", {"k": [1]}, Inner(2.0, 2))
    assert isinstance(cfg.K[0], float) and isinstance(cfg.inner.sigma_mm, float)  # int -> float
    assert isinstance(cfg.weights, str)  # a str stays a str in `Path | str`
    assert load_dataclass(Outer, None, source="f") == Outer()
    assert check_value("a/b", Path, "w") == Path("a/b")


def test_base_keeps_the_fields_not_given() -> None:
    base = Outer(name="preset", pair=(5, 6))
    assert load_dataclass(Outer, {"flag": True}, source="f", base=base) == Outer(name="preset", flag=True, pair=(5, 6))


@pytest.mark.parametrize(("data", "message"), [
    ({"nmae": 1}, "f.yaml: unknown key 'nmae'; expected one of ['name', 'flag', 'ids', 'K', 'pair', 'weights', "
                  "'extra', 'inner']"),
    ({"a": 1, "b": 2}, "f.yaml: unknown keys 'a', 'b'; expected one of"),
    ({"inner": {"sigma": 1}}, "f.yaml: unknown key 'inner.sigma'; expected one of ['sigma_mm', 'count']"),
    ({"flag": 1}, "f.yaml: flag: expected true/false, got 1"),
    ({"inner": {"count": True}}, "f.yaml: inner.count: expected an integer, got True"),
    ({"inner": {"count": 2.0}}, "f.yaml: inner.count: expected an integer, got 2.0"),
    ({"ids": [1, "x"]}, "f.yaml: ids[1]: expected an integer, got 'x'"),
    ({"ids": 3}, "f.yaml: ids: expected a list, got 3"),
    ({"pair": [1, 2, 3]}, "f.yaml: pair: expected a list of 2 items, got [1, 2, 3]"),
    ({"K": ["a"]}, "f.yaml: K[0]: expected a number, got 'a'"),
    ({"name": None}, "f.yaml: name: expected a string, got None"),
    ({"inner": 3}, "f.yaml: inner: expected a mapping of Inner fields, got 3"),
    ({"inner": {"sigma_mm": -1}}, "f.yaml: Inner.sigma_mm must be >= 0; got -1.0"),
    ({"extra": [1]}, "f.yaml: extra: expected a mapping, got [1]"),
])
def test_one_line_errors_name_file_key_and_form(data: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError) as info:
        load_dataclass(Outer, data, source="f.yaml")
    text = str(info.value)
    assert text.startswith(message) and "\n" not in text, text


def test_top_level_not_a_mapping_and_long_values_cut() -> None:
    with pytest.raises(ValueError, match=r"^cfg\.yaml: top level: expected a mapping of Outer fields, got \[1, 2\]$"):
        load_dataclass(Outer, [1, 2], source="cfg.yaml")
    with pytest.raises(ValueError) as info:
        load_dataclass(Outer, {"name": list(range(1000))}, source="f")
    assert len(str(info.value)) < 200 and str(info.value).endswith("...")
