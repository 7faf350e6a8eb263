"""Reading a shipped fp16 checkpoint: SHA-256 check against its model card, refusal of tampered files.
(Writing one, with the card and the learning curve, is tests/train/test_export.py.)"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from hipose_bop.data.io import file_sha256
from hipose_bop.model.presets import NetworkConfig
from hipose_bop.model.shipped import (
    SHIPPED_FORMAT,
    ShippedCheckpointError,
    build_shipped_network,
    card_path,
    load_shipped_checkpoint,
    verify_shipped_checkpoint,
)


def _shipped(folder: Path, net: torch.nn.Module) -> Path:
    """A shipped file in the exporter's layout (fp16 state dict, meta, format) and its minimal card."""
    out = folder / "demo_network.pt"
    state = {k: v.half() if v.is_floating_point() else v for k, v in net.state_dict().items()}
    meta = {"config": {}, "net_config": NetworkConfig.preset("demo").to_dict(), "obj_ids": [1], "n_objects": 1}
    torch.save({"model_state_dict": state, "meta": meta, "format": SHIPPED_FORMAT}, out)
    card_path(out).write_text(json.dumps({"file": out.name, "sha256": file_sha256(out)}))
    return out


def test_a_verified_file_loads_as_fp32_and_builds(tmp_path: Path, network_cache) -> None:
    net = network_cache("demo")
    shipped = load_shipped_checkpoint(_shipped(tmp_path, net))
    assert shipped.meta["obj_ids"] == [1] and shipped.card["file"] == "demo_network.pt"
    for key, value in net.state_dict().items():
        if value.is_floating_point():
            assert shipped.state_dict[key].dtype == torch.float32
            torch.testing.assert_close(shipped.state_dict[key], value.half().float())
    model = build_shipped_network(shipped)
    assert not model.training and model.state_dict().keys() == net.state_dict().keys()


def test_tampered_or_unverifiable_files_are_refused(tmp_path: Path, network_cache) -> None:
    out = _shipped(tmp_path, network_cache("demo"))
    verify_shipped_checkpoint(out)
    data = bytearray(out.read_bytes())
    data[len(data) // 2] ^= 0x01  # one flipped bit in the middle of the tensors
    out.write_bytes(bytes(data))
    with pytest.raises(ShippedCheckpointError, match=r"demo_network\.pt: SHA-256 .* corrupt or was edited"):
        load_shipped_checkpoint(out)
    card_path(out).unlink()
    with pytest.raises(ShippedCheckpointError, match="model card demo_network.card.json is missing"):
        verify_shipped_checkpoint(out)
    card_path(out).write_text("{not json")
    with pytest.raises(ShippedCheckpointError, match="not a model card"):
        verify_shipped_checkpoint(out)
    with pytest.raises(ShippedCheckpointError, match="not found"):
        verify_shipped_checkpoint(tmp_path / "absent.pt")
