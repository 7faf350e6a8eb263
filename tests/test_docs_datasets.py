"""``docs/datasets.md`` shows the registry as it is: its table is the one ``hipose-bop datasets`` prints."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from hipose_bop.cli import main
from hipose_bop.data.inspect import registry_table_markdown

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("doc", ["docs/datasets.md", "README.md"])
def test_the_documented_table_is_the_registry(doc: str) -> None:
    text = (REPO / doc).read_text()
    match = re.search(r"<!-- registry-table:[^\n]*-->\n(.*?)<!-- /registry-table -->", text, re.S)
    assert match, f"{doc}: the registry-table markers are missing"
    assert match.group(1) == registry_table_markdown(), f"{doc} is stale: paste `hipose-bop datasets`"


def test_the_datasets_command_prints_one_row_per_dataset(capsys) -> None:  # type: ignore[no-untyped-def]
    from hipose_bop.dataset_registry import REGISTRY

    assert main(["datasets"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| `")]
    assert [row.split("`")[1] for row in rows] == list(REGISTRY)
