"""Augmentations: seeded determinism, identity at p=0, ranges, shapes and dtypes, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from hipose_bop.detections import jitter_boxes_xywh
from hipose_bop.model.augment import augment_color, augment_depth_megapose


def _image(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (60, 80, 3), dtype=np.uint8)


def test_color_augmentation_is_seeded() -> None:
    img = _image()
    a = augment_color(img, np.random.default_rng(3))
    b = augment_color(img, np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)
    assert a.dtype == np.uint8 and a.shape == img.shape
    outs = [augment_color(img, np.random.default_rng(s)) for s in range(10)]
    assert sum(not np.array_equal(o, img) for o in outs) >= 5  # p = 0.8: most samples change
    np.testing.assert_array_equal(augment_color(img, np.random.default_rng(0), p=0.0), img)
    with pytest.raises(ValueError, match="uint8"):
        augment_color(img.astype(np.float32), np.random.default_rng(0))


def test_depth_augmentation_keeps_invalid_pixels() -> None:
    depth = np.full((50, 60), 800.0, np.float32)
    depth[:10] = 0
    out = augment_depth_megapose(depth, np.random.default_rng(1), p=1.0)
    assert out.dtype == np.float32 and out.shape == depth.shape
    assert np.all(out[:10] == 0)  # invalid stays invalid
    assert (out == 0).sum() > 10 * 60  # dropout removed pixels
    valid = out[10:][out[10:] > 0]
    assert 20.0 < np.abs(valid - 800).max() and abs(np.median(valid) - 800) < 10
    np.testing.assert_array_equal(augment_depth_megapose(depth, np.random.default_rng(1), p=0.0), depth)
    np.testing.assert_array_equal(
        augment_depth_megapose(depth, np.random.default_rng(7), p=1.0),
        augment_depth_megapose(depth, np.random.default_rng(7), p=1.0),
    )
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        augment_depth_megapose(np.zeros((3, 3, 1)), np.random.default_rng(0))


def test_box_jitter_ranges() -> None:
    rng = np.random.default_rng(0)
    boxes = np.array([jitter_boxes_xywh((100, 50, 40, 20), rng, 0.25, 0.25, same_scale=True, padding=1.5,
                                        integer=True)[0] for _ in range(500)])
    assert boxes.dtype.kind == "i"
    # size = int(w * s * 1.5), s in [0.75, 1.25]; centre shift within 0.25 * (w, h).
    assert boxes[:, 2].min() >= int(40 * 0.75 * 1.5) and boxes[:, 2].max() <= int(40 * 1.25 * 1.5)
    cx = boxes[:, 0] + boxes[:, 2] / 2
    assert np.all(np.abs(cx - 120) <= 0.25 * 40 + 1)
    assert boxes[:, 2].std() > 3
    with pytest.raises(ValueError, match="positive"):
        jitter_boxes_xywh((0, 0, 0, 5), rng, same_scale=True, padding=1.5, integer=True)
