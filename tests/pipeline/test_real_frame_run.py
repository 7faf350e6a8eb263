"""`hipose-bop run` on the real LM-O frame with the real YOLOX detections of the HiPose release (not
oracle boxes): the CSV passes check-submission and the run metadata names the detections, the
backbone weights and the image set. The network is untrained (no checkpoint ships here), so the
poses mean nothing; what is checked is the real-data path and its records."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest

from hipose_bop.cli import main as cli_main

from .conftest import copy_lmo_frame, write_untrained_checkpoint

YOLOX_SHA256 = "2bba00a9545435f264c01fafd6ea98d7dbf093831bc17f34fbc4afba9887be16"


@pytest.mark.slow
def test_run_on_the_real_frame_with_yolox(tmp_path: Path, lmo_frame_root: Path, test_data_dir: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    import timm
    import torch

    from hipose_bop.data import BopDataset
    from hipose_bop.encoding import encode_dataset

    root = copy_lmo_frame(lmo_frame_root, tmp_path / "datasets")
    encode_dataset(BopDataset(root, "lmo"), obj_ids=[5], progress=False)
    # The release layout: <datasets>/detection_results/gdrnpp/yolox_x_640_lmo_pbr_lmo_bop_test.json.
    yolox = root / "detection_results" / "gdrnpp" / "yolox_x_640_lmo_pbr_lmo_bop_test.json"
    yolox.parent.mkdir(parents=True)
    shutil.copy(test_data_dir / "detections" / "yolox_x_640_lmo_pbr_lmo_bop_test.json", yolox)
    weights = tmp_path / "convnext_atto_timm.pth"
    torch.manual_seed(0)
    torch.save(timm.create_model("convnext_atto", pretrained=False).state_dict(), weights)
    ckpt = write_untrained_checkpoint(tmp_path / "ckpt" / "obj_000005" / "model_final.pt", [5], weights)
    out = tmp_path / "run"
    assert cli_main(["run", "--datasets-root", str(root), "--dataset", "lmo", "--detections", "yolox",
                     "--checkpoints", str(ckpt.parent.parent), "--out-dir", str(out), "--solvers", "A2", "A0",
                     "--no-progress"]) == 0
    summary = json.loads((out / "run_summary.json").read_text())
    assert summary["config"]["dataset_root"] == str(root)  # the report keeps its key (RunConfig.datasets_root)
    meta = summary["metadata"]
    assert meta["detections"]["kind"] == "source" and meta["detections"]["label"] == "yolox"
    assert meta["detections"]["sha256"] == YOLOX_SHA256 and meta["detections"]["path"] == str(yolox)
    assert meta["image_set"] == "bop19" and meta["n_images"] == 1
    assert meta["backbone_weights"]["5"]["choice"] == "file"
    assert meta["backbone_weights"]["5"]["sha256"] == hashlib.sha256(weights.read_bytes()).hexdigest()
    assert meta["checkpoints"] == {str(ckpt): hashlib.sha256(ckpt.read_bytes()).hexdigest()}
    assert "detections yolox" in summary["label"] and "ORACLE" not in summary["label"]
    capsys.readouterr()
    for variant, csv_path in summary["csv_paths"].items():
        assert Path(csv_path).name == f"hiposebop-{variant}-yolox_lmo-test.csv"
        assert cli_main(["check-submission", csv_path]) == 0
        assert "OK" in capsys.readouterr().out
    assert summary["literature"]["A2"]["image_set"] == "bop19"  # ADD(-S) computed on the named set
