"""The one CLI error boundary: unreadable checkpoints, non-UTF-8 inputs and other user errors give one
line naming the file and exit 2; a real bug gives a traceback with a hint to report it; outputs get
the user's umask; a folder named like a preset does not shadow the preset."""

from __future__ import annotations

import os
import pickle
import stat
from collections.abc import Callable
from pathlib import Path

import pytest
import torch

from hipose_bop.results import load_bop19_csv, save_bop19_csv_atomic

from .conftest import TEST_DATA, CliResult, changed, snapshot


class _Evil:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple:
        return (os.system, (f"touch {self.marker}",))


def _write_checkpoints(folder: Path) -> dict[str, Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = {name: folder / f"{name}.pt" for name in
             ("empty", "random", "truncated", "evil_pickle", "plain_pickle", "no_keys", "bad_state", "folder")}
    paths["empty"].write_bytes(b"")
    paths["random"].write_bytes(bytes(range(256)) * 8)
    torch.save({"model_state_dict": {"w": torch.zeros(3)}, "meta": {}}, paths["truncated"])
    paths["truncated"].write_bytes(paths["truncated"].read_bytes()[:300])
    torch.save({"model_state_dict": _Evil(folder / "PWNED"), "meta": {}}, paths["evil_pickle"])
    paths["plain_pickle"].write_bytes(pickle.dumps({"model_state_dict": 1}))
    torch.save({"weights": torch.zeros(3)}, paths["no_keys"])
    torch.save({"model_state_dict": {"nonsense": torch.zeros(3)},
                "meta": {"net_config": {"preset": "demo_tiny"}, "obj_ids": [1]}}, paths["bad_state"])
    paths["folder"].mkdir()
    return paths


CHECKPOINT_CASES = ["empty", "random", "truncated", "evil_pickle", "plain_pickle", "no_keys", "bad_state", "folder"]


@pytest.mark.parametrize("command", ["predict", "run"])
def test_unreadable_checkpoints(command: str, tmp_path: Path, demo_root_ro: Path,
                                cli: Callable[..., CliResult]) -> None:
    paths = _write_checkpoints(tmp_path / "ck")
    for case in CHECKPOINT_CASES:
        before = snapshot(tmp_path)
        result = cli(command, "--datasets-root", demo_root_ro, "--dataset", "demo", "--checkpoints", paths[case],
                     "--out-dir", tmp_path / "out", "--detections", "gt", "--no-progress")
        lines = [ln for ln in result.err.splitlines() if ln.strip()]
        assert result.rc == 2, (case, result.err)
        assert len(lines) == 1 and "Traceback" not in result.err and str(paths[case]) in lines[0], (case, result.err)
        assert changed(before, snapshot(tmp_path)) == [], case
    assert not (tmp_path / "ck" / "PWNED").exists()


def test_converter_names_an_empty_checkpoint(tmp_path: Path) -> None:
    from hipose_bop.model.convert import CheckpointError, load_checkpoint_file

    empty = tmp_path / "e.pth"
    empty.write_bytes(b"")
    with pytest.raises(CheckpointError, match=str(empty)):
        load_checkpoint_file(empty)


def _latin1(path: Path, text: str) -> Path:
    path.write_bytes(text.encode("latin-1"))
    return path


def test_non_utf8_inputs_name_their_file(tmp_path: Path, lmo_root: Path, cli: Callable[..., CliResult]) -> None:
    yaml_cfg = _latin1(tmp_path / "train.yaml", "name: caf\xe9\n")
    demo_cfg = _latin1(tmp_path / "demo.yaml", "name: caf\xe9\n")
    runs = _latin1(tmp_path / "runs.yaml", "runs: [caf\xe9]\n")
    targets = _latin1(tmp_path / "targets.json", '[{"obj_id": "\xe9"}]')
    dets = tmp_path / "dets.json"
    dets.write_text('{"2/3": []}')
    csv_a = _latin1(tmp_path / "a_lmo-test.csv", "scene_id,im_id,obj_id,score,R,t,time\n\xe9\n")
    cases = [
        (yaml_cfg, ("train", "--config", yaml_cfg)),
        (demo_cfg, ("make-demo", "--datasets-root", tmp_path / "dsr", "--config", demo_cfg, "--quiet")),
        (runs, ("reproduce-tables", "--runs", runs, "--results", tmp_path / "r", "--reports", tmp_path / "rep")),
        (targets, ("detections", dets, "--targets", targets)),
        (csv_a, ("merge-results", csv_a, "-o", tmp_path / "m_lmo-test.csv")),
        (csv_a, ("evaluate", csv_a, "--datasets-root", lmo_root, "--quiet")),
    ]
    before = snapshot(tmp_path)
    for path, args in cases:
        result = cli(*args)
        lines = [ln for ln in result.err.splitlines() if ln.strip()]
        assert result.rc == 2, (args, result.err)
        assert lines and str(path) in lines[-1] and "Traceback" not in result.err, (args, result.err)
    assert changed(before, snapshot(tmp_path)) == []


def test_a_real_bug_shows_a_traceback_and_a_hint(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                                 cli: Callable[..., CliResult]) -> None:
    import hipose_bop.results

    def broken(*args: object, **kwargs: object) -> None:
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(hipose_bop.results, "validate_bop19_csv", broken)
    result = cli("check-submission", tmp_path / "x_lmo-test.csv")
    assert result.rc == 1
    assert "Traceback" in result.err and "ZeroDivisionError" in result.err and "please report" in result.err


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.mark.parametrize("umask", [0o022, 0o027])
def test_outputs_get_the_users_umask(umask: int, tmp_path: Path, cli: Callable[..., CliResult]) -> None:
    from hipose_bop.data.io import atomic_write, save_json_atomic
    from hipose_bop.detections import DetectionSet, save_detections_coco_atomic

    previous = os.umask(umask)
    try:
        rows = load_bop19_csv(TEST_DATA / "lmo_test_gt_bop19.csv")
        a = save_bop19_csv_atomic(tmp_path / "a_lmo-test.csv", rows)
        assert cli("merge-results", a, "-o", tmp_path / "m_lmo-test.csv").rc == 0
        save_json_atomic(tmp_path / "x.json", {"a": 1})
        with atomic_write(tmp_path / "y.txt") as handle:
            handle.write("y")
        save_detections_coco_atomic(tmp_path / "d.json", DetectionSet([], {}, "coco", "x", 0))
        for name in ("a_lmo-test.csv", "m_lmo-test.csv", "x.json", "y.txt", "d.json"):
            assert _mode(tmp_path / name) == 0o666 & ~umask, name
        assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp file left
    finally:
        os.umask(previous)


def test_a_folder_named_demo_does_not_shadow_the_preset(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                        cli: Callable[..., CliResult]) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "demo").mkdir()
    result = cli("train", "--config", "demo", "--print-config")
    assert result.rc == 0, result.err
    assert "schedule" in result.out
    folder = cli("train", "--config", "./demo")
    assert folder.rc == 2 and "is a folder" in folder.err
