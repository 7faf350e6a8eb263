"""One spelling of the datasets-root option: `--datasets-root` everywhere, `--dataset-root` a hidden alias."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from hipose_bop.cli import build_parser, main


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def _root_commands() -> dict[str, argparse.ArgumentParser]:
    """Every subcommand that takes a datasets root, with its parser."""
    return {name: sub for name, sub in _subparsers().items()
            if any(a.dest == "datasets_root" for a in sub._actions)}


# Commands that took `--dataset-root` before the rename, and some that always took `--datasets-root`.
EXPECTED = {"encode", "import-codes", "code-labels", "plot-codes", "evaluate", "targets", "gt-coco", "evaluate-coco",
            "compare-detections", "visualize", "make-demo", "validate-dataset", "gt-info", "inspect",
            "compare-solvers", "solver-study", "predict", "run", "demo", "reproduce-tables"}


def test_every_dataset_command_takes_the_one_spelling() -> None:
    commands = _root_commands()
    assert EXPECTED <= set(commands)
    for name, sub in commands.items():
        flags = {flag for a in sub._actions if a.dest == "datasets_root" for flag in a.option_strings}
        assert flags == {"--datasets-root", "--dataset-root"}, name
        other = {flag for a in sub._actions for flag in a.option_strings if "root" in flag} - flags
        assert not other, (name, other)


def test_help_shows_only_datasets_root() -> None:
    for name, sub in _root_commands().items():
        text = sub.format_help()
        assert "--datasets-root" in text, name
        assert "--dataset-root" not in text, name


@pytest.mark.parametrize("flag", ["--datasets-root", "--dataset-root"])
def test_both_spellings_parse_to_the_same_path(flag: str) -> None:
    parser = build_parser()
    args = parser.parse_args(["targets", flag, "some/root", "--dataset", "lmo"])
    assert args.datasets_root == Path("some/root")
    args = parser.parse_args(["make-demo", flag, "elsewhere"])
    assert args.datasets_root == Path("elsewhere")


def test_defaults_and_required_are_kept() -> None:
    parser = build_parser()
    assert parser.parse_args(["make-demo"]).datasets_root == Path("datasets")
    assert parser.parse_args(["reproduce-tables"]).datasets_root == Path("datasets")
    with pytest.raises(SystemExit):
        parser.parse_args(["targets", "--dataset", "lmo"])
    with pytest.raises(SystemExit):  # not both at once
        parser.parse_args(["targets", "--datasets-root", "a", "--dataset-root", "b", "--dataset", "lmo"])


def test_both_spellings_run_the_same_command(lmo_frame_root: Path, capsys: pytest.CaptureFixture[str]) -> None:
    outputs, errors = [], []
    for flag in ("--datasets-root", "--dataset-root"):
        assert main(["inspect", flag, str(lmo_frame_root), "--dataset", "lmo"]) == 0
        captured = capsys.readouterr()
        outputs.append(json.loads(captured.out))
        errors.append(captured.err)
    assert outputs[0] == outputs[1]
    assert errors[0] == ""
    assert errors[1] == ("hipose-bop inspect: warning: --dataset-root is deprecated and will be removed in the next "
                         "release; use --datasets-root\n")
    assert outputs[0]["splits"]["test"] == {"layout": "scenewise", "scenes": 1, "images": 1}


def test_bop_path_is_the_default_datasets_root(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """As in the BOP toolkit (config.datasets_path), $BOP_PATH stands in for a required --datasets-root;
    an explicit --datasets-root still wins, and without either the option stays required."""
    monkeypatch.setenv("BOP_PATH", str(tmp_path / "bop"))
    evaluate = _subparsers()["evaluate"]
    assert evaluate.parse_args(["x.csv"]).datasets_root == tmp_path / "bop"
    assert evaluate.parse_args(["x.csv", "--datasets-root", "other"]).datasets_root == Path("other")
    monkeypatch.delenv("BOP_PATH")
    with pytest.raises(SystemExit):
        _subparsers()["evaluate"].parse_args(["x.csv"])
