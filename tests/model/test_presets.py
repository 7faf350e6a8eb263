"""Network presets and config validation."""

from __future__ import annotations

from pathlib import Path

import pytest

from hipose_bop.model import NetworkConfig, n_points_for_crop
from hipose_bop.model import presets as presets_module


def test_presets_known_values() -> None:
    assert set(NetworkConfig.preset_names()) == {"convnext_base", "convnext_large", "convnext_tiny", "convnext_small",
                                                 "demo"}
    base = NetworkConfig.preset("convnext_base")
    assert base.backbone == "convnext_base" and base.backbone_weights is None
    assert base.level_sizes == (2730, 682, 170, 42, 10)
    assert base.n_outputs == 17
    assert (base.randla_bn_eps, base.randla_bn_momentum) == (1e-6, 0.99)
    assert n_points_for_crop(256) == 2730 and n_points_for_crop(128) == 682


def test_overrides_and_round_trip(tmp_path: Path) -> None:
    cfg = NetworkConfig.preset("demo", backbone_weights=str(tmp_path / "w.pth"), n_points=1024, crop_size=128)
    assert isinstance(cfg.backbone_weights, Path)
    again = NetworkConfig.from_dict(cfg.to_dict())
    assert again == cfg
    assert NetworkConfig.preset("demo") != cfg  # presets are not mutated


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
        NetworkConfig.preset("convnext_base", **changes)


def test_from_dict_rejects_unknown_fields() -> None:
    with pytest.raises(ValueError, match="unknown key 'dropout'"):
        NetworkConfig.from_dict({"backbone": "convnext_tiny", "dropout": 0.5})


def test_preset_keeps_the_name_field_overridable_and_refuses_unknown_names() -> None:
    assert NetworkConfig.preset("demo", name="mine").name == "mine"  # the preset name is positional-only
    with pytest.raises(ValueError, match="unknown network preset 'resnet34'"):
        NetworkConfig.preset("resnet34")


def test_old_spellings_warn_and_agree() -> None:
    with pytest.warns(DeprecationWarning, match=r"get_preset\(\) is deprecated.*NetworkConfig\.preset\(\)"):
        assert presets_module.get_preset("demo", n_points=1024) == NetworkConfig.preset("demo", n_points=1024)
    with pytest.warns(DeprecationWarning, match="NetworkConfig.preset_names"):
        assert presets_module.preset_names() == NetworkConfig.preset_names()
