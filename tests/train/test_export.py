"""Exporting a shipped fp16 checkpoint (hipose_bop.train.export): model card, learning curve, held-out
metrics, and no absolute path of the training machine in the card or the .pt's meta."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import torch

from hipose_bop.model.network import build_network
from hipose_bop.model.presets import NetworkConfig
from hipose_bop.model.shipped import (
    ShippedCheckpointError,
    build_shipped_network,
    card_path,
    load_shipped_checkpoint,
    verify_shipped_checkpoint,
)
from hipose_bop.train.export import (
    PATH_PLACEHOLDERS,
    export_shipped_checkpoint,
    is_absolute_path,
    portable_config,
    update_card_metrics,
)


def absolute_paths(value: Any, where: str = "") -> list[str]:
    """Every string of a nested card / config that is an absolute path, as ``key.path: value``."""
    if isinstance(value, dict):
        return [hit for k, v in value.items() for hit in absolute_paths(v, f"{where}{k}.")]
    if isinstance(value, (list, tuple)):
        return [hit for i, v in enumerate(value) for hit in absolute_paths(v, f"{where}{i}.")]
    return [f"{where.rstrip('.')}: {value}"] if isinstance(value, str) and is_absolute_path(value) else []


@pytest.fixture(scope="module")
def demo_network() -> torch.nn.Module:
    torch.manual_seed(0)
    return build_network("demo").eval()


@pytest.fixture()
def training_run(tmp_path: Path, demo_network: torch.nn.Module) -> Path:
    """A tiny training run folder: a real demo network's weights as a checkpoint whose config names
    folders of the training machine, plus train.csv / val.csv as `hipose-bop train` writes them."""
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    config = {"dataset": {"root": "/home/someone/datasets", "name": "demo", "code_labels_dir": "{split}_GT"},
              "model": {"preset": "demo", "backbone_weights": "/home/someone/weights/convnext_atto.pth"},
              "schedule": {"batch_size": 4}, "logging": {"out_dir": "C:\\runs", "run_name": "demo_net"}}
    meta = {"config": config, "net_config": NetworkConfig.preset("demo").to_dict(), "obj_ids": [1], "n_objects": 1}
    torch.save({"model_state_dict": demo_network.state_dict(), "step": 40, "meta": meta},
               run / "checkpoints" / "model_final.pt")
    (run / "train.csv").write_text("step,loss,loss_mask,loss_code,lr,samples_per_s\n20,2.5,0.4,0.6,0.005,4.0\n"
                                   "40,2.2,0.3,0.6,0.005,2.0\n60,2.1,0.3,0.6,0.005,2.0\n")  # run went on
    (run / "val.csv").write_text("step,loss,loss_mask,loss_code,mask_acc,bit_acc,bit0_acc,bits0_3_acc,code_acc\n"
                                 "40,2.3,0.3,0.6,0.8,0.6,0.7,0.65,0.01\n")
    return run


def test_export_load_and_sha(tmp_path: Path, training_run: Path, demo_network: torch.nn.Module) -> None:
    out = tmp_path / "shipped" / "demo_network.pt"
    card = export_shipped_checkpoint(training_run / "checkpoints" / "model_final.pt", out, command="hipose-bop train",
                                     machine="CPU (test)", commit="abc", held_out_metrics={"bit_acc": [0.6]})
    assert card["steps"] == 40 and card["dtype"] == "float16" and card["commit"] == "abc"
    assert card["wall_time_s"] == pytest.approx(20 * 4 / 4.0 + 20 * 4 / 2.0)  # estimated from train.csv
    assert [r["step"] for r in card["learning_curve"]["train"]] == [20, 40]  # up to the checkpoint's step
    assert (out.parent / card["learning_curve_png"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads(card_path(out).read_text())["sha256"] == card["sha256"]
    updated = update_card_metrics(out, {"bit_accuracy_per_level": [0.9] * 16})
    assert updated["held_out_metrics"]["bit_accuracy_per_level"][0] == 0.9 and updated["sha256"] == card["sha256"]
    shipped = load_shipped_checkpoint(out)
    reference = demo_network.state_dict()
    for key, value in reference.items():
        if value.is_floating_point():
            torch.testing.assert_close(shipped.state_dict[key], value.half().float())
    assert card["n_parameters"] == sum(v.numel() for v in reference.values() if v.is_floating_point())
    model = build_shipped_network(shipped)
    first = next(iter(reference))
    torch.testing.assert_close(model.state_dict()[first], shipped.state_dict[first])
    # The file is also a training-checkpoint layout: the trained-network loader reads it.
    from hipose_bop.model.loading import load_trained_network

    assert load_trained_network(out).obj_ids == [1]


def test_exported_card_and_meta_record_no_absolute_path(tmp_path: Path, training_run: Path) -> None:
    out = tmp_path / "demo_network.pt"
    card = export_shipped_checkpoint(training_run / "checkpoints" / "model_final.pt", out, command="x", commit="abc")
    meta = load_shipped_checkpoint(out).meta
    for written in (card, json.loads(card_path(out).read_text()), meta):
        assert absolute_paths(written) == [], absolute_paths(written)
    for config in (card["config"], meta["config"]):
        assert config["dataset"]["root"] == PATH_PLACEHOLDERS["dataset.root"] == "DATASETS"
        assert config["logging"]["out_dir"] == PATH_PLACEHOLDERS["logging.out_dir"] == "RUNS"
        assert config["model"]["backbone_weights"] == "convnext_atto.pth"  # any other path: its file name
        assert config["dataset"]["code_labels_dir"] == "{split}_GT" and config["logging"]["run_name"] == "demo_net"


def test_portable_config_keeps_everything_else() -> None:
    config = {"dataset": {"root": "datasets", "sizes": (1, 2), "files": ["/a/b.ply", "c.ply"]}, "seed": 0, "x": None}
    assert portable_config(config) == {"dataset": {"root": "DATASETS", "sizes": (1, 2), "files": ["b.ply", "c.ply"]},
                                       "seed": 0, "x": None}
    assert [is_absolute_path(p) for p in ("/x", "C:\\x", "~/x", "x/y", "{split}_GT", "")] == \
        [True, True, True, False, False, False]


def test_metrics_never_go_into_the_card_of_a_tampered_file(tmp_path: Path, training_run: Path) -> None:
    out = tmp_path / "demo_network.pt"
    export_shipped_checkpoint(training_run / "checkpoints" / "model_final.pt", out, command="x", commit="abc")
    verify_shipped_checkpoint(out)
    data = bytearray(out.read_bytes())
    data[len(data) // 2] ^= 0x01  # one flipped bit in the middle of the tensors
    out.write_bytes(bytes(data))
    before = card_path(out).read_text()
    with pytest.raises(ShippedCheckpointError, match="corrupt or was edited"):
        update_card_metrics(out, {"bit_acc": 1.0})
    assert card_path(out).read_text() == before
