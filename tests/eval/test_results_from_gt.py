"""``results-from-gt``: GT results files as the BOP toolkit's create_pose/coco_results_file_from_gt.py write them.

The toolkit's own outputs are in tests/fixtures/results_from_gt/ (scripts/oracle/run_bop_toolkit_from_gt.py,
see its PROVENANCE.md); the scores a GT file must get are the toolkit's scores of its GT file
(tests/fixtures/oracle/{bop19,bop24}/expected/gt_demo-test/) and COCO AP 1.
"""

from __future__ import annotations

import gzip
import json
import shutil
import warnings
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from hipose_bop.cli import main
from hipose_bop.data import BopDataset
from hipose_bop.eval.results_from_gt import (
    CocoFromGt,
    PoseFromGt,
    coco_results_from_gt,
    pose_results_from_gt,
    results_filename,
    split_label,
    write_results_from_gt,
)
from hipose_bop.results import load_bop19_csv, parse_result_filename

TESTS = Path(__file__).resolve().parents[1]
ORACLE = TESTS / "fixtures" / "oracle"
BOP19_ROOT = ORACLE / "bop19" / "inputs" / "datasets"
COCO_ROOT = ORACLE / "coco" / "datasets"
FIXTURES = TESTS / "fixtures" / "results_from_gt"
MANIFEST = json.loads((FIXTURES / "manifest.json").read_text())
POSE_RUNS = [r for r in MANIFEST if r["script"] == "create_pose_results_file_from_gt.py"]
COCO_RUNS = [r for r in MANIFEST if r["script"] == "create_coco_results_file_from_gt.py"]


@pytest.fixture()
def coco_root(tmp_path: Path) -> Path:
    """The COCO oracle dataset with the BOP24 targets file the toolkit's pose script read."""
    root = tmp_path / "datasets"
    shutil.copytree(COCO_ROOT, root)
    shutil.copy2(FIXTURES / "inputs" / "coco_demo" / "test_targets_bop24.json", root / "demo")
    return root


def _root(run: dict[str, Any], coco_root: Path) -> Path:
    return coco_root if run["dataset"] == "coco_demo" else BOP19_ROOT


def _pose_options(args: dict[str, str]) -> PoseFromGt:
    return PoseFromGt(stdt_mm=float(args.get("stdt", 0.0)), stdo_rad=float(args.get("stdo", 0.0)),
                      seed=int(args.get("seed", 0)), n_first=int(args["n_first"]) if "n_first" in args else None)


def _coco_options(args: dict[str, str], gt_source: str) -> CocoFromGt:
    return CocoFromGt(bbox_type=args.get("bbox_type", "amodal"), ann_type=args.get("ann_type", "segm"),
                      gt_source=gt_source)


# ------------------------------------------------------------------------------------ against the toolkit


def test_fixtures_are_small_and_have_provenance() -> None:
    assert sum(p.stat().st_size for p in FIXTURES.rglob("*") if p.is_file()) < 300_000
    text = (FIXTURES / "PROVENANCE.md").read_text()
    assert "BOP toolkit commit: `" in text and "ran unmodified" in text
    assert "tests/fixtures/oracle/coco/expected/test/`: yes" in text
    assert len(POSE_RUNS) == 4 and len(COCO_RUNS) == 4


@pytest.mark.parametrize("run", POSE_RUNS, ids=[r["file"] for r in POSE_RUNS])
def test_pose_file_equals_the_toolkits(tmp_path: Path, coco_root: Path, run: dict[str, Any]) -> None:
    expected_path = FIXTURES / run["file"]
    path = write_results_from_gt(_root(run, coco_root), "demo", tmp_path / "out", _pose_options(run["args"]),
                                 method=run["results_name"])
    assert path.name == expected_path.name
    ours, theirs = load_bop19_csv(path), load_bop19_csv(expected_path)
    assert len(ours) == len(theirs) > 0
    for a, b in zip(ours, theirs):
        assert (a.scene_id, a.im_id, a.obj_id, a.score, a.time_s) == (b.scene_id, b.im_id, b.obj_id, b.score, b.time_s)
        np.testing.assert_allclose(a.R, b.R, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.t_mm, b.t_mm, rtol=0, atol=1e-9)
    if not run["args"].get("stdo"):  # no rotation noise: the same floats, so the same bytes
        assert path.read_bytes() == expected_path.read_bytes()


