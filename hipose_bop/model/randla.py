"""RandLA-Net point branch (FFB6D variant) and the neighbour indices it consumes, in pure torch.

`docs/method.md` §6.2-6.3, §9.3. Module and attribute names follow the original (`fc0` -> `conv`,
`bn.bn`; `mlp1`, `lfa`, `att_pooling_1`, ...) so that original checkpoints load by identity.

Index tensors replace the compiled nanoflann op (`DP.knn_search`): exact L2 neighbours from
``torch.cdist`` + ``topk(largest=False)``, sorted ascending; only the order among exactly tied
distances may differ from the original. Shapes use B = batch, N = points, K = neighbours.
"""

from __future__ import annotations

from typing import TypedDict

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from hipose_bop.model.blocks import ConvNormAct
from hipose_bop.model.presets import RGB_DS_STRIDES, RGB_UP_STRIDES, NetworkConfig

__all__ = [
    "BatchNormArgs",
    "PointConv",
    "AttPooling",
    "LocalFeatureAggregation",
    "DilatedResBlock",
    "gather_neighbours",
    "neighbours_to_maxpool",
    "nearest_to_features",
    "KNN_BACKENDS",
    "knn_indices",
    "xyz_map_to_grid",
    "build_point_indices",
    "point_index_shapes",
]

_LEAKY_SLOPE = 0.2


class BatchNormArgs(TypedDict):
    """The batch-norm keywords every RandLA block passes on to its ``PointConv``s."""

    bn_eps: float
    bn_momentum: float


