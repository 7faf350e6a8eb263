"""The committed demo network (hipose_bop/assets/demo_network.pt): it loads through the SHA-256
check and the weights_only path, its model card carries the provenance the README promises, and an
edited copy is refused with a message that names it."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch

from hipose_bop.model.loading import load_trained_network
from hipose_bop.model.shipped import (
    ShippedCheckpointError,
    build_shipped_network,
    card_path,
    load_shipped_checkpoint,
    verify_shipped_checkpoint,
)
from hipose_bop.pipeline.demo import SHIPPED_DEMO_NETWORK, compare_with_shipped
from hipose_bop.train.export import is_absolute_path

CARD_FIELDS = ("sha256", "bytes", "command", "config", "commit", "steps", "wall_time_s", "machine",
               "learning_curve_png", "learning_curve", "held_out_metrics", "net_config", "obj_ids")


def test_shipped_demo_network_loads_and_is_verified() -> None:
    card = verify_shipped_checkpoint(SHIPPED_DEMO_NETWORK)
    assert SHIPPED_DEMO_NETWORK.stat().st_size <= 20 * 2**20 and card["bytes"] == SHIPPED_DEMO_NETWORK.stat().st_size
    assert all(card.get(k) not in (None, "", {}) for k in CARD_FIELDS), [k for k in CARD_FIELDS if not card.get(k)]
    png = SHIPPED_DEMO_NETWORK.parent / card["learning_curve_png"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    held_out = card["held_out_metrics"]
    assert len(held_out["bit_accuracy_per_level"]) == 16 and "A2" in held_out["add_s_pct"]
    shipped = load_shipped_checkpoint(SHIPPED_DEMO_NETWORK)
    assert all(v.dtype == torch.float32 for v in shipped.state_dict.values() if v.is_floating_point())
    model = build_shipped_network(shipped)
    assert sorted(shipped.meta["obj_ids"]) == sorted(card["obj_ids"])
    assert sum(p.numel() for p in model.parameters()) > 0


def test_edited_copy_of_the_shipped_network_is_refused(tmp_path: Path) -> None:
    copy = tmp_path / SHIPPED_DEMO_NETWORK.name
    shutil.copy(SHIPPED_DEMO_NETWORK, copy)
    shutil.copy(card_path(SHIPPED_DEMO_NETWORK), card_path(copy))
    data = bytearray(copy.read_bytes())
    data[-100] ^= 0x10  # one bit near the end (inside the last tensors)
    copy.write_bytes(bytes(data))
    with pytest.raises(ShippedCheckpointError, match=rf"{copy.name}: SHA-256 .* corrupt or was edited"):
        load_shipped_checkpoint(copy)
    # The inference loader (hipose-bop run / predict --checkpoints FILE) checks the card too.
    with pytest.raises(ShippedCheckpointError, match=rf"{copy.name}: SHA-256 .* corrupt or was edited"):
        load_trained_network(copy)


def test_compare_with_shipped_tells_identical_from_different(tmp_path: Path) -> None:
    shipped = load_shipped_checkpoint(SHIPPED_DEMO_NETWORK)
    same = tmp_path / "same.pt"
    torch.save({"model_state_dict": shipped.state_dict}, same)
    check = compare_with_shipped(same, SHIPPED_DEMO_NETWORK)
    assert check["identical"] and check["n_tensors_differing"] == 0
    changed = dict(shipped.state_dict)
    name = next(k for k, v in changed.items() if v.is_floating_point() and v.numel() > 1)
    changed[name] = changed[name] + 0.5
    other = tmp_path / "other.pt"
    torch.save({"model_state_dict": changed}, other)
    check = compare_with_shipped(other, SHIPPED_DEMO_NETWORK)
    assert not check["identical"] and check["n_tensors_differing"] == 1
    assert check["max_abs_diff"] == pytest.approx(0.5, abs=1e-2)


def _strings(value: object, where: str = "") -> list[tuple[str, str]]:
    if isinstance(value, dict):
        return [hit for k, v in value.items() for hit in _strings(v, f"{where}{k}.")]
    if isinstance(value, list):
        return [hit for i, v in enumerate(value) for hit in _strings(v, f"{where}{i}.")]
    return [(where.rstrip("."), value)] if isinstance(value, str) else []


def test_the_model_card_records_no_absolute_path() -> None:
    """No folder of the training machine: the config's folders are the placeholders of the command."""
    card = verify_shipped_checkpoint(SHIPPED_DEMO_NETWORK)  # the .pt is unchanged: its SHA-256 still matches
    found = [(key, text) for key, text in _strings(card) if is_absolute_path(text)]
    assert found == [], found
    assert card["config"]["dataset"]["root"] == "DATASETS" and "dataset.root=DATASETS" in card["command"]
    assert card["config"]["logging"]["out_dir"] == "RUNS"