@pytest.mark.parametrize("gt_source", ["compute", "file"])
@pytest.mark.parametrize("run", COCO_RUNS, ids=[r["file"] for r in COCO_RUNS])
def test_coco_file_equals_the_toolkits(tmp_path: Path, coco_root: Path, run: dict[str, Any], gt_source: str) -> None:
    if gt_source == "file":  # the toolkit's calc_gt_coco.py files of this dataset (PROVENANCE.md: the same)
        for scene in sorted((ORACLE / "coco" / "expected" / "test").iterdir()):
            for gt_file in scene.iterdir():
                shutil.copy2(gt_file, coco_root / "demo" / "test" / scene.name / gt_file.name)
    expected_path = FIXTURES / run["file"]
    path = write_results_from_gt(coco_root, "demo", tmp_path / "out", _coco_options(run["args"], gt_source),
                                 method=run["results_name"])
    assert path.name == expected_path.name
    ours, theirs = json.loads(path.read_text()), json.loads(expected_path.read_text())
    assert len(ours) == len(theirs) > 0
    for a, b in zip(ours, theirs):
        assert a == b
        assert [type(a[k]) for k in sorted(a)] == [type(b[k]) for k in sorted(b)]  # time -1 an int, score a float
        assert type(a["time"]) is int and type(a["score"]) is float


def test_coco_fixture_exercises_the_rules(coco_root: Path) -> None:
    ds = BopDataset(coco_root, "demo")
    records = coco_results_from_gt(ds, "test", gt_source="compute")
    keys = {(r["scene_id"], r["image_id"]) for r in records}
    assert keys == {(0, 0), (0, 1), (1, 0), (1, 1)}  # images 0/2 and 1/2 are not in the targets
    n_gt = sum(len(ds.gt("test", s, i)) for s, i in keys)
    assert len(records) == n_gt - 1  # one visible mask is empty
    low = [(s, i) for s, i in keys for info in ds.gt_info("test", s, i) if info.visib_fract < 0.1]
    assert len(low) == 3  # GT the evaluation ignores are in the file all the same
    modal = coco_results_from_gt(ds, "test", bbox_type="modal", gt_source="compute")
    assert sum(a["bbox"] != b["bbox"] for a, b in zip(records, modal)) >= 3  # occluded: modal box != amodal


# ------------------------------------------------------------------------------------ scores of the GT files


def _quiet(fn: Any, *args: Any, **kwargs: Any) -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kwargs)


@pytest.fixture(scope="module")
def gt_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_results_from_gt(BOP19_ROOT, "demo", tmp_path_factory.mktemp("gt_csv"))


def test_gt_csv_rows_are_the_toolkits_gt_file(gt_csv: Path) -> None:
    ours = load_bop19_csv(gt_csv)
    theirs = load_bop19_csv(ORACLE / "bop19" / "inputs" / "results" / "gt_demo-test.csv")
    assert [(e.scene_id, e.im_id, e.obj_id, e.score, e.time_s) for e in ours] == \
        [(e.scene_id, e.im_id, e.obj_id, e.score, e.time_s) for e in theirs]
    for a, b in zip(ours, theirs):
        assert np.array_equal(a.R, b.R) and np.array_equal(a.t_mm, b.t_mm)
    assert gt_csv.read_bytes() == (FIXTURES / "bop19_demo" / "gt-results_demo-test_pose.csv").read_bytes()


def test_gt_csv_scores_ar_1_as_the_toolkits_gt_file(gt_csv: Path, tmp_path: Path) -> None:
    from hipose_bop.eval import evaluate_bop19

    scores = _quiet(evaluate_bop19, gt_csv, BOP19_ROOT, n_workers=1, progress=False, cache_dir=tmp_path)
    expected = json.loads((ORACLE / "bop19" / "expected" / "gt_demo-test" / "scores_bop19.json").read_text())
    assert scores.bop_json() == expected
    assert expected["bop19_average_recall"] == 1.0


