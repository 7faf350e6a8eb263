"""Derived GT does not go stale (class 2 of "no silent wrong answer"), table-driven, on the COCO oracle
dataset (tests/fixtures/oracle/coco): ``gt-coco`` records what each ``scene_gt_coco.json`` was derived from
(``scene_gt_coco.json.inputs``), ``evaluate-coco --gt auto`` recomputes a file whose inputs changed, and
``--gt file`` refuses it with the command that rewrites it; ``gt-coco`` refuses targets outside the split
and an empty result. Files the BOP toolkit wrote (no record) are recomputed in ``auto`` and read as given,
with a warning, in ``file``."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from .conftest import CliResult, changed, snapshot

ORACLE = Path(__file__).resolve().parents[1] / "fixtures" / "oracle" / "coco"
RESULTS = ORACLE / "results" / "perturbed_demo-test.json"
SCENE0 = "demo/test/000000"


@pytest.fixture()
def coco_root(tmp_path: Path) -> Path:
    root = tmp_path / "datasets"
    shutil.copytree(ORACLE / "datasets", root)
    return root


@pytest.fixture()
def results(tmp_path: Path) -> Path:
    path = tmp_path / "res" / RESULTS.name
    path.parent.mkdir()
    shutil.copy2(RESULTS, path)
    return path


def _gt_coco(cli: Callable[..., CliResult], root: Path, *extra: object) -> CliResult:
    return cli("gt-coco", "--datasets-root", root, "--dataset", "demo", "--split", "test", *extra)


def _evaluate(cli: Callable[..., CliResult], root: Path, results: Path, gt: str, out: Path,
              *extra: object) -> CliResult:
    return cli("evaluate-coco", results, "--datasets-root", root, "--gt", gt, "--out", out, *extra)


def _scores(out: Path) -> dict[str, float]:
    return json.loads((out / "scores_bop22_coco_bbox.json").read_text())


def _edit_json(rel: str, edit: Callable[[dict], None]) -> Callable[[Path], None]:
    def apply(root: Path) -> None:
        path = root / rel
        data = json.loads(path.read_text())
        edit(data)
        path.write_text(json.dumps(data))

    return apply


def _set(key: str, value: object) -> Callable[[dict], None]:
    def edit(data: dict) -> None:
        data["0"][0][key] = value

    return edit


def _edit_mask(rel: str, keep: Callable[[np.ndarray], np.ndarray]) -> Callable[[Path], None]:
    def apply(root: Path) -> None:
        import imageio.v2 as imageio

        path = root / rel
        imageio.imwrite(path, keep(imageio.imread(path)).astype(np.uint8))

    return apply


def _empty(mask: np.ndarray) -> np.ndarray:
    return np.zeros_like(mask)


def _corner(mask: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(mask)
    out = np.zeros_like(mask)
    out[ys[0], xs[0]] = 255  # one pixel left: the amodal box collapses
    return out


def _drop_annotation(data: dict) -> None:
    data["annotations"] = data["annotations"][1:]


# (input, how it changes after gt-coco wrote the file)
INPUT_EDITS: list[tuple[str, Callable[[Path], None]]] = [
    ("scene_gt_obj_id", _edit_json(f"{SCENE0}/scene_gt.json", _set("obj_id", 6))),
    ("scene_gt_info_visib_fract", _edit_json(f"{SCENE0}/scene_gt_info.json", _set("visib_fract", 0.05))),
    ("mask_visib_emptied", _edit_mask(f"{SCENE0}/mask_visib/000000_000002.png", _empty)),
    ("mask_shrunk", _edit_mask(f"{SCENE0}/mask/000000_000000.png", _corner)),
    ("output_hand_edited", _edit_json(f"{SCENE0}/scene_gt_coco.json", _drop_annotation)),
]


@pytest.mark.parametrize(("case", "edit"), INPUT_EDITS, ids=[c[0] for c in INPUT_EDITS])
def test_auto_recomputes_stale_gt(case: str, edit: Callable[[Path], None], coco_root: Path, results: Path,
                                  tmp_path: Path, cli: Callable[..., CliResult]) -> None:
    assert _gt_coco(cli, coco_root).rc == 0
    stale = json.loads((ORACLE / "expected" / "scores_bop22_coco_bbox.json").read_text())  # of the files as written
    edit(coco_root)
    auto = _evaluate(cli, coco_root, results, "auto", tmp_path / "auto")
    assert auto.rc == 0, auto.err
    assert _evaluate(cli, coco_root, results, "compute", tmp_path / "compute").rc == 0
    expected = _scores(tmp_path / "compute")
    assert _scores(tmp_path / "auto") == pytest.approx(expected, abs=1e-12)
    assert _scores(tmp_path / "auto") != pytest.approx(stale, abs=1e-6) or case == "output_hand_edited"
    warned = [ln for ln in auto.err.splitlines() if "out of date" in ln]
    assert len(warned) == 1 and str(coco_root / SCENE0 / "scene_gt_coco.json") in warned[0], auto.err


@pytest.mark.parametrize(("case", "edit"), INPUT_EDITS, ids=[c[0] for c in INPUT_EDITS])
def test_file_refuses_stale_gt_with_the_command(case: str, edit: Callable[[Path], None], coco_root: Path,
                                               results: Path, tmp_path: Path, cli: Callable[..., CliResult]) -> None:
    assert _gt_coco(cli, coco_root).rc == 0
    edit(coco_root)
    before = snapshot(tmp_path)
    result = _evaluate(cli, coco_root, results, "file", tmp_path / "out")
    assert result.rc == 2, result.err
    lines = [ln for ln in result.err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in result.err, result.err
    assert str(coco_root / SCENE0 / "scene_gt_coco.json") in lines[0] and "out of date" in lines[0], lines[0]
    assert f"hipose-bop gt-coco --datasets-root {coco_root} --dataset demo --split test" in lines[0], lines[0]
    assert changed(before, snapshot(tmp_path)) == []


def test_current_file_is_read_quietly(coco_root: Path, results: Path, tmp_path: Path,
                                      cli: Callable[..., CliResult]) -> None:
    assert _gt_coco(cli, coco_root).rc == 0
    record = json.loads((coco_root / SCENE0 / "scene_gt_coco.json.inputs").read_text())
    assert sorted(record["inputs"]) == ["dataset", "mask/", "mask_visib/", "scene_gt.json", "scene_gt_info.json"]
    assert record["targets"]["file"] == "test_targets_bop19.json"
    result = _evaluate(cli, coco_root, results, "file", tmp_path / "out")
    assert result.rc == 0 and "scene_gt_coco" not in result.err, result.err
    expected = json.loads((ORACLE / "expected" / "scores_bop22_coco_bbox.json").read_text())
    assert _scores(tmp_path / "out") == pytest.approx(expected, abs=1e-6)


def _toolkit_files(root: Path) -> None:
    for scene in ("000000", "000001"):
        shutil.copy2(ORACLE / "expected" / "test" / scene / "scene_gt_coco.json",
                     root / "demo" / "test" / scene / "scene_gt_coco.json")


def test_toolkit_written_gt_is_recomputed_in_auto(coco_root: Path, results: Path, tmp_path: Path,
                                                  cli: Callable[..., CliResult]) -> None:
    _toolkit_files(coco_root)  # no record: cannot tell whether they are current
    _edit_json(f"{SCENE0}/scene_gt.json", _set("obj_id", 6))(coco_root)  # and they are not
    assert _evaluate(cli, coco_root, results, "auto", tmp_path / "auto").rc == 0
    assert _evaluate(cli, coco_root, results, "compute", tmp_path / "compute").rc == 0
    assert _scores(tmp_path / "auto") == pytest.approx(_scores(tmp_path / "compute"), abs=1e-12)


def test_toolkit_written_gt_is_read_as_given_in_file_with_a_warning(coco_root: Path, results: Path, tmp_path: Path,
                                                                    cli: Callable[..., CliResult]) -> None:
    _toolkit_files(coco_root)
    result = _evaluate(cli, coco_root, results, "file", tmp_path / "out")
    assert result.rc == 0, result.err
    expected = json.loads((ORACLE / "expected" / "scores_bop22_coco_bbox.json").read_text())
    assert _scores(tmp_path / "out") == pytest.approx(expected, abs=1e-6)
    warned = [ln for ln in result.err.splitlines() if "no record of their inputs" in ln]
    assert len(warned) == 1 and "2 scene_gt_coco file(s)" in warned[0], result.err


def _targets(root: Path, name: str, records: list[dict]) -> str:
    (root / "demo" / name).write_text(json.dumps(records))
    return name


# (case, targets records, fragment of the one error line)
BAD_TARGETS: list[tuple[str, list[dict], str]] = [
    ("image_outside_split", [{"scene_id": 0, "im_id": 7, "obj_id": 1, "inst_count": 1}],
     "target 0 (scene 0, image 7) is not an image of"),
    ("scene_outside_split", [{"scene_id": 0, "im_id": 0, "obj_id": 1, "inst_count": 1},
                             {"scene_id": 5, "im_id": 0, "obj_id": 1, "inst_count": 1}],
     "target 1 (scene 5, image 0) is not an image of"),
    ("no_target", [], "no target"),
]


@pytest.mark.parametrize(("case", "records", "fragment"), BAD_TARGETS, ids=[c[0] for c in BAD_TARGETS])
def test_gt_coco_refuses_targets_outside_the_split(case: str, records: list[dict], fragment: str, coco_root: Path,
                                                   cli: Callable[..., CliResult]) -> None:
    assert _gt_coco(cli, coco_root).rc == 0
    name = _targets(coco_root, "targets_bad.json", records)
    before = snapshot(coco_root)
    result = _gt_coco(cli, coco_root, "--targets", name)
    assert result.rc == 2, result.out + result.err
    lines = [ln for ln in result.err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in result.err, result.err
    assert str(coco_root / "demo" / name) in lines[0] and fragment in lines[0], lines[0]
    assert changed(before, snapshot(coco_root)) == []


def test_evaluate_refuses_targets_outside_the_split(coco_root: Path, results: Path, tmp_path: Path,
                                                    cli: Callable[..., CliResult]) -> None:
    name = _targets(coco_root, "targets_bad.json", BAD_TARGETS[0][1])
    result = _evaluate(cli, coco_root, results, "compute", tmp_path / "out", "--targets", name)
    assert result.rc == 2 and "Traceback" not in result.err, result.err
    assert str(coco_root / "demo" / name) in result.err and "not an image of" in result.err, result.err


def test_gt_file_without_the_target_images_is_refused(coco_root: Path, results: Path, tmp_path: Path,
                                                      cli: Callable[..., CliResult]) -> None:
    # What gt-coco used to write for targets outside the split: a file with no image. Read as the
    # toolkit reads it, pycocotools' loadRes failed with an AssertionError traceback.
    _toolkit_files(coco_root)
    _edit_json(f"{SCENE0}/scene_gt_coco.json", lambda d: d.update(images=[], annotations=[]))(coco_root)
    result = _evaluate(cli, coco_root, results, "file", tmp_path / "out")
    assert result.rc == 2 and "Traceback" not in result.err, result.err
    lines = [ln for ln in result.err.splitlines() if "error:" in ln]
    assert str(coco_root / SCENE0 / "scene_gt_coco.json") in lines[0] and "target image" in lines[0], lines[0]
    assert not (tmp_path / "out").exists()
