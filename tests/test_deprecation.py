"""Old spellings kept for one release: each warns once per call, names the new spelling and points at the
caller; both spellings at once are refused."""

from __future__ import annotations

import dataclasses
import inspect
import warnings
from pathlib import Path

import pytest

from hipose_bop.deprecation import deprecated_alias, renamed_attribute, renamed_keywords


def _new(x: int, *, scale: int = 1) -> int:
    return x * scale


@renamed_keywords(dataset_root="datasets_root")
def _reader(datasets_root: str, name: str = "lmo") -> str:
    return f"{datasets_root}/{name}"


@renamed_keywords(dataset_root="datasets_root")
@dataclasses.dataclass(frozen=True)
class _Config:
    datasets_root: Path
    dataset: str = "lmo"

    dataset_root = renamed_attribute("dataset_root", "datasets_root")


def test_alias_warns_at_the_caller_and_forwards_everything() -> None:
    old = deprecated_alias(_new, "pkg.old_name", "NewName.method")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")  # the project's pytest config ignores DeprecationWarning
        assert old(3, scale=2) == 6
    assert [w.category for w in caught] == [DeprecationWarning]
    assert str(caught[0].message) == ("pkg.old_name() is deprecated and will be removed in the next release: "
                                      "use NewName.method()")
    assert caught[0].filename == __file__
    assert old.__name__ == "old_name" and inspect.signature(old) == inspect.signature(_new)


def test_renamed_keyword_of_a_function() -> None:
    assert _reader("d") == _reader(datasets_root="d") == "d/lmo"
    expected = r"_reader\(dataset_root=\.\.\.\) is deprecated.*use datasets_root="
    with pytest.warns(DeprecationWarning, match=expected) as got:
        assert _reader(dataset_root="d", name="x") == "d/x"
    assert got[0].filename == __file__
    with pytest.raises(TypeError, match="both 'datasets_root' and its deprecated spelling 'dataset_root'"):
        _reader(dataset_root="d", datasets_root="e")
    assert list(inspect.signature(_reader).parameters) == ["datasets_root", "name"]


def test_renamed_field_of_a_dataclass() -> None:
    with pytest.warns(DeprecationWarning, match=r"_Config\(dataset_root=\.\.\.\)"):
        config = _Config(dataset_root=Path("d"))
    assert config == _Config(Path("d")) and dataclasses.asdict(config) == {"datasets_root": Path("d"), "dataset": "lmo"}
    assert dataclasses.replace(config, dataset="x").datasets_root == Path("d")
    with pytest.warns(DeprecationWarning, match=r"_Config\.dataset_root is deprecated.*use \.datasets_root"):
        assert config.dataset_root == Path("d")
    assert [f.name for f in dataclasses.fields(_Config)] == ["datasets_root", "dataset"]


def test_run_config_keeps_the_old_keyword() -> None:
    from hipose_bop.pipeline.run import RunConfig

    with pytest.warns(DeprecationWarning, match="use datasets_root="):
        old = RunConfig(dataset_root=Path("d"), dataset="demo", checkpoints=Path("c"), out_dir=Path("o"))
    assert old == RunConfig(datasets_root=Path("d"), dataset="demo", checkpoints=Path("c"), out_dir=Path("o"))