def test_gt_csv_scores_map_1_as_the_toolkits_gt_file(gt_csv: Path, tmp_path: Path) -> None:
    from hipose_bop.eval.bop24 import evaluate_bop24

    scores = _quiet(evaluate_bop24, gt_csv, BOP19_ROOT, n_workers=1, progress=False, cache_dir=tmp_path)
    expected = json.loads((ORACLE / "bop24" / "expected" / "gt_demo-test" / "scores_bop24.json").read_text())
    assert scores.bop_json() == pytest.approx(expected, abs=1e-12)
    assert expected["bop24_mAP"] == 1.0


@pytest.mark.parametrize(("ann_type", "bbox_type"), [("bbox", "amodal"), ("segm", "amodal"), ("bbox", "modal")])
def test_gt_coco_scores_ap_1(tmp_path: Path, coco_root: Path, ann_type: str, bbox_type: str) -> None:
    from hipose_bop.eval.coco import CocoConfig, evaluate_coco

    path = write_results_from_gt(coco_root, "demo", tmp_path / "out", CocoFromGt(bbox_type=bbox_type))
    config = CocoConfig(ann_type=ann_type, bbox_type=bbox_type)
    scores = evaluate_coco(path, coco_root, config=config, gt_source="compute").scores
    for key in ("AP", "AP50", "AP75", "AR100"):
        assert scores[key] == 1.0, key
    assert scores["average_time_per_image"] == -1.0


# ------------------------------------------------------------------------------------ rules and options


def test_targets_order_and_visibility_filter(tmp_path: Path, coco_root: Path) -> None:
    ds = BopDataset(coco_root, "demo")
    targets = [{"im_id": 0, "scene_id": 1}, {"im_id": 1, "scene_id": 0}, {"im_id": 1, "scene_id": 1},
               {"im_id": 0, "scene_id": 0}, {"im_id": 1, "scene_id": 0}]
    (ds.path / "interleaved.json").write_text(json.dumps(targets))
    rows = pose_results_from_gt(ds, "test", "interleaved.json")
    order = list(dict.fromkeys((e.scene_id, e.im_id) for e in rows))
    assert order == [(1, 0), (1, 1), (0, 1), (0, 0)]  # misc.reorganize_targets: by scene, first seen
    everything = pose_results_from_gt(ds, "test")
    visible = pose_results_from_gt(ds, "test", min_visib_gt=0.1)
    n_low = sum(info.visib_fract < 0.1 for s, i in order for info in ds.gt_info("test", s, i))
    assert n_low == 3 and len(visible) == len(everything) - n_low
    assert all(e.score == 1.0 and e.time_s == -1.0 for e in everything)
    objects_in_targets = {(t["scene_id"], t["im_id"], t["obj_id"]) for t in
                          json.loads((ds.path / "test_targets_bop19.json").read_text())}
    assert {(e.scene_id, e.im_id, e.obj_id) for e in everything} == objects_in_targets  # every GT object


def test_noise_is_seeded_and_small(coco_root: Path) -> None:
    ds = BopDataset(coco_root, "demo")
    clean = pose_results_from_gt(ds, "test")
    noisy = pose_results_from_gt(ds, "test", stdt_mm=5.0, stdo_rad=0.1, seed=3)
    again = pose_results_from_gt(ds, "test", stdt_mm=5.0, stdo_rad=0.1, seed=3)
    assert all(np.array_equal(a.R, b.R) and np.array_equal(a.t_mm, b.t_mm) for a, b in zip(noisy, again))
    for a, b in zip(clean, noisy):
        assert np.abs(b.R.T @ b.R - np.eye(3)).max() < 1e-9  # still a rotation
        assert 0 < np.linalg.norm(b.t_mm - a.t_mm) < 50


def test_file_names(coco_root: Path) -> None:
    ds = BopDataset(coco_root, "demo")
    assert results_filename(ds, "test", PoseFromGt()) == "gt-results_demo-test_pose.csv"
    assert results_filename(ds, "test", PoseFromGt(stdt_mm=5, stdo_rad=0.1)) == \
        "gt-results_demo-test_stdt=5.0_stdo=0.1_pose.csv"
    assert results_filename(ds, "test", CocoFromGt(compress=True), "mine") == "mine_demo-test_coco.json.gz"
    name = parse_result_filename(results_filename(ds, "test", CocoFromGt()))
    assert (name.method, name.dataset, name.split, name.optional_id) == ("gt-results", "demo", "test", "coco")
    tless = SimpleNamespace(params=SimpleNamespace(test_split="test_primesense"))
    assert split_label(tless, "test_primesense") == "test"  # type: ignore[arg-type]  # the toolkit's tless-test
    assert split_label(tless, "train_pbr") == "train-pbr"  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="without '_'"):
        results_filename(ds, "test", PoseFromGt(), "my_method")


