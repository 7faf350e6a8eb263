"""HiPose network inputs from one RGB-D frame and a 2D box (docs/method.md §3.2, §6.2, §9.2-9.3).

Pipeline (``frame_to_crop_inputs``):
box (xywh px) -> padded box (x1.5, ``pad_box_xywh``) -> square box (``box_to_square_box``) ->
256x256 crops of RGB (INTER_LINEAR), depth / mask / code image (INTER_NEAREST)
(``crop_square_resize``) and crop intrinsics (``K_to_crop_K``) -> camera-frame points in metres
(``depth_mm_to_xyz_m``) -> normals (``hipose_bop.model.normals``) -> 2730 sampled valid pixels
(``sample_point_indices``) -> 9-channel point input, targets.

Parity decisions (docs/method.md §17), each with a switch where both are useful:
- **Colour order** (``color_order``, default ``"bgr"`` = parity): the original reads images
  with cv2 (BGR), hands them to torchvision as if RGB and normalises them with the ImageNet
  RGB mean/std, and puts *raw BGR 0-255* colours into the point cloud. Pretrained released
  checkpoints expect that, so "bgr" is the default; "rgb" is the fix for models trained here.
- **Crop intrinsics**: cx' = 127.5 + s_x (cx - x - w/2) exactly as the original
  (`get_K_crop_resize`); the pixel-centre-exact value differs by s_x/2 px. Kept for parity.
- **Box integer truncation** (`int()` toward zero) kept exactly, so a square box touching the
  left/top border can be side-1 wide.
- **Sampling** follows FFB6D/HiPose: all valid-depth pixels of the crop (not only the object),
  n chosen without replacement keeping their order, or wrapped (`np.pad(..., 'wrap')`) when
  too few, then shuffled (RandLA level i keeps the first N_i points). Random draws come from a
  seeded ``np.random.Generator`` instead of the global numpy RNG (fix: reproducible workers).
- **Empty crops** (no valid depth) raise ``EmptyCropError`` instead of returning ``{}``
  (the original's ``{}`` crashes batch collation); the training dataset redraws.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np
import torch
from numpy.typing import NDArray

from hipose_bop.encoding.labels import codes_to_bits
from hipose_bop.model.normals import depth_mm_to_normals

__all__ = [
    "CROP_SIZE",
    "N_POINTS",
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "EmptyCropError",
    "CropInputs",
    "pad_box_xywh",
    "box_to_square_box",
    "crop_square_resize",
    "K_to_crop_K",
    "depth_mm_to_xyz_m",
    "sample_point_indices",
    "rgb_to_network_tensor",
    "frame_to_crop_inputs",
    "crop_inputs_to_network_dict",
]

CROP_SIZE = 256
N_POINTS = CROP_SIZE * CROP_SIZE // 24  # 2730, as the original's int(256*256/24)
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
ColorOrder = Literal["bgr", "rgb"]


class EmptyCropError(ValueError):
    """The crop holds no pixel with valid depth, so no point can be sampled."""


@dataclass
class CropInputs:
    """Everything the network and the loss need for one crop (numpy, no batch dimension).

    rgb_crop: (S, S, 3) uint8 in ``color_order``; xyz_map_m: (S, S, 3) float32 camera-frame
    points (0 where depth is invalid); normals: (S, S, 3) float32; choose: (N,) int64 flat pixel
    indices into S*S; cld_rgb_nrm: (9, N) float32 = xyz (m), colour (raw 0-255, ``color_order``),
    normal; K_crop: (3, 3) float64; square_box: (x, y, w, h) ints in the full image;
    mask_gt: (N,) float32 visible-mask target or None; code_gt: (n_bits, N) float32 or None;
    code_id: (N,) int64 GT code per point or None.
    """

    rgb_crop: NDArray[np.uint8]
    xyz_map_m: NDArray[np.float32]
    normals: NDArray[np.float32]
    choose: NDArray[np.int64]
    cld_rgb_nrm: NDArray[np.float32]
    K_crop: NDArray[np.float64]
    square_box: tuple[int, int, int, int]
    color_order: str
    mask_gt: NDArray[np.float32] | None = None
    code_gt: NDArray[np.float32] | None = None
    code_id: NDArray[np.int64] | None = None

    @property
    def xyz_m(self) -> NDArray[np.float32]:
        """Sampled points (N, 3) in metres, camera frame."""
        return np.ascontiguousarray(self.cld_rgb_nrm[:3].T)


def _check_box(box_xywh: object, name: str = "box_xywh") -> tuple[float, float, float, float]:
    box = np.asarray(box_xywh, dtype=np.float64).reshape(-1)
    if box.shape != (4,) or not np.all(np.isfinite(box)):
        raise ValueError(f"{name} must be 4 finite numbers (x, y, w, h) in pixels; got {box_xywh!r}")
    if box[2] <= 0 or box[3] <= 0:
        raise ValueError(f"{name} must have positive width and height; got {box_xywh!r}")
    return float(box[0]), float(box[1]), float(box[2]), float(box[3])


def pad_box_xywh(box_xywh: object, ratio: float = 1.5) -> tuple[int, int, int, int]:
    """Original `padding_Bbox`: box (x, y, w, h) px -> ints (int(cx - pw/2), int(cy - ph/2), pw, ph)
    with pw = int(ratio*w), ph = int(ratio*h). Test-time boxes are int()-truncated first, as the
    detection loader does; pass ints to match that."""
    x, y, w, h = _check_box(box_xywh)
    cx, cy = x + w / 2.0, y + h / 2.0
    pw, ph = int(ratio * w), int(ratio * h)
    return int(cx - pw / 2.0), int(cy - ph / 2.0), pw, ph


def box_to_square_box(box_xywh: object) -> tuple[int, int, int, int]:
    """Original `get_final_Bbox`: the square of side max(w, h) centred on the box, with int()
    truncation toward zero, returned as (x1, y1, x2 - x1, y2 - y1) (may be side-1 at x1 < 0)."""
    x, y, w, h = _check_box(box_xywh)
    cx, cy = x + w / 2.0, y + h / 2.0
    side = max(w, h)
    x1, y1 = int(cx - side / 2.0), int(cy - side / 2.0)
    x2, y2 = int(cx + side / 2.0), int(cy + side / 2.0)
    return x1, y1, x2 - x1, y2 - y1


def crop_square_resize(
    image: NDArray, square_box: tuple[int, int, int, int], size: int = CROP_SIZE, nearest: bool = False
) -> NDArray:
    """Crop ``image`` (H, W[, C]) to ``square_box`` (x, y, w, h) on a zero canvas (parts outside the
    image stay 0) and resize it to (size, size[, C]); INTER_NEAREST for depth/mask/labels."""
    if image.ndim not in (2, 3):
        raise ValueError(f"image must have shape (H, W) or (H, W, C); got {image.shape}")
    x, y, w, h = (int(v) for v in square_box)
    if w <= 0 or h <= 0:
        raise ValueError(f"square_box must have positive size; got {square_box}")
    H, W = image.shape[:2]
    canvas = np.zeros((h, w) + image.shape[2:], dtype=image.dtype)
    sx0, sy0, sx1, sy1 = max(x, 0), max(y, 0), min(x + w, W), min(y + h, H)
    if sx1 > sx0 and sy1 > sy0:
        canvas[sy0 - y : sy1 - y, sx0 - x : sx1 - x] = image[sy0:sy1, sx0:sx1]
    # cv2 cannot resize bool / int64; go through a supported dtype and back.
    work = canvas
    if canvas.dtype == bool:
        work = canvas.astype(np.uint8)
    elif canvas.dtype in (np.int64, np.uint32, np.int32):
        work = canvas.astype(np.float64) if not nearest else canvas.astype(np.int32)
    interp = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
    if nearest and work.dtype == np.int32:
        # INTER_NEAREST on int32 is not supported by every cv2 build: index maths instead
        # (cv2's nearest picks src = floor(dst * scale)).
        ys = np.minimum((np.arange(size) * (h / size)).astype(np.int64), h - 1)
        xs = np.minimum((np.arange(size) * (w / size)).astype(np.int64), w - 1)
        out = work[ys[:, None], xs[None, :]]
    else:
        out = cv2.resize(work, (size, size), interpolation=interp)
    if out.ndim == 2 and image.ndim == 3:
        out = out[..., None]
    return out.astype(image.dtype, copy=False)


def K_to_crop_K(K: NDArray, square_box: tuple[int, int, int, int], size: int = CROP_SIZE) -> NDArray[np.float64]:
    """Original `get_K_crop_resize`: K (3, 3) -> crop K with s = size / w, size / h,
    fx' = s_x fx, cx' = (size - 1)/2 + s_x (cx - x - w/2) (likewise y). Parity formula."""
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"K must have shape (3, 3); got {K.shape}")
    x, y, w, h = (float(v) for v in square_box)
    sx, sy = size / w, size / h
    out = np.array(K, dtype=np.float64)
    out[0, 0], out[1, 1] = K[0, 0] * sx, K[1, 1] * sy
    out[0, 1] = K[0, 1] * sx
    out[0, 2] = (size - 1) / 2.0 + sx * (K[0, 2] - x - w / 2.0)
    out[1, 2] = (size - 1) / 2.0 + sy * (K[1, 2] - y - h / 2.0)
    return out


def depth_mm_to_xyz_m(depth_mm: NDArray, K: NDArray) -> NDArray[np.float32]:
    """Back-project depth (H, W) in mm with K (3, 3) to camera-frame points (H, W, 3) in metres
    (original `dpt_2_pcld`: X = (u - cx) Z / fx with u the column index; 0 where Z <= 1e-8 m)."""
    depth = np.asarray(depth_mm, dtype=np.float64)
    if depth.ndim != 2:
        raise ValueError(f"depth_mm must have shape (H, W); got {depth.shape}")
    K = np.asarray(K, dtype=np.float64)
    z = depth / 1000.0
    v, u = np.indices(depth.shape, dtype=np.float64)
    xyz = np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z], axis=-1)
    xyz[z <= 1e-8] = 0.0
    return xyz.astype(np.float32)


def sample_point_indices(valid_flat: NDArray[np.bool_], n_points: int, rng: np.random.Generator) -> NDArray[np.int64]:
    """Choose ``n_points`` flat indices among the True entries of ``valid_flat`` (P,), as FFB6D:
    without replacement keeping their order, or wrapped when too few; then shuffled."""
    candidates = np.flatnonzero(np.asarray(valid_flat).reshape(-1))
    if candidates.size == 0:
        raise EmptyCropError("no pixel with valid depth in the crop")
    if candidates.size > n_points:
        keep = np.zeros(candidates.size, dtype=bool)
        keep[rng.choice(candidates.size, n_points, replace=False)] = True
        chosen = candidates[keep]
    else:
        chosen = np.pad(candidates, (0, n_points - candidates.size), mode="wrap")
    return chosen[rng.permutation(n_points)].astype(np.int64)


def rgb_to_network_tensor(rgb_crop: NDArray[np.uint8]) -> torch.Tensor:
    """(S, S, 3) uint8 -> (3, S, S) float32: ToTensor then ImageNet Normalize on the channels in
    the order given (the original feeds BGR here, see the module docstring)."""
    t = torch.from_numpy(np.ascontiguousarray(rgb_crop)).permute(2, 0, 1).float() / 255.0
    mean = torch.tensor(IMAGENET_MEAN).view(3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(3, 1, 1)
    return (t - mean) / std


def frame_to_crop_inputs(
    rgb: NDArray[np.uint8],
    depth_mm: NDArray,
    K: NDArray,
    box_xywh: object,
    rng: np.random.Generator,
    *,
    padding: float | None = 1.5,
    truncate_box: bool = True,
    n_points: int = N_POINTS,
    size: int = CROP_SIZE,
    color_order: ColorOrder = "bgr",
    mask_visib: NDArray | None = None,
    code_image: NDArray | None = None,
    n_bits: int = 16,
) -> CropInputs:
    """Build the crop inputs for one box.

    rgb: (H, W, 3) uint8 **RGB** (the project's convention; converted to ``color_order``);
    depth_mm: (H, W) float depth in mm (0 = invalid); K: (3, 3); box_xywh: (x, y, w, h) px;
    padding: ratio for ``pad_box_xywh`` or None when the box is already padded (training's
    jittered box); truncate_box: int()-truncate the box before padding, as the original's
    detection loader does (parity; boxes from ``gt_info`` are ints anyway);
    mask_visib: (H, W) bool/uint8 visible mask; code_image: (H, W) int GT code ids of the object
    rendered alone (0 or -1 = background).
    """
    rgb = np.asarray(rgb)
    depth = np.asarray(depth_mm, dtype=np.float32)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"rgb must be (H, W, 3) uint8; got {rgb.shape} {rgb.dtype}")
    if depth.shape != rgb.shape[:2]:
        raise ValueError(f"depth_mm must have shape {rgb.shape[:2]} like rgb; got {depth.shape}")
    if color_order not in ("bgr", "rgb"):
        raise ValueError(f"color_order must be 'bgr' or 'rgb'; got {color_order!r}")
    for name, arr in (("mask_visib", mask_visib), ("code_image", code_image)):
        if arr is not None and np.asarray(arr).shape != depth.shape:
            raise ValueError(f"{name} must have shape {depth.shape}; got {np.asarray(arr).shape}")
    box_in: tuple[float, ...] = _check_box(box_xywh)
    if truncate_box:
        box_in = tuple(float(int(v)) for v in box_in)
    box = pad_box_xywh(box_in, padding) if padding is not None else tuple(int(v) for v in box_in)
    square = box_to_square_box(box)
    color = rgb[..., ::-1] if color_order == "bgr" else rgb
    rgb_crop = crop_square_resize(np.ascontiguousarray(color), square, size)
    depth_crop = crop_square_resize(depth, square, size, nearest=True)
    K_crop = K_to_crop_K(K, square, size)
    xyz_map = depth_mm_to_xyz_m(depth_crop, K_crop)
    # normalSpeed gets uint16(1000 * depth_m), i.e. the truncated crop depth in mm.
    normals = depth_mm_to_normals(np.trunc(xyz_map[..., 2].astype(np.float64) * 1000.0), K_crop[0, 0], K_crop[1, 1])
    choose = sample_point_indices(xyz_map[..., 2].reshape(-1) > 1e-6, n_points, rng)
    xyz_pts = xyz_map.reshape(-1, 3)[choose]
    rgb_pts = rgb_crop.reshape(-1, 3)[choose].astype(np.float32)  # raw 0-255 (parity)
    nrm_pts = normals.reshape(-1, 3)[choose]
    cld = np.concatenate([xyz_pts, rgb_pts, nrm_pts], axis=1).T.astype(np.float32)
    out = CropInputs(rgb_crop, xyz_map, normals, choose, np.ascontiguousarray(cld), K_crop, square, color_order)
    if mask_visib is not None:
        m = crop_square_resize(np.asarray(mask_visib).astype(np.uint8) > 0, square, size, nearest=True)
        out.mask_gt = m.reshape(-1)[choose].astype(np.float32)
    if code_image is not None:
        codes = crop_square_resize(np.asarray(code_image).astype(np.int32), square, size, nearest=True)
        out.code_id = codes.reshape(-1)[choose].astype(np.int64)
        # (n_bits, N) float32, row j = bit j, MSB first (original: (id >> (15 - j)) & 1); negative ids
        # (background of RGBA labels) give all-zero bits, as background (code 0) does in the original.
        out.code_gt = np.ascontiguousarray(codes_to_bits(out.code_id, n_bits).T, dtype=np.float32)
    return out


def crop_inputs_to_network_dict(
    inputs: CropInputs,
    point_index_builder: Callable[[torch.Tensor, torch.Tensor], Mapping[str, Any]] | None = None,
) -> dict[str, torch.Tensor]:
    """Tensors (no batch dimension) under the original's input names (docs/method.md §6.2): ``rgb``
    (3, S, S), ``cld_rgb_nrm`` (9, N), ``choose`` (1, N), plus the per-level neighbour indices
    from ``point_index_builder(xyz_map_m (S, S, 3) tensor, choose (N,) tensor) -> dict`` (e.g.
    ``functools.partial(hipose_bop.model.randla.build_point_indices, config=net_config)``) when
    given, and the targets ``mask_gt`` (1, N), ``code_gt`` (n_bits, N)."""
    d: dict[str, torch.Tensor] = {
        "rgb": rgb_to_network_tensor(inputs.rgb_crop),
        "cld_rgb_nrm": torch.from_numpy(inputs.cld_rgb_nrm),
        "choose": torch.from_numpy(inputs.choose).view(1, -1),
    }
    if point_index_builder is not None:
        extra = point_index_builder(torch.from_numpy(inputs.xyz_map_m), torch.from_numpy(inputs.choose))
        for key, value in extra.items():
            d[key] = value if isinstance(value, torch.Tensor) else torch.as_tensor(np.asarray(value))
    if inputs.mask_gt is not None:
        d["mask_gt"] = torch.from_numpy(inputs.mask_gt).view(1, -1)
    if inputs.code_gt is not None:
        d["code_gt"] = torch.from_numpy(inputs.code_gt)
    return d
