"""Training parity choices by name: backbones, depth augmentation, AMP and the checkpoint selection
(last, best on a validation split of the training data, or the original's best-on-test rule)."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import pytest
import torch

from hipose_bop.train import load_config, train
from hipose_bop.train.config import SELECTIONS, TrainConfig


def test_paper_presets_name_their_parity_choices() -> None:
    for name in ("lmo", "ycbv", "tless", "lmo_all"):
        base, large = load_config(name), load_config(f"{name}_large")
        assert base.model.preset == "convnext_base" and large.model.preset == "convnext_large"
        assert base.model.backbone_weights == large.model.backbone_weights == "timm"  # ImageNet, as the original
        assert not base.model.allow_download  # timm may download only when told to
        assert base.dataset.depth_aug == "megapose"  # the paper's text (released configs: none)
        assert base.optim.amp is True and base.schedule.select == "last"
        assert (base.dataset.name, base.dataset.obj_ids) == (large.dataset.name, large.dataset.obj_ids)
    text = (Path(__file__).resolve().parents[2] / "hipose_bop" / "configs" / "lmo.yaml").read_text()
    for phrase in ("released checkpoints", "released configs", "released code", "best_on_test_original"):
        assert phrase in text
    assert SELECTIONS == ("last", "best_val", "best_on_test_original")
    with pytest.raises(ValueError, match="schedule.select must be one of"):
        load_config("demo", ["schedule.select=best_on_test"])


def _config(root: Path, out_dir: Path, select: str) -> object:
    return TrainConfig.from_dict({
        "name": "synth_select", "device": "cpu",
        "dataset": {"root": str(root), "name": "synth", "obj_ids": [1], "crop_size": 64, "n_points": 512,
                    "num_workers": 0, "val_fraction": 0.2, "val_max_samples": 2},
        "model": {"preset": "demo", "overrides": {"rndla_k": 8}},
        "optim": {"lr": 1e-3},
        "schedule": {"batch_size": 2, "iterations": 3, "checkpoint_every": 1, "val_every": 1, "val_batches": 1,
                     "log_every": 1, "select": select},
        "logging": {"out_dir": str(out_dir), "tensorboard": False, "progress": False},
    })


def test_best_val_selection_and_recorded_meta(synth_root: Path, tmp_path: Path) -> None:
    run_dir = Path(train(_config(synth_root, tmp_path, "best_val")))
    final = torch.load(run_dir / "model_final.pt", weights_only=True)
    best = torch.load(run_dir / "model_best.pt", weights_only=True)
    assert final["meta"]["selection"] == "best_val" and final["meta"]["selected_step"] == best["step"]
    assert final["meta"]["backbone_weights"] == {"choice": "none", "path": None, "sha256": None, "layout": None,
                                                 "timm_tag": None}
    chosen = torch.load(run_dir / "checkpoints" / f"step_{best['step']:08d}.pt", weights_only=True) \
        if (run_dir / "checkpoints" / f"step_{best['step']:08d}.pt").is_file() else best
    for key, value in final["model_state_dict"].items():
        assert torch.equal(value, chosen["model_state_dict"][key]), key
    with (run_dir / "val.csv").open(newline="") as handle:
        scores = [float(row["code_acc"]) for row in csv.DictReader(handle)]
    assert best["score"] == pytest.approx(max(scores))


@pytest.mark.slow
def test_best_on_test_original_validates_on_the_test_split(synth_root: Path, tmp_path: Path) -> None:
    root = tmp_path / "data"
    shutil.copytree(synth_root / "synth", root / "synth")
    with pytest.raises(ValueError, match=r"synth/test: split folder not found"):  # nothing to pick "best on test"
        train(_config(root, tmp_path / "a", "best_on_test_original"))
    shutil.copytree(root / "synth" / "train_pbr", root / "synth" / "test")
    with pytest.raises(FileNotFoundError, match="test_GT"):  # it validates on the test split's own labels
        train(_config(root, tmp_path / "b", "best_on_test_original"))
    shutil.copytree(root / "synth" / "train_pbr_GT", root / "synth" / "test_GT")
    run_dir = Path(train(_config(root, tmp_path / "c", "best_on_test_original")))
    final = torch.load(run_dir / "model_final.pt", weights_only=True)
    assert final["meta"]["selection"] == "best_on_test_original"
    assert (run_dir / "model_best.pt").is_file()
    # The default selection never looks at the test split's labels.
    shutil.rmtree(root / "synth" / "test_GT")
    last = Path(train(_config(root, tmp_path / "d", "last")))
    assert not (last / "model_best.pt").exists()