class PointConv(ConvNormAct):
    """RandLA `pytorch_utils.Conv1d/Conv2d`: conv (no bias if BN) -> BN(eps, momentum) -> LeakyReLU(0.2).

    State-dict keys: ``conv.weight`` [, ``conv.bias``], ``bn.bn.{weight,bias,running_*}`` (the original
    wraps the BN in an nn.Sequential child named "bn"). Input (B, C_in, N) for ``dim=1`` or
    (B, C_in, N, K) for ``dim=2``.
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        *,
        dim: int = 2,
        bn: bool = True,
        activation: bool = True,
        bn_eps: float = 1e-6,
        bn_momentum: float = 0.99,
    ) -> None:
        super().__init__(in_channels, out_channels, dim=dim, bn=bn, norm_name="bn", bn_eps=bn_eps,
                         bn_momentum=bn_momentum, activation=_leaky_relu if activation else None)


def _leaky_relu() -> nn.Module:
    return nn.LeakyReLU(_LEAKY_SLOPE, inplace=True)


def gather_neighbours(points: Tensor, neighbour_idx: Tensor) -> Tensor:
    """Gather per-neighbour rows: points (B, N, C), neighbour_idx (B, M, K) int64 -> (B, M, K, C)."""
    b, m, k = neighbour_idx.shape
    c = points.shape[-1]
    flat = neighbour_idx.reshape(b, m * k, 1).expand(b, m * k, c)
    return torch.gather(points, 1, flat).reshape(b, m, k, c)


def neighbours_to_maxpool(features: Tensor, pool_idx: Tensor) -> Tensor:
    """Max over gathered neighbours (the original `random_sample`).

    features (B, C, N) or (B, C, N, 1); pool_idx (B, M, K) int64 indices into N -> (B, C, M, 1).
    """
    if features.dim() == 4:
        features = features.squeeze(3)
    b, c, _ = features.shape
    _, m, k = pool_idx.shape
    flat = pool_idx.reshape(b, 1, m * k).expand(b, c, m * k)
    gathered = torch.gather(features, 2, flat).reshape(b, c, m, k)
    return gathered.amax(dim=3, keepdim=True)


def nearest_to_features(features: Tensor, interp_idx: Tensor) -> Tensor:
    """Copy each target's nearest source feature (the original `nearest_interpolation`).

    features (B, C, N) or (B, C, N, 1); interp_idx (B, M, 1) int64 indices into N -> (B, C, M, 1).
    """
    if features.dim() == 4:
        features = features.squeeze(3)
    b, c, _ = features.shape
    m = interp_idx.shape[1]
    flat = interp_idx.reshape(b, 1, m).expand(b, c, m)
    return torch.gather(features, 2, flat).unsqueeze(3)


class AttPooling(nn.Module):
    """Attentive pooling over K neighbours: (B, C_in, N, K) -> (B, C_out, N, 1)."""

    def __init__(self, in_channels: int, out_channels: int, bn_eps: float, bn_momentum: float) -> None:
        super().__init__()
        self.fc = nn.Conv2d(in_channels, in_channels, kernel_size=1, bias=False)
        self.mlp = PointConv(in_channels, out_channels, bn_eps=bn_eps, bn_momentum=bn_momentum)

    def forward(self, feature_set: Tensor) -> Tensor:
        scores = F.softmax(self.fc(feature_set), dim=3)
        pooled = (feature_set * scores).sum(dim=3, keepdim=True)
        return self.mlp(pooled)


def _relative_position_encoding(xyz: Tensor, neighbour_idx: Tensor) -> Tensor:
    """[dist, xyz_i - xyz_j, xyz_i, xyz_j] per neighbour: xyz (B, N, 3) -> (B, 10, N, K)."""
    neighbour_xyz = gather_neighbours(xyz, neighbour_idx)
    centre_xyz = xyz.unsqueeze(2).expand_as(neighbour_xyz)
    relative = centre_xyz - neighbour_xyz
    dist = torch.sqrt((relative * relative).sum(dim=-1, keepdim=True))
    encoding = torch.cat([dist, relative, centre_xyz, neighbour_xyz], dim=-1)
    return encoding.permute(0, 3, 1, 2).contiguous()


class LocalFeatureAggregation(nn.Module):
    """RandLA `Building_block` (original name `lfa`): two rounds of position encoding + attentive pooling.

    Input features (B, d_out/2, N, 1), xyz (B, N, 3), neighbour_idx (B, N, K) -> (B, d_out, N, 1).
    """

    def __init__(self, d_out: int, bn_eps: float, bn_momentum: float) -> None:
        super().__init__()
        kw = BatchNormArgs(bn_eps=bn_eps, bn_momentum=bn_momentum)
        self.mlp1 = PointConv(10, d_out // 2, **kw)
        self.att_pooling_1 = AttPooling(d_out, d_out // 2, **kw)
        self.mlp2 = PointConv(d_out // 2, d_out // 2, **kw)
        self.att_pooling_2 = AttPooling(d_out, d_out, **kw)

    def forward(self, xyz: Tensor, features: Tensor, neighbour_idx: Tensor) -> Tensor:
        f_xyz = self.mlp1(_relative_position_encoding(xyz, neighbour_idx))
        f_nb = gather_neighbours(features.squeeze(-1).transpose(1, 2), neighbour_idx).permute(0, 3, 1, 2)
        f_agg = self.att_pooling_1(torch.cat([f_nb, f_xyz], dim=1))
        f_xyz = self.mlp2(f_xyz)
        f_nb = gather_neighbours(f_agg.squeeze(-1).transpose(1, 2), neighbour_idx).permute(0, 3, 1, 2)
        return self.att_pooling_2(torch.cat([f_nb, f_xyz], dim=1))


class DilatedResBlock(nn.Module):
    """RandLA `Dilated_res_block`: (B, d_in, N, 1) -> (B, 2*d_out, N, 1), LeakyReLU(0.2) after the sum."""

    def __init__(self, d_in: int, d_out: int, bn_eps: float = 1e-6, bn_momentum: float = 0.99) -> None:
        super().__init__()
        kw = BatchNormArgs(bn_eps=bn_eps, bn_momentum=bn_momentum)
        self.mlp1 = PointConv(d_in, d_out // 2, **kw)
        self.lfa = LocalFeatureAggregation(d_out, **kw)
        self.mlp2 = PointConv(d_out, d_out * 2, activation=False, **kw)
        self.shortcut = PointConv(d_in, d_out * 2, activation=False, **kw)

    def forward(self, features: Tensor, xyz: Tensor, neighbour_idx: Tensor) -> Tensor:
        f_pc = self.mlp2(self.lfa(xyz, self.mlp1(features), neighbour_idx))
        return F.leaky_relu(f_pc + self.shortcut(features), negative_slope=_LEAKY_SLOPE)


# ----------------------------------------------------------------------------------------------
# Index construction (the original dataset's `__getitem__`, `docs/method.md` §6.2 / §9.3)
# ----------------------------------------------------------------------------------------------


KNN_BACKENDS = ("auto", "torch", "kdtree")


def knn_indices(support: Tensor, query: Tensor, k: int, backend: str = "torch") -> Tensor:
    """k nearest support points of every query point, exact L2, nearest first.

    support (..., M, 3), query (..., Q, 3) -> (..., Q, k) int64 indices into M, on the input device.
    Replaces `DP.knn_search(support, query, k)` (nanoflann). Backends:

    * ``"torch"``: ``cdist`` + ``topk`` (``argmin`` for k = 1), batched, any device. Distances are
      computed without the matmul shortcut of ``cdist`` so near-ties rank as in an exact search.
    * ``"kdtree"``: scipy's exact ``cKDTree`` per sample on the CPU, ~10x faster than cdist for the
      input pipeline's CPU workers (the dense 4096 x 682 distance matrices dominate otherwise).
    * ``"auto"``: ``kdtree`` for CPU tensors, ``torch`` elsewhere.

    Both return the same indices except for the order among exactly equal distances.
    """
    if backend not in KNN_BACKENDS:
        raise ValueError(f"knn_indices: backend must be one of {KNN_BACKENDS}; got {backend!r}")
    if k > support.shape[-2]:
        raise ValueError(f"knn_indices: k={k} exceeds the {support.shape[-2]} support points")
    if backend == "auto":
        backend = "kdtree" if support.device.type == "cpu" else "torch"
    if backend == "kdtree":
        from scipy.spatial import cKDTree  # local import: only the CPU path needs scipy

        batch_shape = query.shape[:-2]
        sup = support.detach().reshape(-1, *support.shape[-2:]).double().cpu().numpy()
        qry = query.detach().reshape(-1, *query.shape[-2:]).double().cpu().numpy()
        if sup.shape[0] != qry.shape[0]:
            raise ValueError("knn_indices: support and query batch shapes differ")
        out = np.stack([cKDTree(s).query(q, k=k)[1].reshape(q.shape[0], k) for s, q in zip(sup, qry)])
        idx = torch.from_numpy(out.astype(np.int64)).reshape(*batch_shape, query.shape[-2], k)
        return idx.to(support.device)
    dist = torch.cdist(query, support, compute_mode="donot_use_mm_for_euclid_dist")
    if k == 1:  # argmin is several times cheaper than topk for the many 1-NN look-ups
        return dist.argmin(dim=-1, keepdim=True)
    return dist.topk(k, dim=-1, largest=False, sorted=True).indices


def xyz_map_to_grid(xyz_map_m: Tensor, stride: int) -> Tensor:
    """Top-left sample of every ``stride`` block (the original ``xyz[:, ::s, ::s]``, not a mean).

    xyz_map_m (..., H, W, 3) -> (..., (H//stride)*(W//stride), 3), row-major; invalid pixels stay (0,0,0).
    """
    h, w = xyz_map_m.shape[-3], xyz_map_m.shape[-2]
    grid = xyz_map_m[..., : (h // stride) * stride : stride, : (w // stride) * stride : stride, :]
    return grid.reshape(*xyz_map_m.shape[:-3], -1, 3)


def point_index_shapes(
    config: NetworkConfig, n_points: int | None = None, crop_size: int | None = None
) -> dict[str, tuple[int, ...]]:
    """Per-sample shape of every coordinate/index input built by :func:`build_point_indices`.

    ``n_points`` / ``crop_size`` default to the config's; the network accepts any N and any crop
    side that is a multiple of 16, so shapes are derived from the actual inputs.
    """
    n = config.n_points if n_points is None else n_points
    side = config.crop_size if crop_size is None else crop_size
    sizes = [n]
    for ratio in config.sub_sampling_ratio:
        sizes.append(sizes[-1] // ratio)
    k = config.rndla_k
    shapes: dict[str, tuple[int, ...]] = {}
    for i in range(4):
        n_i, n_next = sizes[i], sizes[i + 1]
        grid = (side // RGB_DS_STRIDES[i]) ** 2
        shapes[f"cld_xyz{i}"] = (n_i, 3)
        shapes[f"cld_nei_idx{i}"] = (n_i, k)
        shapes[f"cld_sub_idx{i}"] = (n_next, k)
        shapes[f"cld_interp_idx{i}"] = (n_i, 1)
        shapes[f"r2p_ds_nei_idx{i}"] = (n_next, k)
        shapes[f"p2r_ds_nei_idx{i}"] = (grid, 1)
    for j in range(3):
        grid = (side // RGB_UP_STRIDES[j]) ** 2
        shapes[f"r2p_up_nei_idx{j}"] = (sizes[3 - j], k)
        shapes[f"p2r_up_nei_idx{j}"] = (grid, 1)
    return shapes


def build_point_indices(
    xyz_map_m: Tensor, choose: Tensor, config: NetworkConfig, backend: str = "auto"
) -> dict[str, Tensor]:
    """All per-level coordinates and neighbour indices of the network input, as the original builds them.

    Args:
        xyz_map_m: (H, W, 3) or (B, H, W, 3) back-projected crop in metres (camera frame), zeros at
            invalid depth; H = W (``config.crop_size`` = 256 normally; any multiple of 16). The RGB
            grids are strided samples of this map, so the whole map is needed, not only the points.
        choose: (N,), (1, N), (B, N) or (B, 1, N) int64 flat pixel indices (row-major in H*W) of the
            sampled points, already in the shuffled order of the pipeline (level i+1 = first N_i//4).
        config: network configuration (k, sub-sampling ratios); N is taken from ``choose``.
        backend: neighbour search of :func:`knn_indices` (``auto`` = scipy KD-tree on CPU, torch
            cdist/topk on GPU).

    Returns:
        dict with ``cld_xyz{i}`` (N_i, 3) float, ``cld_nei_idx{i}`` (N_i, k), ``cld_sub_idx{i}``
        (N_{i+1}, k), ``cld_interp_idx{i}`` (N_i, 1), ``r2p_ds_nei_idx{i}`` (N_{i+1}, k),
        ``p2r_ds_nei_idx{i}`` ((H/s_i)^2, 1) for i = 0..3 and ``r2p_up_nei_idx{j}`` (N_{3-j}, k),
        ``p2r_up_nei_idx{j}`` ((H/u_j)^2, 1) for j = 0..2 (all int64), with a leading B when the
        inputs are batched. ``cld_xyz{i}`` keeps the dtype of ``xyz_map_m``.
    """
    if not torch.is_tensor(xyz_map_m) or xyz_map_m.dim() not in (3, 4) or xyz_map_m.shape[-1] != 3:
        shape = tuple(xyz_map_m.shape) if torch.is_tensor(xyz_map_m) else type(xyz_map_m).__name__
        raise ValueError(f"build_point_indices: xyz_map_m must be a tensor (H, W, 3) or (B, H, W, 3); got {shape}")
    if not xyz_map_m.is_floating_point():
        raise ValueError(f"build_point_indices: xyz_map_m must be floating point; got {xyz_map_m.dtype}")
    batched = xyz_map_m.dim() == 4
    xyz_b = xyz_map_m if batched else xyz_map_m.unsqueeze(0)
    b, h, w, _ = xyz_b.shape
    if h != w or h % 16 != 0:
        raise ValueError(
            f"build_point_indices: xyz_map_m must be a square crop with side a multiple of 16; got {h}x{w}"
        )
    if not torch.is_tensor(choose) or choose.dtype not in (torch.int64, torch.int32):
        raise ValueError("build_point_indices: choose must be an int64 tensor of flat pixel indices")
    choose_b = choose.reshape(b, -1).long()
    n = choose_b.shape[1]
    if n < config.rndla_k:
        raise ValueError(f"build_point_indices: choose has {n} points; at least rndla_k={config.rndla_k} needed")
    if int(choose_b.min()) < 0 or int(choose_b.max()) >= h * w:
        raise ValueError(f"build_point_indices: choose indices must lie in [0, {h * w})")

    flat = xyz_b.reshape(b, h * w, 3)
    cloud = torch.gather(flat, 1, choose_b.unsqueeze(-1).expand(b, n, 3))
    grids = {s: xyz_map_to_grid(xyz_b, s) for s in sorted(set(RGB_DS_STRIDES) | set(RGB_UP_STRIDES))}
    k = config.rndla_k

    def knn(support: Tensor, query: Tensor, kk: int) -> Tensor:
        return knn_indices(support, query, kk, backend=backend)

    out: dict[str, Tensor] = {}
    for i, ratio in enumerate(config.sub_sampling_ratio):
        n_sub = cloud.shape[1] // ratio
        nei = knn(cloud, cloud, k)
        sub = cloud[:, :n_sub]  # the order is already random, so a prefix is a random subset
        grid = grids[RGB_DS_STRIDES[i]]
        out[f"cld_xyz{i}"] = cloud
        out[f"cld_nei_idx{i}"] = nei
        out[f"cld_sub_idx{i}"] = nei[:, :n_sub]
        out[f"cld_interp_idx{i}"] = knn(sub, cloud, 1)
        out[f"r2p_ds_nei_idx{i}"] = knn(grid, sub, k)
        out[f"p2r_ds_nei_idx{i}"] = knn(sub, grid, 1)
        cloud = sub
    for j, stride in enumerate(RGB_UP_STRIDES):
        level_xyz = out[f"cld_xyz{3 - j}"]
        grid = grids[stride]
        out[f"r2p_up_nei_idx{j}"] = knn(grid, level_xyz, k)
        out[f"p2r_up_nei_idx{j}"] = knn(level_xyz, grid, 1)
    if not batched:
        out = {key: value[0] for key, value in out.items()}
    return {key: value.contiguous() for key, value in out.items()}
