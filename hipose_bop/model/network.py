"""HiPose network: FFB6D full-flow bidirectional RGB/point fusion with a mask + code head.

Pure PyTorch re-implementation of HiPose `models/ffb6d.py` (`docs/method.md` §6). The RGB branch is a
timm ConvNeXt stem + stages 0-2, then PSP and PSPNet up-sampling; the point branch is RandLA-Net;
point-to-RGB (p2r) and RGB-to-point (r2p) fusion happen at the 4 encoder and 3 decoder levels; the
head maps the fused per-point features to 1 mask logit and d code logits.

Module attribute names equal the original's (`cnn_pre_stages`, `rndla_ds_stages`,
`ds_fuse_r2p_pre_layers`, ... `prediction_head`) so an original state dict loads by identity
(after prefix handling, see :mod:`hipose_bop.model.convert`). The original's `final` conv is a
single module used by `cnn_up_stages[2]` and `cnn_up_stages[3]` (tied weights, both keys in the
state dict); we keep that (parity, docs/method.md §17.5).

Forward contract (coordinated with the input pipeline and the loss)::

    out = net(inputs)             # inputs: dict of tensors named as in the original (docs/method.md §6.2)
    out["logits"]       (B, 1 + d, N)   raw head output, channel 0 = mask, 1.. = code bits (MSB first)
    out["mask_logits"]  (B, N)          = logits[:, 0]
    out["code_logits"]  (B, d, N)       = logits[:, 1:]

All logits are pre-sigmoid. Required input keys and per-sample shapes: ``rgb`` (3, H, W) float,
normalised; ``cld_rgb_nrm`` (9, N) float; ``choose`` (1, N) int64; and the index tensors of
:func:`hipose_bop.model.randla.point_index_shapes` (built by
:func:`hipose_bop.model.randla.build_point_indices`).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, cast

import torch
from torch import Tensor, nn

from hipose_bop.model.backbone_weights import (
    BackboneWeights,
    backbone_choice,
    load_trunk_weights,
    timm_pretrained_model,
)
from hipose_bop.model.blocks import ConvNormAct
from hipose_bop.model.presets import NetworkConfig
from hipose_bop.model.psp import LogSoftmaxConv, PSPModule, PSPUpsample
from hipose_bop.model.randla import (
    BatchNormArgs,
    DilatedResBlock,
    PointConv,
    build_point_indices,
    nearest_to_features,
    neighbours_to_maxpool,
    point_index_shapes,
)

__all__ = [
    "FusionConv",
    "HiPoseNet",
    "build_network",
    "count_parameters",
    "network_from_meta",
    "convnext_trunk_from_timm",
    "synthetic_inputs",
]


class FusionConv(ConvNormAct):
    """FFB6D `pytorch_utils.Conv2d/Conv1d`: 1x1 conv -> BN (torch defaults) -> ReLU.

    Keys: ``conv.weight`` [, ``conv.bias`` when bn=False], ``normlayer.bn.*``. Kaiming-normal weights,
    zero bias, as the original. Input (B, C, N[, 1]).
    """

    def __init__(
        self, in_channels: int, out_channels: int, *, dim: int = 2, bn: bool = True, activation: bool = True
    ) -> None:
        super().__init__(in_channels, out_channels, dim=dim, bn=bn, norm_name="normlayer",
                         activation=_relu if activation else None)


def _relu() -> nn.Module:
    return nn.ReLU(inplace=True)


def convnext_trunk_from_timm(
    backbone: str, weights: Path | str | None = None, allow_download: bool = False
) -> tuple[nn.Module, list[nn.Module], list[int], BackboneWeights]:
    """Stem, stages 0-2, their channel widths and what initialised them, of a timm ConvNeXt.

    ``weights`` (:mod:`hipose_bop.model.backbone_weights`): None / "none" = random init; "timm" =
    timm's ImageNet weights, downloaded only when ``allow_download``; else a local timm or
    torchvision weights file, checked key by key.
    """
    import timm  # local import: timm is heavy and only needed at build time

    choice = backbone_choice(weights)
    if choice == "timm":
        model, info = timm_pretrained_model(backbone, allow_download)
    else:
        model = timm.create_model(backbone, pretrained=False)
        info = BackboneWeights("none")
        if choice == "file":
            info = load_trunk_weights(model, Path(str(weights)), backbone)
    # timm sets stem, stages and feature_info (a list of dicts) on the model; nn.Module's type cannot see them
    stages = [model.get_submodule(f"stages.{i}") for i in range(3)]
    feature_info = cast(list[dict[str, Any]], model.feature_info)
    widths = [int(info_["num_chs"]) for info_ in feature_info[:3]]
    return model.get_submodule("stem"), stages, widths, info


class HiPoseNet(nn.Module):
    """FFB6D-style RGB-D network with a HiPose head (see the module docstring for the contract)."""

    def __init__(self, config: NetworkConfig, allow_download: bool = False) -> None:
        super().__init__()
        self.config = config
        stem, stages, widths, weights_info = convnext_trunk_from_timm(config.backbone, config.backbone_weights,
                                                                      allow_download)
        self.backbone_weights_info = weights_info  # recorded in training checkpoints (not a module)
        bn_kw = BatchNormArgs(bn_eps=config.randla_bn_eps, bn_momentum=config.randla_bn_momentum)
        up_rgb = list(config.up_rgb_channels)
        d_out = list(config.rndla_d_out)
        self.ds_rgb_oc = [*widths, config.psp_out_channels]
        self.ds_rndla_oc = [2 * d for d in d_out]
        self.up_rgb_oc = up_rgb
        self.up_rndla_oc = [self.ds_rndla_oc[-2], self.ds_rndla_oc[-3], self.ds_rndla_oc[-4], self.ds_rndla_oc[0]]

        # Registration order reproduces the original state-dict key order (docs/method.md §6.6 key lists).
        # ---- RGB branch (ConvNeXt + PSPNet); Sequential wrappers reproduce the original key paths.
        self.cnn_pre_stages = stem
        self.rndla_pre_stages = PointConv(config.in_point_channels, 8, dim=1, **bn_kw)
        drop_psp = nn.Dropout2d(p=config.psp_dropout)
        drop_up = nn.Dropout2d(p=config.up_dropout)
        self.cnn_ds_stages = nn.ModuleList(
            [*stages, nn.Sequential(PSPModule(widths[2], config.psp_out_channels, config.psp_sizes), drop_psp)]
        )
        final = LogSoftmaxConv(up_rgb[1], up_rgb[1])  # one module in two stages: tied weights (parity)
        self.cnn_up_stages = nn.ModuleList(
            [
                nn.Sequential(PSPUpsample(config.psp_out_channels, up_rgb[0]), drop_up),
                nn.Sequential(PSPUpsample(up_rgb[0], up_rgb[1]), drop_up),
                nn.Sequential(final),
                nn.Sequential(PSPUpsample(up_rgb[1], up_rgb[2]), final),
            ]
        )
        self.up_4 = nn.Sequential(
            PSPUpsample(up_rgb[2], up_rgb[2]), nn.Conv2d(up_rgb[2], up_rgb[2], kernel_size=1), nn.LogSoftmax(dim=1)
        )

        # ---- point branch (RandLA encoder/decoder; decoder_0 and fc1..3 are unused in the original).
        blocks, d_in = [], 8
        for d in d_out:
            blocks.append(DilatedResBlock(d_in, d, **bn_kw))
            d_in = 2 * d
        self.rndla_ds_stages = nn.ModuleList(blocks)

        # ---- fusion layers (FFB6D pytorch_utils: BN eps 1e-5, momentum 0.1, ReLU).
        def fusion_layers(src: list[int], dst: list[int], pre: bool) -> nn.ModuleList:
            if pre:
                return nn.ModuleList(FusionConv(s, d) for s, d in zip(src, dst))
            return nn.ModuleList(FusionConv(2 * d, d) for d in dst)

        self.ds_fuse_r2p_pre_layers = fusion_layers(self.ds_rgb_oc, self.ds_rndla_oc, True)
        self.ds_fuse_r2p_fuse_layers = fusion_layers(self.ds_rgb_oc, self.ds_rndla_oc, False)
        self.ds_fuse_p2r_pre_layers = fusion_layers(self.ds_rndla_oc, self.ds_rgb_oc, True)
        self.ds_fuse_p2r_fuse_layers = fusion_layers(self.ds_rndla_oc, self.ds_rgb_oc, False)
        decoders, prev = [], self.ds_rndla_oc[-1]
        for j in range(4):
            skip = self.ds_rndla_oc[-j - 2] if j < 3 else self.ds_rndla_oc[0]
            decoders.append(PointConv(prev + skip, self.up_rndla_oc[j], **bn_kw))
            prev = self.up_rndla_oc[j]
        self.rndla_up_stages = nn.ModuleList(decoders)
        up_rndla3 = self.up_rndla_oc[:3]
        self.up_fuse_r2p_pre_layers = fusion_layers(up_rgb, up_rndla3, True)
        self.up_fuse_r2p_fuse_layers = fusion_layers(up_rgb, up_rndla3, False)
        self.up_fuse_p2r_pre_layers = fusion_layers(up_rndla3, up_rgb, True)
        self.up_fuse_p2r_fuse_layers = fusion_layers(up_rndla3, up_rgb, False)

        # ---- head: 3 x (Conv1d + BN + ReLU) + Conv1d -> 1 + d.
        head_in = self.up_rndla_oc[-1] + up_rgb[-1]
        hc = config.head_channels
        self.prediction_head = nn.Sequential(
            FusionConv(head_in, hc, dim=1),
            FusionConv(hc, hc, dim=1),
            FusionConv(hc, hc, dim=1),
            FusionConv(hc, config.n_outputs, dim=1, bn=False, activation=False),
        )

    # ------------------------------------------------------------------------------------------
    def _check_inputs(self, inputs: Mapping[str, Tensor]) -> tuple[int, int, int]:
        """Validate keys, dtypes and shapes; returns (B, N, crop side). Index ranges are not checked."""
        for key in ("rgb", "cld_rgb_nrm", "choose"):
            if key not in inputs:
                raise ValueError(f"HiPoseNet inputs: missing key {key!r}")
        rgb, cld, choose = inputs["rgb"], inputs["cld_rgb_nrm"], inputs["choose"]
        if rgb.dim() != 4 or rgb.shape[1] != 3 or rgb.shape[2] != rgb.shape[3] or rgb.shape[2] % 16:
            raise ValueError(f"HiPoseNet inputs['rgb']: expected (B, 3, S, S) with S % 16 == 0; got {tuple(rgb.shape)}")
        b, side = rgb.shape[0], rgb.shape[2]
        c_in = self.config.in_point_channels
        if cld.dim() != 3 or cld.shape[0] != b or cld.shape[1] != c_in:
            raise ValueError(f"HiPoseNet inputs['cld_rgb_nrm']: expected ({b}, {c_in}, N); got {tuple(cld.shape)}")
        n = cld.shape[2]
        if tuple(choose.shape) != (b, 1, n) or choose.dtype != torch.int64:
            raise ValueError(
                f"HiPoseNet inputs['choose']: expected int64 ({b}, 1, {n}); got {choose.dtype} {tuple(choose.shape)}"
            )
        for key, shape in point_index_shapes(self.config, n_points=n, crop_size=side).items():
            if key not in inputs:
                raise ValueError(f"HiPoseNet inputs: missing key {key!r} (expected shape (B,) + {shape})")
            value = inputs[key]
            if tuple(value.shape) != (b, *shape):
                raise ValueError(f"HiPoseNet inputs[{key!r}]: expected shape {(b, *shape)}; got {tuple(value.shape)}")
            if not key.startswith("cld_xyz") and value.dtype != torch.int64:
                raise ValueError(f"HiPoseNet inputs[{key!r}]: expected int64 indices; got {value.dtype}")
        dtype = self.rndla_pre_stages.conv.weight.dtype
        for key in ("rgb", "cld_rgb_nrm", *(f"cld_xyz{i}" for i in range(4))):
            if inputs[key].dtype != dtype:
                raise ValueError(
                    f"HiPoseNet inputs[{key!r}]: expected {dtype} like the network; got {inputs[key].dtype}"
                )
        return b, n, side

    def forward(self, inputs: Mapping[str, Tensor]) -> dict[str, Tensor]:
        """inputs: dict of (B, ...) tensors (module docstring) -> dict(logits, mask_logits, code_logits)."""
        b, n, _ = self._check_inputs(inputs)
        rgb = self.cnn_pre_stages(inputs["rgb"])
        p = self.rndla_pre_stages(inputs["cld_rgb_nrm"]).unsqueeze(3)  # (B, 8, N, 1)

        ds_emb: list[Tensor] = []
        for i in range(4):
            rgb0 = self.cnn_ds_stages[i](rgb)
            _, c, hr, wr = rgb0.shape
            f_enc = self.rndla_ds_stages[i](p, inputs[f"cld_xyz{i}"], inputs[f"cld_nei_idx{i}"])
            p0 = neighbours_to_maxpool(f_enc, inputs[f"cld_sub_idx{i}"])
            if i == 0:
                ds_emb.append(f_enc)
            p2r = nearest_to_features(self.ds_fuse_p2r_pre_layers[i](p0), inputs[f"p2r_ds_nei_idx{i}"])
            rgb = self.ds_fuse_p2r_fuse_layers[i](torch.cat([rgb0, p2r.view(b, -1, hr, wr)], dim=1))
            r2p = neighbours_to_maxpool(rgb0.reshape(b, c, hr * wr), inputs[f"r2p_ds_nei_idx{i}"])
            p = self.ds_fuse_r2p_fuse_layers[i](torch.cat([p0, self.ds_fuse_r2p_pre_layers[i](r2p)], dim=1))
            ds_emb.append(p)

        for j in range(3):
            rgb0 = self.cnn_up_stages[j](rgb)
            _, c, hr, wr = rgb0.shape
            f_interp = nearest_to_features(p, inputs[f"cld_interp_idx{3 - j}"])
            p0 = self.rndla_up_stages[j](torch.cat([ds_emb[-j - 2], f_interp], dim=1))
            p2r = nearest_to_features(self.up_fuse_p2r_pre_layers[j](p0), inputs[f"p2r_up_nei_idx{j}"])
            rgb = self.up_fuse_p2r_fuse_layers[j](torch.cat([rgb0, p2r.view(b, -1, hr, wr)], dim=1))
            r2p = neighbours_to_maxpool(rgb0.reshape(b, c, hr * wr), inputs[f"r2p_up_nei_idx{j}"])
            p = self.up_fuse_r2p_fuse_layers[j](torch.cat([p0, self.up_fuse_r2p_pre_layers[j](r2p)], dim=1))

        rgb = self.up_4(self.cnn_up_stages[3](rgb))
        f_interp = nearest_to_features(p, inputs["cld_interp_idx0"])
        p = self.rndla_up_stages[3](torch.cat([ds_emb[0], f_interp], dim=1)).squeeze(-1)  # (B, C_p, N)
        c_rgb = rgb.shape[1]
        rgb_at_points = torch.gather(rgb.reshape(b, c_rgb, -1), 2, inputs["choose"].expand(b, c_rgb, n))
        logits = self.prediction_head(torch.cat([rgb_at_points, p], dim=1))
        return {"logits": logits, "mask_logits": logits[:, 0], "code_logits": logits[:, 1:]}


def build_network(config: NetworkConfig | str = "convnext_base", **overrides: object) -> HiPoseNet:
    """A :class:`HiPoseNet` from a config or a preset name, e.g. ``build_network("demo")``."""
    if isinstance(config, str):
        config = NetworkConfig.preset(config, **overrides)
    elif overrides:
        config = config.replace(**overrides)
    return HiPoseNet(config)


def network_from_meta(meta: dict[str, Any], state_dict: dict[str, Any]) -> tuple[HiPoseNet, NetworkConfig, list[int]]:
    """The HiPoseNet a checkpoint's ``meta`` describes (``net_config``, ``obj_ids``: one 17-channel head
    block per object) with ``state_dict`` loaded; returns (model, input-pipeline NetworkConfig, obj_ids).
    The trained weights replace the backbone's pretrained ones, so that file is not reopened. A meta or
    state that does not fit raises what it raises (KeyError, ValueError, RuntimeError, ...): callers
    turn it into their one-line error naming the file."""
    net_config = NetworkConfig.from_dict({**meta["net_config"], "backbone_weights": None})
    obj_ids = [int(o) for o in meta["obj_ids"]]
    # A "shared" head (train config model.head) is one 17-channel head for all objects.
    widen = len(obj_ids) > 1 and meta.get("head", "per_object") == "per_object"
    head = net_config.replace(n_code_bits=17 * len(obj_ids) - 1) if widen else net_config
    model = HiPoseNet(head)
    model.load_state_dict(state_dict)
    return model, net_config, obj_ids


def count_parameters(model: nn.Module, trainable_only: bool = False) -> int:
    """Number of distinct parameters (tied weights counted once, as the original's 72,791,373)."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)


def synthetic_inputs(
    config: NetworkConfig,
    batch_size: int = 1,
    *,
    n_points: int | None = None,
    crop_size: int | None = None,
    seed: int = 0,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str = "cpu",
) -> dict[str, Tensor]:
    """Random but well-formed network inputs (benchmarks, tests): a smooth synthetic depth crop.

    Builds a (S, S, 3) xyz map in metres (a tilted noisy surface ~0.5-0.7 m away, about 10 % of the
    pixels invalid), samples N valid pixels in random order, and computes every index tensor with
    :func:`build_point_indices` exactly as for real data. ``rgb`` is N(0, 1) noise (normalised
    image), the point colours are uniform 0-255 (raw, as the original) and the normals unit vectors.
    """
    n = config.n_points if n_points is None else n_points
    side = config.crop_size if crop_size is None else crop_size
    gen = torch.Generator().manual_seed(seed)
    axis = torch.arange(side, dtype=torch.float64)
    v, u = torch.meshgrid(axis, axis, indexing="ij")
    f = 1.2 * side  # focal length of the resized crop, roughly LM-O's after crop-resize
    samples = []
    for _ in range(batch_size):
        z = 0.5 + 0.2 * (u / side) + 0.01 * torch.rand(side, side, generator=gen, dtype=torch.float64)
        valid = torch.rand(side, side, generator=gen) > 0.1
        z = z * valid
        xyz = torch.stack([(u - side / 2) * z / f, (v - side / 2) * z / f, z], dim=-1)
        valid_idx = valid.flatten().nonzero().squeeze(1)
        order = valid_idx[torch.randperm(valid_idx.numel(), generator=gen)]
        choose = order[:n] if order.numel() >= n else order.repeat(n // order.numel() + 1)[:n]
        samples.append((xyz.to(dtype), choose))
    xyz_map = torch.stack([s[0] for s in samples])
    choose = torch.stack([s[1] for s in samples])
    inputs = build_point_indices(xyz_map, choose, config)
    cloud = inputs["cld_xyz0"]
    colours = 255.0 * torch.rand(batch_size, n, 3, generator=gen, dtype=torch.float64).to(dtype)
    normals = torch.nn.functional.normalize(torch.randn(batch_size, n, 3, generator=gen, dtype=torch.float64), dim=-1)
    inputs["cld_rgb_nrm"] = torch.cat([cloud, colours, normals.to(dtype)], dim=-1).transpose(1, 2).contiguous()
    inputs["choose"] = choose.unsqueeze(1)
    inputs["rgb"] = torch.randn(batch_size, 3, side, side, generator=gen, dtype=torch.float64).to(dtype)
    return {key: value.to(device) for key, value in inputs.items()}
