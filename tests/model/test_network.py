"""HiPoseNet: shapes for every preset, exact parameter counts, inputs, batch, dtype, weights."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from hipose_bop.model import (
    NetworkConfig,
    build_network,
    count_parameters,
    synthetic_inputs,
)

SMALL = dict(n_points=1024, crop_size=64)


_FAST_PRESETS = [name for name in NetworkConfig.preset_names() if name != "convnext_large"]


@pytest.mark.parametrize(
    "preset", [*_FAST_PRESETS, pytest.param("convnext_large", marks=pytest.mark.slow)]
)
def test_output_shapes_every_preset(preset: str, network_cache) -> None:
    net = network_cache(preset)
    inputs = synthetic_inputs(net.config, batch_size=2, seed=1, **SMALL)
    with torch.inference_mode():
        out = net(inputs)
    d = net.config.n_code_bits
    assert out["logits"].shape == (2, 1 + d, 1024)
    assert out["mask_logits"].shape == (2, 1024)
    assert out["code_logits"].shape == (2, d, 1024)
    assert torch.equal(out["mask_logits"], out["logits"][:, 0])
    assert torch.equal(out["code_logits"], out["logits"][:, 1:])
    assert torch.isfinite(out["logits"]).all()


@pytest.mark.parametrize(("preset", "expected"), [("convnext_base", 72_791_373), ("convnext_large", 150_940_813)])
def test_exact_parameter_counts(preset: str, expected: int, meta_network) -> None:
    net = meta_network(preset)
    assert count_parameters(net) == expected
    # the tied `final` conv is one module in two stages (counted once, two state-dict keys)
    assert net.cnn_up_stages[2][0] is net.cnn_up_stages[3][1]
    summed = sum(v.numel() for k, v in net.state_dict().items() if "running_" not in k and "num_batches" not in k)
    assert summed - expected == 4160  # `docs/method.md` §6.6


@pytest.mark.parametrize("preset", ["convnext_base", "convnext_large"])
def test_full_size_shapes_on_meta_device(preset: str, meta_network) -> None:
    # Shape inference of the full-size original networks (batch 2, 256x256, 2730 points) without compute.
    net = meta_network(preset).eval()
    inputs = synthetic_inputs(net.config, batch_size=2, device="meta")
    out = net(inputs)
    assert out["logits"].shape == (2, 17, 2730)
    assert out["code_logits"].shape == (2, 16, 2730)


def test_full_size_forward_demo() -> None:
    torch.manual_seed(0)
    net = build_network("demo").eval()
    inputs = synthetic_inputs(net.config, batch_size=1, seed=0)
    assert inputs["rgb"].shape == (1, 3, 256, 256)
    assert inputs["cld_rgb_nrm"].shape == (1, 9, 2730)
    assert inputs["choose"].shape == (1, 1, 2730)
    with torch.inference_mode():
        out = net(inputs)
    assert out["logits"].shape == (1, 17, 2730)


def test_batch_equals_single_in_eval(network_cache) -> None:
    net = network_cache("demo")
    batch = synthetic_inputs(net.config, batch_size=2, seed=3, **SMALL)
    with torch.inference_mode():
        both = net(batch)["logits"]
        for b in range(2):
            single = net({k: v[b : b + 1] for k, v in batch.items()})["logits"]
            torch.testing.assert_close(both[b : b + 1], single, rtol=1e-4, atol=1e-4)


def test_float64_forward() -> None:
    torch.manual_seed(0)
    net = build_network("demo").double().eval()
    inputs = synthetic_inputs(net.config, batch_size=1, dtype=torch.float64, **SMALL)
    with torch.inference_mode():
        out = net(inputs)
    assert out["logits"].dtype == torch.float64


def test_training_step_reaches_every_parameter() -> None:
    torch.manual_seed(0)
    net = build_network("demo").train()
    inputs = synthetic_inputs(net.config, batch_size=2, seed=4, **SMALL)
    out = net(inputs)
    target = (torch.rand_like(out["logits"]) > 0.5).float()
    loss = torch.nn.functional.binary_cross_entropy_with_logits(out["logits"], target)
    loss.backward()
    no_grad = [name for name, p in net.named_parameters() if p.grad is None or not torch.isfinite(p.grad).all()]
    assert no_grad == []


def test_inputs_are_validated(network_cache) -> None:
    net = network_cache("demo")
    good = synthetic_inputs(net.config, batch_size=1, **SMALL)
    missing = {k: v for k, v in good.items() if k != "r2p_up_nei_idx1"}
    with pytest.raises(ValueError, match="r2p_up_nei_idx1"):
        net(missing)
    wrong = dict(good, cld_nei_idx2=good["cld_nei_idx2"][:, :, :8])
    with pytest.raises(ValueError, match="cld_nei_idx2"):
        net(wrong)
    with pytest.raises(ValueError, match="choose"):
        net(dict(good, choose=good["choose"].int()))
    with pytest.raises(ValueError, match="rgb"):
        net(dict(good, rgb=good["rgb"][:, :, :60, :60]))
    with pytest.raises(ValueError, match="cld_rgb_nrm"):
        net(dict(good, cld_rgb_nrm=good["cld_rgb_nrm"][:, :6]))
    with pytest.raises(ValueError, match="cld_xyz1.*float32"):
        net(dict(good, cld_xyz1=good["cld_xyz1"].double()))


def test_original_layer_details(network_cache) -> None:
    net = network_cache("demo")
    bn_rndla = net.rndla_ds_stages[0].mlp1.bn.bn
    bn_fuse = net.ds_fuse_r2p_pre_layers[0].normlayer.bn
    assert (bn_rndla.eps, bn_rndla.momentum) == (1e-6, 0.99)
    assert (bn_fuse.eps, bn_fuse.momentum) == (1e-5, 0.1)
    assert net.prediction_head[3].conv.bias is not None and net.prediction_head[0].conv.bias is None


def test_local_backbone_weights(tmp_path: Path) -> None:
    import timm

    torch.manual_seed(123)
    donor = timm.create_model("convnext_atto", pretrained=False)
    weights = tmp_path / "atto.pth"
    torch.save(donor.state_dict(), weights)
    net = build_network("demo", backbone_weights=weights)
    torch.testing.assert_close(net.cnn_pre_stages[0].weight, donor.stem[0].weight, rtol=0, atol=0)
    torch.testing.assert_close(
        net.cnn_ds_stages[2].blocks[0].conv_dw.weight, donor.stages[2].blocks[0].conv_dw.weight, rtol=0, atol=0
    )
    with pytest.raises(FileNotFoundError, match="backbone_weights"):
        build_network("demo", backbone_weights=tmp_path / "missing.pth")


def test_bad_config_is_rejected() -> None:
    with pytest.raises(ValueError, match="up_rgb_channels"):
        NetworkConfig.preset("demo", up_rgb_channels=(64, 32, 16))
    with pytest.raises(ValueError, match="unknown network preset"):
        NetworkConfig.preset("resnet34")
    with pytest.raises(ValueError, match="ConvNeXt"):
        NetworkConfig.preset("demo", backbone="resnet34")


def test_real_lmo_crop_through_the_input_pipeline(lmo_frame_root: Path, network_cache) -> None:
    # Integration with the input pipeline (hipose_bop.model.inputs, another module): a real LM-O crop.
    import functools

    import numpy as np

    from hipose_bop.data import BopDataset
    from hipose_bop.model import build_point_indices
    from hipose_bop.model.inputs import crop_inputs_to_network_dict, frame_to_crop_inputs

    ds = BopDataset(lmo_frame_root, "lmo")
    crop = frame_to_crop_inputs(
        ds.rgb("test", 2, 3), ds.depth_mm("test", 2, 3), ds.camera("test", 2, 3).K, (200, 150, 120, 120),
        np.random.default_rng(0),
    )
    net = network_cache("demo")
    sample = crop_inputs_to_network_dict(crop, functools.partial(build_point_indices, config=net.config))
    with torch.inference_mode():
        out = net({k: v.unsqueeze(0) for k, v in sample.items()})
    assert out["logits"].shape == (1, 17, 2730)
    assert torch.isfinite(out["logits"]).all()