@pytest.mark.parametrize("bad", [dict(stdt_mm=-1.0), dict(stdo_rad=float("nan")), dict(n_first=-2)])
def test_bad_pose_options(bad: dict[str, Any]) -> None:
    with pytest.raises(ValueError):
        PoseFromGt(**bad)


@pytest.mark.parametrize("bad", [dict(bbox_type="tight"), dict(ann_type="mask"), dict(gt_source="disk")])
def test_bad_coco_options(bad: dict[str, Any]) -> None:
    with pytest.raises(ValueError):
        CocoFromGt(**bad)


def test_compressed_coco(tmp_path: Path, coco_root: Path) -> None:
    plain = write_results_from_gt(coco_root, "demo", tmp_path, CocoFromGt())
    packed = write_results_from_gt(coco_root, "demo", tmp_path, CocoFromGt(compress=True))
    assert packed.name == plain.name + ".gz"
    assert json.loads(gzip.decompress(packed.read_bytes())) == json.loads(plain.read_text())


def test_empty_result_is_refused(tmp_path: Path, coco_root: Path) -> None:
    with pytest.raises(ValueError, match="nothing to write"):
        write_results_from_gt(coco_root, "demo", tmp_path / "out", PoseFromGt(n_first=0))
    assert not (tmp_path / "out").exists()


def test_written_atomically(tmp_path: Path, coco_root: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import hipose_bop.results as results_module

    out = tmp_path / "out"
    first = write_results_from_gt(coco_root, "demo", out)
    before = first.read_bytes()
    calls = {"n": 0}
    real = results_module._format_row

    def failing(est: Any) -> str:
        calls["n"] += 1
        if calls["n"] > 3:
            raise RuntimeError("disk on fire")
        return real(est)

    monkeypatch.setattr(results_module, "_format_row", failing)
    with pytest.raises(RuntimeError):
        write_results_from_gt(coco_root, "demo", out)
    assert first.read_bytes() == before  # the old file is kept whole
    assert sorted(p.name for p in out.iterdir()) == [first.name]  # and no temp file is left


# ------------------------------------------------------------------------------------ CLI


def test_cli_writes_the_toolkit_file_names(tmp_path: Path, coco_root: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "results"
    base = ["results-from-gt", "--datasets-root", str(coco_root), "--dataset", "demo", "--out", str(out), "--quiet"]
    assert main(base) == 0
    assert main(base + ["--format", "coco-json", "--method", "mine", "--bbox-type", "modal"]) == 0
    printed = capsys.readouterr().out.split()
    assert printed == ["wrote", str(out / "gt-results_demo-test_pose.csv"),
                       "wrote", str(out / "mine_demo-test_coco.json")]
    assert sorted(p.name for p in out.iterdir()) == ["gt-results_demo-test_pose.csv", "mine_demo-test_coco.json"]
    assert json.loads((out / "mine_demo-test_coco.json").read_text()) == \
        json.loads((FIXTURES / "coco_demo" / "modal_demo-test_coco.json").read_text())
    assert main(base + ["--split", "test", "--stdt", "5", "--stdo", "0.1", "--seed", "7"]) == 0
    assert (out / "gt-results_demo-test_stdt=5.0_stdo=0.1_pose.csv").is_file()


@pytest.mark.parametrize(("extra", "message"), [
    (["--dataset", "nope"], "nope: dataset folder not found"),
    (["--dataset", "demo", "--split", "val"], "val: split folder not found"),
    (["--dataset", "demo", "--targets", "missing.json"], "missing.json: targets file not found"),
    (["--dataset", "demo", "--method", "a_b"], "method name must be non-empty without '_'"),
])
def test_cli_errors_are_one_line(tmp_path: Path, coco_root: Path, capsys: pytest.CaptureFixture[str],
                                 extra: list[str], message: str) -> None:
    code = main(["results-from-gt", "--datasets-root", str(coco_root), "--out", str(tmp_path / "o"), *extra])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("hipose-bop results-from-gt: error: ") and message in err
    assert not (tmp_path / "o").exists()
