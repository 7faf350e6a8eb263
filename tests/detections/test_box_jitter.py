"""The one box jitter (detections.jitter_boxes_xywh) reproduces both former implementations bit for bit."""

from __future__ import annotations

import numpy as np

from hipose_bop.detections import jitter_boxes_xywh


def _aug_bbox_before(box_xywh, rng, scale_range=0.25, shift_range=0.25, padding=1.5):  # noqa: ANN001, ANN202
    # model/augment.py jitter_box_xywh before the merge (the original HiPose aug_Bbox), verbatim.
    x, y, w, h = (float(v) for v in np.asarray(box_xywh, dtype=np.float64).reshape(4))
    cx, cy = x + w / 2.0, y + h / 2.0
    scale = 1.0 + scale_range * (2.0 * rng.random() - 1.0)
    shift = shift_range * (2.0 * rng.random(2) - 1.0)
    cx, cy = cx + w * shift[0], cy + h * shift[1]
    aw, ah = max(int(w * scale * padding), 1), max(int(h * scale * padding), 1)
    return int(cx - aw / 2.0), int(cy - ah / 2.0), aw, ah


def _dzi_before(boxes_xywh, seed, shift_frac=0.1, scale_frac=0.1):  # noqa: ANN001, ANN202
    # detections.py jitter_boxes_xywh before the merge, verbatim.
    boxes = np.asarray(boxes_xywh, dtype=np.float64).reshape(-1, 4)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    size = boxes[:, 2:]
    centre = boxes[:, :2] + size / 2 + rng.uniform(-shift_frac, shift_frac, size.shape) * size
    new_size = size * (1 + rng.uniform(-scale_frac, scale_frac, size.shape))
    return np.concatenate([centre - new_size / 2, new_size], axis=1)


def _random_boxes(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-50, 600, (n, 2))
    wh = np.where(rng.random((n, 2)) < 0.3, rng.integers(1, 200, (n, 2)).astype(float), rng.uniform(0.5, 300, (n, 2)))
    return np.concatenate([np.round(xy, int(rng.integers(0, 3))), wh], axis=1)


def test_training_jitter_matches_aug_bbox_bit_for_bit() -> None:
    boxes = _random_boxes(2000, 1)
    for scale, shift, padding in ((0.25, 0.25, 1.5), (0.1, 0.3, 1.0), (0.0, 0.0, 2.0)):
        rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
        before = [_aug_bbox_before(b, rng_a, scale, shift, padding) for b in boxes]
        after = [tuple(int(v) for v in jitter_boxes_xywh(b, rng_b, shift, scale, same_scale=True, padding=padding,
                                                          integer=True)[0]) for b in boxes]
        assert after == before
        assert rng_a.random() == rng_b.random()  # the same number of draws


def test_training_jitter_vectorised_equals_box_by_box() -> None:
    boxes = _random_boxes(300, 2)
    rng_a, rng_b = np.random.default_rng(9), np.random.default_rng(9)
    one_by_one = np.stack([jitter_boxes_xywh(b, rng_a, 0.25, 0.25, same_scale=True, padding=1.5, integer=True)[0]
                           for b in boxes])
    batch = jitter_boxes_xywh(boxes, rng_b, 0.25, 0.25, same_scale=True, padding=1.5, integer=True)
    np.testing.assert_array_equal(batch, one_by_one)


def test_gt_oracle_jitter_matches_dzi_bit_for_bit() -> None:
    boxes = _random_boxes(2000, 3)
    for seed, shift, scale in ((0, 0.1, 0.1), (7, 0.2, 0.0), (11, 0.0, 0.5)):
        expected = _dzi_before(boxes, seed, shift, scale)
        np.testing.assert_array_equal(jitter_boxes_xywh(boxes, seed, shift, scale), expected)
