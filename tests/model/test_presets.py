"""Network presets and config validation."""

from __future__ import annotations

from pathlib import Path

import pytest

from hipose_bop.model import NetworkConfig, get_preset, n_points_for_crop, preset_names


def test_presets_known_values() -> None:
    assert set(preset_names()) == {"convnext_base", "convnext_large", "convnext_tiny", "convnext_small", "demo"}
    base = get_preset("convnext_base")
    assert base.backbone == "convnext_base" and base.backbone_weights is None
    assert base.level_sizes == (2730, 682, 170, 42, 10)
    assert base.n_outputs == 17
    assert (base.randla_bn_eps, base.randla_bn_momentum) == (1e-6, 0.99)
    assert n_points_for_crop(256) == 2730 and n_points_for_crop(128) == 682


def test_overrides_and_round_trip(tmp_path: Path) -> None:
    cfg = get_preset("demo", backbone_weights=str(tmp_path / "w.pth"), n_points=1024, crop_size=128)
    assert isinstance(cfg.backbone_weights, Path)
    again = NetworkConfig.from_dict(cfg.to_dict())
    assert again == cfg
    assert get_preset("demo") != cfg  # presets are not mutated


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"crop_size": 250}, "multiple of 16"),
        ({"n_points": 100}, "vanishes"),
        ({"n_points": 682}, "fewer than"),
        ({"crop_size": 48}, "stride-16 grid"),
        ({"rndla_d_out": (8, 16, 32)}, "4 entries"),
        ({"n_code_bits": 0}, ">= 1"),
    ],
)
def test_bad_config_values(changes: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        get_preset("convnext_base", **changes)


def test_from_dict_rejects_unknown_fields() -> None:
    with pytest.raises(ValueError, match="unknown key 'dropout'"):
        NetworkConfig.from_dict({"backbone": "convnext_tiny", "dropout": 0.5})
