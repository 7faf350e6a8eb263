"""``evaluate`` faults: the cache is keyed on the content of every input, a corrupt cache recomputes,
killed runs' temp folders are cleaned, every target object needs a model, estimates that cannot score
are warned about, outputs are strict JSON and an unwritable output folder is refused up front."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

import pytest

from hipose_bop.results import BOP19_HEADER, load_bop19_csv, save_bop19_csv_atomic

from .conftest import CliResult, changed, snapshot

SCENE = "lmo/test/000002"


def _ar(out: Path) -> float:
    return json.loads((out / "scores_bop19.json").read_text())["bop19_average_recall"]


def _evaluate(cli: Callable[..., CliResult], csv: Path, root: Path, out: Path, *extra: str) -> CliResult:
    return cli("evaluate", csv, "--datasets-root", root, "--workers", "1", "--quiet", "--out", out, *extra)


def _edit(path: Path, edit: Callable[[object], None]) -> None:
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


def test_cache_follows_the_dataset_content(tmp_path: Path, lmo_root: Path, gt_csv: Path,
                                           cli: Callable[..., CliResult]) -> None:
    out = tmp_path / "ev"
    assert _evaluate(cli, gt_csv, lmo_root, out).rc == 0
    assert _ar(out) == 1.0

    def move_can(data: dict) -> None:
        data["3"][1]["cam_t_m2c"][0] += 300.0  # the can's GT moves by 300 mm

    _edit(lmo_root / f"{SCENE}/scene_gt.json", move_can)
    assert _evaluate(cli, gt_csv, lmo_root, out).rc == 0
    assert _ar(out) < 0.1, "the cache answered for the old GT"

    def move_back(data: dict) -> None:
        data["3"][1]["cam_t_m2c"][0] -= 300.0

    _edit(lmo_root / f"{SCENE}/scene_gt.json", move_back)
    assert _evaluate(cli, gt_csv, lmo_root, out).rc == 0
    assert _ar(out) == 1.0
    n_entries = len(list((out / "cache").glob("errors_*")))

    def halve_depth_scale(data: dict) -> None:
        data["3"]["depth_scale"] = 0.5  # VSD sees another depth image

    _edit(lmo_root / f"{SCENE}/scene_camera.json", halve_depth_scale)
    assert _evaluate(cli, gt_csv, lmo_root, out).rc == 0
    assert len(list((out / "cache").glob("errors_*"))) == n_entries + 1, "depth_scale is not part of the key"

    _edit(lmo_root / "lmo/models_eval/models_info.json", lambda d: d["5"].__setitem__("diameter", 20.0))
    assert _evaluate(cli, gt_csv, lmo_root, out).rc == 0
    assert len(list((out / "cache").glob("errors_*"))) == n_entries + 2, "models_info is not part of the key"


def test_corrupt_cache_meta_recomputes_with_a_warning(tmp_path: Path, lmo_root: Path, gt_csv: Path,
                                                      cli: Callable[..., CliResult]) -> None:
    out = tmp_path / "ev"
    assert _evaluate(cli, gt_csv, lmo_root, out).rc == 0
    (meta,) = (out / "cache").glob("errors_*/meta.json")
    meta.write_text('{"dataset": "lmo", "diam')
    result = _evaluate(cli, gt_csv, lmo_root, out)
    assert result.rc == 0, result.err
    assert "warning:" in result.err and str(meta.parent) in result.err and "recomputing" in result.err
    assert _ar(out) == 1.0
    json.loads(meta.read_text())  # rewritten whole
    assert "warning" not in _evaluate(cli, gt_csv, lmo_root, out).err  # and used from then on


def test_stale_cache_temp_folders_are_cleaned(tmp_path: Path, lmo_root: Path, gt_csv: Path,
                                              cli: Callable[..., CliResult]) -> None:
    cache = tmp_path / "ev" / "cache"
    dead = cache / "errors_0123456789abcdef0123.tmp999999999"  # no such PID
    dead.mkdir(parents=True)
    (dead / "errors.parquet").write_bytes(b"half")
    alive = cache / f"errors_0123456789abcdef0123.tmp{os.getppid()}"  # a live process: kept
    alive.mkdir()
    assert _evaluate(cli, gt_csv, lmo_root, tmp_path / "ev").rc == 0
    assert not dead.exists() and alive.exists()


def test_target_object_without_model_is_refused(tmp_path: Path, lmo_root: Path, gt_csv: Path,
                                                cli: Callable[..., CliResult]) -> None:
    targets = lmo_root / "lmo/test_targets_bop19.json"
    _edit(targets, lambda d: d.append({"im_id": 3, "inst_count": 1, "obj_id": 1, "scene_id": 2}))
    can_only = save_bop19_csv_atomic(tmp_path / "can_lmo-test.csv",
                                     [e for e in load_bop19_csv(gt_csv) if e.obj_id == 5])
    before = snapshot(tmp_path)
    result = _evaluate(cli, can_only, lmo_root, tmp_path / "ev")
    assert result.rc == 2 and "target object 1" in result.err and "models_info.json" in result.err, result.err
    assert changed(before, snapshot(tmp_path)) == []
    # an info entry but no PLY: the message names the missing model file
    _edit(lmo_root / "lmo/models_eval/models_info.json", lambda d: d.__setitem__("1", d["5"]))
    result = _evaluate(cli, can_only, lmo_root, tmp_path / "ev")
    assert result.rc == 2 and str(lmo_root / "lmo/models_eval/obj_000001.ply") in result.err, result.err


def test_estimates_that_cannot_score_are_warned(tmp_path: Path, lmo_root: Path, gt_csv: Path,
                                                cli: Callable[..., CliResult]) -> None:
    rows = load_bop19_csv(gt_csv)
    can = next(e for e in rows if e.obj_id == 5)
    extra = [type(can)(2, 3, 99, 0.5, can.R, can.t_mm, 1.0),  # unknown object
             type(can)(7, 3, 5, 0.5, can.R, can.t_mm, 1.0),  # scene without targets
             type(can)(2, 8, 5, 0.5, can.R, can.t_mm, 1.0)]  # image without targets
    csv = save_bop19_csv_atomic(tmp_path / "odd_lmo-test.csv", rows + extra)
    result = _evaluate(cli, csv, lmo_root, tmp_path / "ev")
    assert result.rc == 0, result.err
    warnings = [ln for ln in result.err.splitlines() if "warning:" in ln]
    assert len(warnings) == 3 and all(str(csv) in w for w in warnings), result.err
    assert any("unknown object" in w and "object 99" in w for w in warnings)
    assert any("scene without targets" in w for w in warnings)
    assert any("image without targets" in w for w in warnings)


def test_every_json_output_is_strict(tmp_path: Path, lmo_root: Path, gt_csv: Path,
                                     cli: Callable[..., CliResult]) -> None:
    out = tmp_path / "ev"
    assert _evaluate(cli, gt_csv, lmo_root, out).rc == 0

    def refuse(constant: str) -> None:
        raise AssertionError(f"non-strict JSON constant {constant}")

    written = list(out.rglob("*.json"))
    assert len(written) >= 3
    for path in written:
        json.loads(path.read_text(), parse_constant=refuse)


def test_save_json_atomic_is_strict(tmp_path: Path) -> None:
    from hipose_bop.data.io import save_json_atomic

    save_json_atomic(tmp_path / "a.json", {"t": float("inf"), "v": [1.0, float("nan")]})
    assert json.loads((tmp_path / "a.json").read_text()) == {"t": None, "v": [1.0, None]}
    with pytest.raises(ValueError, match=r"b.json:t"):
        save_json_atomic(tmp_path / "b.json", {"t": float("inf")}, nonfinite="error")
    assert not (tmp_path / "b.json").exists()


@pytest.mark.parametrize("where", ["under_a_file", "read_only_fs"])
def test_unwritable_output_refused_before_computing(where: str, tmp_path: Path, lmo_root: Path, gt_csv: Path,
                                                    cli: Callable[..., CliResult]) -> None:
    if where == "under_a_file":
        (tmp_path / "plain").write_text("x")
        out = tmp_path / "plain" / "ev"
    else:
        out = Path("/sys/hipose-bop-test-out")  # sysfs refuses new files even to root
        if not Path("/sys").is_dir():
            pytest.skip("no /sys")
    before = snapshot(tmp_path)
    result = _evaluate(cli, gt_csv, lmo_root, out)
    assert result.rc == 2 and str(out) in result.err and "Traceback" not in result.err, result.err
    assert "not writable" in result.err or "cannot be created" in result.err
    assert changed(before, snapshot(tmp_path)) == []


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_output_folder_refused(tmp_path: Path, lmo_root: Path, gt_csv: Path,
                                         cli: Callable[..., CliResult]) -> None:
    out = tmp_path / "ro"
    out.mkdir()
    out.chmod(0o555)
    try:
        result = _evaluate(cli, gt_csv, lmo_root, out)
        assert result.rc == 2 and str(out) in result.err and "not writable" in result.err
    finally:
        out.chmod(0o755)


def test_time_inf_never_reaches_the_scores(tmp_path: Path, lmo_root: Path, gt_csv: Path,
                                           cli: Callable[..., CliResult]) -> None:
    text = gt_csv.read_text().replace(",1.0\n", ",inf\n")
    csv = tmp_path / "inf_lmo-test.csv"
    csv.write_text(text if text.startswith(BOP19_HEADER) else BOP19_HEADER + "\n" + text)
    result = _evaluate(cli, csv, lmo_root, tmp_path / "ev")
    assert result.rc == 2 and f"{csv}:2: time" in result.err
    assert not (tmp_path / "ev").exists()
