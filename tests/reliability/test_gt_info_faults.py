"""``gt-info`` writes a scene whole or not at all: a failure at the second image leaves image 1's masks
and the old ``scene_gt_info.json`` untouched, and a depth PNG of the wrong size is refused."""

from __future__ import annotations

import os
import stat
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from .conftest import CliResult, changed, snapshot

SCENE = "demo/test/000000"


def _gt_info(cli: Callable[..., CliResult], root: Path) -> CliResult:
    return cli("gt-info", "--datasets-root", root, "--dataset", "demo", "--split", "test", "--quiet")


def _small_depth(path: Path) -> None:
    import imageio.v2 as imageio

    imageio.imwrite(path, np.full((240, 320), 5000, np.uint16))  # half the camera's 640x480


def _truncated(path: Path) -> None:
    path.write_bytes(path.read_bytes()[:200])


@pytest.mark.parametrize("breaker", [_small_depth, _truncated], ids=["wrong_size", "truncated"])
def test_failure_at_the_second_image_changes_nothing(breaker: Callable[[Path], None], demo_root: Path,
                                                     cli: Callable[..., CliResult]) -> None:
    scene = demo_root / SCENE
    # Make the stored outputs differ from what gt-info would write, so a partial rewrite would show.
    (scene / "scene_gt_info.json").write_text((scene / "scene_gt_info.json").read_text() + "\n")
    first_mask = scene / "mask" / "000000_000000.png"
    import imageio.v2 as imageio

    imageio.imwrite(first_mask, np.zeros((480, 640), np.uint8))
    depth = scene / "depth" / "000001.png"
    breaker(depth)
    before = snapshot(demo_root)
    result = _gt_info(cli, demo_root)
    assert result.rc == 2 and str(depth) in result.err and "Traceback" not in result.err, result.err
    if breaker is _small_depth:
        assert "expected the camera's 640x480" in result.err
    assert changed(before, snapshot(demo_root)) == []


def test_success_rewrites_only_the_scene_outputs_with_the_user_mode(demo_root: Path,
                                                                     cli: Callable[..., CliResult]) -> None:
    scene = demo_root / SCENE
    (scene / "mask" / "000000_000099.png").write_bytes(b"stale")  # not of any GT: the swap drops it
    before = snapshot(demo_root)
    result = _gt_info(cli, demo_root)
    assert result.rc == 0, result.err
    after = snapshot(demo_root)
    allowed = ("mask", "mask_visib", "scene_gt_info.json")
    assert all(p.startswith(f"{SCENE}/") and p[len(SCENE) + 1:].split("/")[0] in allowed
               for p in changed(before, after)), changed(before, after)
    assert not (scene / "mask" / "000000_000099.png").exists()
    assert not [p for p in scene.iterdir() if p.name.startswith(".")], "staging left behind"
    written = scene / "scene_gt_info.json"
    assert stat.S_IMODE(written.stat().st_mode) == 0o666 & ~_umask()


def _umask() -> int:
    import os

    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def test_a_commit_cut_short_is_finished_by_the_next_run(demo_root: Path, demo_root_ro: Path, tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch,
                                                        cli: Callable[..., CliResult]) -> None:
    """A kill between the renames of a commit (mask/ swapped, mask_visib/ and the JSON not yet) is rolled
    forward from the journal, so the scene ends fully new, never mixed."""
    import shutil

    from hipose_bop.data import gt_info

    assert _gt_info(cli, demo_root).rc == 0
    expected = {k: v for k, v in snapshot(demo_root / SCENE).items() if k.split("/")[0] in ("mask", "mask_visib")
                or k == "scene_gt_info.json"}
    crashed = tmp_path / "crashed"
    shutil.copytree(demo_root_ro, crashed)
    scene = crashed / SCENE
    (scene / "scene_gt_info.json").write_text((scene / "scene_gt_info.json").read_text() + "\n")  # differs
    real_replace = os.replace

    def dying_replace(src: object, dst: object) -> None:
        if Path(str(dst)).name == "mask_visib" and Path(str(src)).name.startswith(".mask_visib.stage"):
            raise KeyboardInterrupt("killed mid-commit")
        real_replace(src, dst)

    monkeypatch.setattr(gt_info.os, "replace", dying_replace)
    monkeypatch.setattr(gt_info._SceneStage, "__exit__", lambda self, *exc: None)  # a kill runs no cleanup
    assert _gt_info(cli, crashed).rc == 130
    monkeypatch.undo()
    assert (scene / ".gt_info.journal").is_file()
    gt_info._recover(scene)  # what the next gt-info run does first
    got = {k: v for k, v in snapshot(scene).items() if k.split("/")[0] in ("mask", "mask_visib")
           or k == "scene_gt_info.json"}
    assert got == expected
    assert not [p.name for p in scene.iterdir() if p.name.startswith(".")]
