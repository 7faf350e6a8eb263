"""Shipped fp16 checkpoint: export with a model card, SHA-256 check, refusal of tampered files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from hipose_bop.model.presets import get_preset
from hipose_bop.model.shipped import (
    ShippedCheckpointError,
    build_shipped_network,
    card_path,
    export_shipped_checkpoint,
    load_shipped_checkpoint,
    update_card_metrics,
    verify_shipped_checkpoint,
)


@pytest.fixture()
def training_run(tmp_path: Path, network_cache) -> Path:
    """A fake-free tiny training run folder: a real demo network's weights as a step checkpoint,
    plus train.csv / val.csv as `hipose-bop train` writes them."""
    net = network_cache("demo")
    config = get_preset("demo")
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    meta = {"config": {"schedule": {"batch_size": 4}}, "net_config": config.to_dict(), "obj_ids": [1], "n_objects": 1}
    torch.save({"model_state_dict": net.state_dict(), "step": 40, "meta": meta}, run / "checkpoints" / "model_final.pt")
    (run / "train.csv").write_text("step,loss,loss_mask,loss_code,lr,samples_per_s\n20,2.5,0.4,0.6,0.005,4.0\n"
                                   "40,2.2,0.3,0.6,0.005,2.0\n60,2.1,0.3,0.6,0.005,2.0\n")  # run went on
    (run / "val.csv").write_text("step,loss,loss_mask,loss_code,mask_acc,bit_acc,bit0_acc,bits0_3_acc,code_acc\n"
                                 "40,2.3,0.3,0.6,0.8,0.6,0.7,0.65,0.01\n")
    return run


def test_export_load_and_sha(tmp_path: Path, training_run: Path, network_cache) -> None:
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
    reference = network_cache("demo").state_dict()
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


def test_tampered_or_unverifiable_files_are_refused(tmp_path: Path, training_run: Path) -> None:
    out = tmp_path / "demo_network.pt"
    export_shipped_checkpoint(training_run / "checkpoints" / "model_final.pt", out, command="x", commit="abc")
    verify_shipped_checkpoint(out)
    data = bytearray(out.read_bytes())
    data[len(data) // 2] ^= 0x01  # one flipped bit in the middle of the tensors
    out.write_bytes(bytes(data))
    with pytest.raises(ShippedCheckpointError, match=r"demo_network\.pt: SHA-256 .* corrupt or was edited"):
        load_shipped_checkpoint(out)
    with pytest.raises(ShippedCheckpointError, match="corrupt or was edited"):
        update_card_metrics(out, {"bit_acc": 1.0})  # metrics never go into the card of a tampered file
    card_path(out).unlink()
    with pytest.raises(ShippedCheckpointError, match="model card demo_network.card.json is missing"):
        verify_shipped_checkpoint(out)
    card_path(out).write_text("{not json")
    with pytest.raises(ShippedCheckpointError, match="not a model card"):
        verify_shipped_checkpoint(out)
    with pytest.raises(ShippedCheckpointError, match="not found"):
        verify_shipped_checkpoint(tmp_path / "absent.pt")

