"""Backbone weights: local files (timm and torchvision layouts, key by key), timm download only when
allowed (the network call is mocked), random init with a warning for paper presets."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
import torch

from hipose_bop.model.backbone_weights import (
    backbone_choice,
    detect_layout,
    load_trunk_weights,
    to_timm_layout,
    trunk_state_keys,
)
from hipose_bop.model.network import HiPoseNet, convnext_trunk_from_timm
from hipose_bop.model.presets import NetworkConfig


def test_choice_names() -> None:
    assert [backbone_choice(v) for v in (None, "", "none", "None", "timm", "w.pth")] == [
        "none", "none", "none", "none", "timm", "file"]
    assert NetworkConfig.preset("demo", backbone_weights="none").backbone_weights is None
    assert NetworkConfig.preset("demo", backbone_weights="timm").backbone_weights == "timm"


def test_timm_layout_file_is_loaded_and_hashed(tmp_path: Path) -> None:
    import timm

    torch.manual_seed(3)
    donor = timm.create_model("convnext_atto", pretrained=False)
    path = tmp_path / "atto.pth"
    torch.save({"state_dict": donor.state_dict()}, path)  # wrapped, as some releases ship them
    stem, stages, widths, info = convnext_trunk_from_timm("convnext_atto", path)
    assert info.choice == "file" and info.layout == "timm"
    assert info.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    torch.testing.assert_close(stem[0].weight, donor.stem[0].weight, rtol=0, atol=0)
    torch.testing.assert_close(stages[2].blocks[1].mlp.fc2.weight, donor.stages[2].blocks[1].mlp.fc2.weight,
                               rtol=0, atol=0)
    assert widths == [40, 80, 160]


def test_torchvision_layout_gives_the_same_features(tmp_path: Path) -> None:
    import timm
    import torchvision

    torch.manual_seed(4)
    tv = torchvision.models.convnext_tiny(weights=None).eval()
    state = tv.state_dict()
    assert detect_layout(state) == "torchvision"
    path = tmp_path / "tv_tiny.pth"
    torch.save(state, path)
    model = timm.create_model("convnext_tiny", pretrained=False).eval()
    info = load_trunk_weights(model, path, "convnext_tiny")
    assert info.layout == "torchvision"
    mapped = to_timm_layout(state, "torchvision")
    assert set(trunk_state_keys(model)) <= set(mapped)
    torch.testing.assert_close(model.stages[1].blocks[0].gamma, state["features.3.0.layer_scale"].reshape(-1))
    torch.testing.assert_close(model.stages[2].downsample[1].weight, state["features.4.1.weight"])
    # The mapping is right iff the trunk computes what torchvision's features[0:6] compute.
    x = torch.randn(1, 3, 64, 64)
    with torch.no_grad():
        ours = model.stages[2](model.stages[1](model.stages[0](model.stem(x))))
        theirs = tv.features[:6](x)
    torch.testing.assert_close(ours, theirs, rtol=1e-4, atol=1e-4)


def test_mismatched_or_foreign_files_name_the_key(tmp_path: Path) -> None:
    import timm

    femto = tmp_path / "femto.pth"
    torch.save(timm.create_model("convnext_femto", pretrained=False).state_dict(), femto)
    with pytest.raises(ValueError, match=r"femto\.pth: key 'stem\.0\.weight' has shape \(48, 3, 4, 4\)"):
        convnext_trunk_from_timm("convnext_atto", femto)
    state = timm.create_model("convnext_atto", pretrained=False).state_dict()
    del state["stages.1.blocks.0.conv_dw.weight"]
    partial = tmp_path / "partial.pth"
    torch.save(state, partial)
    with pytest.raises(ValueError, match="first 'stages.1.blocks.0.conv_dw.weight'"):
        convnext_trunk_from_timm("convnext_atto", partial)
    foreign = tmp_path / "resnet.pth"
    torch.save({"conv1.weight": torch.zeros(1)}, foreign)
    with pytest.raises(ValueError, match="neither timm ConvNeXt keys"):
        convnext_trunk_from_timm("convnext_atto", foreign)
    with pytest.raises(FileNotFoundError, match="backbone_weights: no such file"):
        convnext_trunk_from_timm("convnext_atto", tmp_path / "missing.pth")


def test_timm_download_needs_permission(monkeypatch: pytest.MonkeyPatch) -> None:
    import timm

    calls: list[tuple[str, bool]] = []
    real_create = timm.create_model

    def fake_create(name: str, pretrained: bool = False, **kwargs: object) -> torch.nn.Module:
        calls.append((name, pretrained))
        return real_create(name, pretrained=False, **kwargs)  # never touches the network

    monkeypatch.setattr(timm, "create_model", fake_create)
    config = NetworkConfig.preset("demo", backbone_weights="timm")
    with pytest.raises(ValueError, match="--allow-download"):
        HiPoseNet(config)
    assert calls == []  # refused before timm was asked for anything
    net = HiPoseNet(config, allow_download=True)
    assert calls == [("convnext_atto", True)]
    assert net.backbone_weights_info.choice == "timm"


def test_paper_preset_without_weights_warns() -> None:
    from hipose_bop.train import load_config

    with pytest.warns(UserWarning, match="random weights.*far below the paper"):
        config = load_config("lmo", ["model.backbone_weights=none"])
    assert config.model.backbone_weights == "none"
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert load_config("lmo").model.backbone_weights == "timm"  # the original's ImageNet weights
        load_config("demo")  # the CPU demo network: no warning


def test_train_refuses_timm_without_allow_download(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from hipose_bop.cli import main as cli_main

    # The build fails before any data is read: nothing is downloaded without --allow-download.
    code = cli_main(["train", "--config", "lmo", "--set", f"dataset.root={tmp_path}",
                     "--set", f"logging.out_dir={tmp_path / 'out'}"])
    assert code == 2
    assert "--allow-download" in capsys.readouterr().err
