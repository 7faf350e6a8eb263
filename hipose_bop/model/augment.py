"""Training augmentations (docs/method.md §9.2, §9.4, §14.5): colour, depth.

Every function takes a ``np.random.Generator``; nothing touches the global RNG. The box jitter
(the original's `aug_Bbox`: scale U[0.75, 1.25], shift U[-0.25, 0.25]·(w, h), padding 1.5 applied
inside, int() truncation) is the package's one box jitter,
:func:`hipose_bop.detections.jitter_boxes_xywh` with ``same_scale=True, integer=True``.
- ``augment_color``: numpy/cv2 equivalents of the original imgaug pipeline
  (`build_augmentations(True, True)`), applied with p = 0.8 to the full image before cropping,
  each op with its own probability, in the original order. imgaug is not installed; the ops
  follow imgaug's definitions (SaltAndPepper: replace a fraction p of pixels by 0 or 255;
  CoarseDropout: drop cells of a low-resolution grid at size_percent, upscaled nearest;
  MotionBlur: a k-pixel line kernel at a random angle; ContrastNormalization: 128 + a·(v - 128);
  ``per_channel=q``: with probability q draw one value per channel). Exact imgaug random
  streams are not reproduced (different RNG), only the distributions.
  The colour ops are channel-symmetric, so the result does not depend on RGB vs BGR order.
- ``augment_depth_megapose``: MegaPose's depth transforms (blur, ellipse dropout, Gaussian noise,
  missing pixels), each with p = 0.3, on depth in **mm** (MegaPose works in m: σ = 0.01 m =
  10 mm). The released HiPose configs turn depth augmentation off; the paper uses it (docs/method.md §14.5),
  so the presets enable it (``dataset.depth_aug: megapose``).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "augment_color",
    "augment_depth_megapose",
]


def _per_channel_values(rng: np.random.Generator, low: float, high: float, per_channel: float) -> NDArray:
    if rng.random() < per_channel:
        return rng.uniform(low, high, size=3)
    return np.full(3, rng.uniform(low, high))


def _salt_and_pepper(img: NDArray[np.float32], rng: np.random.Generator, p: float) -> NDArray[np.float32]:
    hit = rng.random(img.shape[:2]) < p
    salt = rng.random(img.shape[:2]) < 0.5
    out = img.copy()
    out[hit & salt] = 255.0
    out[hit & ~salt] = 0.0
    return out


def _motion_blur(img: NDArray[np.float32], rng: np.random.Generator, k: int) -> NDArray[np.float32]:
    kernel = np.zeros((k, k), np.float32)
    kernel[k // 2, :] = 1.0
    rot = cv2.getRotationMatrix2D(((k - 1) / 2.0, (k - 1) / 2.0), float(rng.uniform(0, 360)), 1.0)
    kernel = np.asarray(cv2.warpAffine(kernel, rot, (k, k)), dtype=np.float32)  # cv2 keeps float32
    kernel /= max(kernel.sum(), 1e-6)
    return np.asarray(cv2.filter2D(img, -1, kernel, borderType=cv2.BORDER_REFLECT), dtype=np.float32)


def _coarse_dropout(img: NDArray[np.float32], rng: np.random.Generator, p: float, size_percent: float) -> NDArray:
    h, w = img.shape[:2]
    gh, gw = max(int(round(h * size_percent)), 1), max(int(round(w * size_percent)), 1)
    grid = (rng.random((gh, gw)) >= p).astype(np.uint8)
    keep = cv2.resize(grid, (w, h), interpolation=cv2.INTER_NEAREST).astype(bool)
    return img * keep[..., None]


def augment_color(image: NDArray[np.uint8], rng: np.random.Generator, p: float = 0.8) -> NDArray[np.uint8]:
    """Colour augmentation of a full image (H, W, 3) uint8 (either channel order), seeded.

    With probability ``p`` the nine ops below run in order, each with its own probability
    (original ZebraPose/HiPose list): SaltAndPepper(0.05) @0.3, MotionBlur(k=5) @0.2,
    CoarseDropout(0.1, size_percent=0.05) @0.4, GaussianBlur(σ ~ U[0, 1)) @0.5,
    Add(-20..20, per_channel=0.3) @0.5, Invert(0.2, per_channel=True) @0.4,
    Multiply(0.7..1.4, per_channel=0.8) @0.5, Multiply(0.7..1.4) @0.5,
    ContrastNormalization(0.5..2.0, per_channel=0.3) @0.5.
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"image must be (H, W, 3) uint8; got {image.shape} {image.dtype}")
    if rng.random() >= p:
        return image.copy()
    img = image.astype(np.float32)
    if rng.random() < 0.3:
        img = _salt_and_pepper(img, rng, 0.05)
    if rng.random() < 0.2:
        img = _motion_blur(img, rng, 5)
    if rng.random() < 0.4:
        img = _coarse_dropout(img, rng, 0.1, 0.05)
    if rng.random() < 0.5:
        sigma = float(rng.random())
        if sigma > 1e-3:
            img = np.asarray(cv2.GaussianBlur(img, (0, 0), sigma), dtype=np.float32)
    # Integer-valued ops clip to uint8 between steps, as imgaug does on uint8 images.
    if rng.random() < 0.5:
        img = np.clip(img + np.round(_per_channel_values(rng, -20, 20, 0.3)), 0, 255)
    if rng.random() < 0.4:
        flip = rng.random(3) < 0.2
        img = np.where(flip, 255.0 - img, img)
    if rng.random() < 0.5:
        img = np.clip(img * _per_channel_values(rng, 0.7, 1.4, 0.8), 0, 255)
    if rng.random() < 0.5:
        img = np.clip(img * rng.uniform(0.7, 1.4), 0, 255)
    if rng.random() < 0.5:
        img = np.clip(128.0 + _per_channel_values(rng, 0.5, 2.0, 0.3) * (img - 128.0), 0, 255)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def augment_depth_megapose(
    depth_mm: NDArray, rng: np.random.Generator, p: float = 0.3, noise_std_mm: float = 10.0
) -> NDArray[np.float32]:
    """MegaPose-style depth augmentation of (H, W) depth in mm (0 = invalid), each op with
    probability ``p``: box blur (k ~ randint[3, 7]), ellipse dropout (Poisson(10) ellipses,
    radii ~ Gamma(5, 1) px, centred on valid pixels), Gaussian noise (σ = ``noise_std_mm``
    on valid pixels), missing pixels (a fraction U[0, 0.2] of the valid pixels set to 0)."""
    depth = np.asarray(depth_mm, dtype=np.float32)
    if depth.ndim != 2:
        raise ValueError(f"depth_mm must have shape (H, W); got {depth.shape}")
    out = depth.copy()
    if rng.random() < p:
        k = int(rng.integers(3, 8))
        blurred = cv2.blur(out, (k, k))
        out = np.where(out > 0, blurred, 0.0).astype(np.float32)
    if rng.random() < p:
        valid = np.flatnonzero(out > 0)
        n = int(rng.poisson(10))
        if valid.size and n:
            mask = np.zeros(out.shape, np.uint8)
            centres = rng.choice(valid, n)
            radii = rng.gamma(5.0, 1.0, size=(n, 2))
            angles = rng.uniform(0, 360, size=n)
            for c, r, a in zip(centres, radii, angles, strict=True):  # a few ellipses, not points
                y, x = divmod(int(c), out.shape[1])
                cv2.ellipse(mask, (x, y), (int(round(r[0])), int(round(r[1]))), float(a), 0, 360, 1, -1)
            out[mask > 0] = 0.0
    if rng.random() < p:
        seen = out > 0
        out = np.where(seen, out + rng.normal(0.0, noise_std_mm, out.shape).astype(np.float32), 0.0)
        out = np.maximum(out, 0.0).astype(np.float32)
    if rng.random() < p:
        valid = np.flatnonzero(out > 0)
        frac = rng.uniform(0.0, 0.2)
        drop = rng.choice(valid, int(frac * valid.size), replace=False) if valid.size else valid
        out.reshape(-1)[drop] = 0.0
    return out
