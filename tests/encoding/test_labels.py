"""Code images and bit targets: the bit rule, the label PNG format, the real LM-O frame check and
the label cache."""

from __future__ import annotations

import numpy as np
import pytest

from hipose_bop.encoding.labels import (
    cache_code_labels,
    code_bits,
    code_image_to_rgba,
    code_label_path,
    codes_to_bits,
    load_code_label_png,
    render_code_image,
    rgba_to_code_image,
    save_code_label_png,
)


def test_codes_to_bits_known_answer() -> None:
    bits = codes_to_bits(np.array([0, 1, 1 << 15, 0xFFFF, 0b1010 << 12, -1]))
    assert bits.shape == (6, 16) and bits.dtype == np.uint8
    assert bits[0].sum() == 0 and bits[1].tolist() == [0] * 15 + [1]
    assert bits[2].tolist() == [1] + [0] * 15 and bits[3].sum() == 16
    assert bits[4, :4].tolist() == [1, 0, 1, 0]
    assert bits[5].sum() == 0  # background -> all zeros (the original's code 0)
    # bits reconstruct the code (MSB first), for batches of any shape and integer dtype
    codes = np.random.default_rng(0).integers(0, 1 << 16, size=(4, 5)).astype(np.int32)
    b = codes_to_bits(codes)
    assert b.shape == (4, 5, 16)
    assert np.array_equal((b.astype(np.int64) << np.arange(15, -1, -1)).sum(-1), codes)
    assert codes_to_bits(np.array([5]), n_bits=3).tolist() == [[1, 0, 1]]


def test_bits_bad_input() -> None:
    with pytest.raises(ValueError, match="integers"):
        codes_to_bits(np.array([1.0]))
    with pytest.raises(ValueError, match="fit"):
        codes_to_bits(np.array([1 << 16]))
    img = np.zeros((4, 4), np.int64)
    with pytest.raises(ValueError, match="outside"):
        code_bits(img, np.array([4]), np.array([0]))
    with pytest.raises(ValueError, match="same length"):
        code_bits(img, np.array([1, 2]), np.array([0]))


def test_code_bits_at_pixels() -> None:
    img = np.full((3, 4), -1, np.int64)
    img[1, 2] = 0b1100000000000001
    img[2, 3] = 0
    bits = code_bits(img, np.array([1, 2, 0]), np.array([2, 3, 0]))
    assert bits.shape == (3, 16)
    assert bits[0].tolist() == [1, 1] + [0] * 13 + [1] and bits[1].sum() == 0 and bits[2].sum() == 0


def test_label_png_round_trip(tmp_path) -> None:
    codes = np.random.default_rng(1).integers(-1, 1 << 16, size=(7, 9))
    codes[0, 0], codes[0, 1] = 0, -1
    rgba = code_image_to_rgba(codes)
    assert rgba.dtype == np.uint8 and rgba.shape == (7, 9, 4)
    assert rgba[0, 0].tolist() == [0, 0, 0, 255] and rgba[0, 1].tolist() == [0, 0, 0, 0]
    c = int(codes[3, 3])
    if c >= 0:
        assert rgba[3, 3, :3].tolist() == [c & 0xFF, (c >> 8) & 0xFF, 0]
    path = save_code_label_png(tmp_path / "a.png", codes)
    assert np.array_equal(load_code_label_png(path), codes)  # background and code 0 stay distinct
    # An original 3-channel label decodes with the original's rule (background reads as code 0).
    assert np.array_equal(rgba_to_code_image(rgba[..., :3]), np.maximum(codes, 0))
    with pytest.raises(ValueError, match="uint8"):
        rgba_to_code_image(np.zeros((2, 2, 2), np.uint8))


def _can_setup(lmo_dataset):
    cam = lmo_dataset.camera("test", 2, 3)
    gt = next(g for g in lmo_dataset.gt("test", 2, 3) if g.obj_id == 5)
    return cam, gt


def _code_to_depth_distance_mm(img, enc, gt, cam, depth_mm):
    """Distances (N,) between GT-transformed code points and back-projected depth at code pixels."""
    v, u = np.nonzero(img >= 0)
    p_cam = enc.code_points_mm[img[v, u]] @ np.asarray(gt.R).T + gt.t_mm
    z = depth_mm[v, u].astype(np.float64)
    K = cam.K
    # Pixel centres at +0.5, the renderer's sampling convention (docs/bop_rules.md §5.2).
    obs = np.stack([(u + 0.5 - K[0, 2]) * z / K[0, 0], (v + 0.5 - K[1, 2]) * z / K[1, 1], z], 1)
    ok = (z > 0) & np.isfinite(p_cam[:, 0])
    return np.linalg.norm(p_cam - obs, axis=1)[ok]


def test_real_lmo_frame_codes_match_depth(lmo_dataset, can_encoding) -> None:
    from hipose_bop.render import Renderer

    cam, gt = _can_setup(lmo_dataset)
    with Renderer(cam.width, cam.height) as renderer:
        img = render_code_image(renderer, can_encoding, gt.R, gt.t_mm, cam.K)
        assert img.shape == (cam.height, cam.width) and img.dtype == np.int64
        n_px = int((img >= 0).sum())
        assert 4000 < n_px < 4700  # the can's silhouette is 4,329 px (tests/fixtures/ORIGIN.md)
        assert np.isfinite(can_encoding.code_points_mm[img[img >= 0]]).all()  # rendered codes own faces
        dist = _code_to_depth_distance_mm(img, can_encoding, gt, cam, lmo_dataset.depth_mm("test", 2, 3))
        assert dist.size > 4000
        median = float(np.median(dist))
        assert median < 10.0  # ~7 mm: the GT pose's agreement with the real depth
        # The code points lie on the rendered surface itself to about a millimetre.
        renderer.add_object(5, lmo_dataset.load_model(5).vertices_mm, lmo_dataset.load_model(5).faces)
        rendered = renderer.render_depth(5, gt.R, gt.t_mm, cam.K)
        assert np.median(_code_to_depth_distance_mm(img, can_encoding, gt, cam, rendered)) < 1.5
        # Control: a 20 mm shift of the pose breaks the agreement with the real depth.
        shifted = render_code_image(renderer, can_encoding, gt.R, gt.t_mm + np.array([20.0, 0, 0]), cam.K)
        far = _code_to_depth_distance_mm(shifted, can_encoding, gt, cam, lmo_dataset.depth_mm("test", 2, 3))
        assert np.median(far) > median + 10.0
        # Per-point targets at the silhouette pixels reproduce the codes.
        rows, cols = np.nonzero(img >= 0)
        bits = code_bits(img, rows, cols)
        assert np.array_equal((bits.astype(np.int64) << np.arange(15, -1, -1)).sum(1), img[rows, cols])
    print(f"LM-O can code-point vs real depth: median {median:.2f} mm over {dist.size} px")


def test_cache_code_labels(lmo_copy, can_encoding) -> None:
    written = cache_code_labels(lmo_copy, "test", {5: can_encoding}, obj_ids=[5], progress=False)
    assert written == 1
    path = code_label_path(lmo_copy, "test", 2, 3, 1)  # obj 5 is GT instance 1 of image 3
    assert path.name == "000003_000001.png" and path.parent.name == "000002"
    labels = load_code_label_png(path)
    cam, gt = _can_setup(lmo_copy)
    from hipose_bop.render import Renderer

    with Renderer(cam.width, cam.height) as renderer:
        assert np.array_equal(labels, render_code_image(renderer, can_encoding, gt.R, gt.t_mm, cam.K))
    assert cache_code_labels(lmo_copy, "test", {5: can_encoding}, obj_ids=[5], progress=False) == 0
    assert cache_code_labels(lmo_copy, "test", {5: can_encoding}, obj_ids=[5], progress=False, force=True) == 1
    # Without an encoding file for an object, caching refuses (it would silently skip training data).
    with pytest.raises(ValueError, match="not found"):
        cache_code_labels(lmo_copy, "test", {}, obj_ids=[5], progress=False, force=True)


def test_renderer_reuploads_other_encoding(lmo_dataset, can_encoding) -> None:
    from hipose_bop.encoding import mesh_to_encoding
    from hipose_bop.render import Renderer

    cam, gt = _can_setup(lmo_dataset)
    mesh = lmo_dataset.load_model(5)
    coarse = mesh_to_encoding(mesh.vertices_mm, mesh.faces, n_bits=6, seed=0, obj_id=5)
    with Renderer(cam.width, cam.height) as renderer:
        fine = render_code_image(renderer, can_encoding, gt.R, gt.t_mm, cam.K)
        small = render_code_image(renderer, coarse, gt.R, gt.t_mm, cam.K)  # same obj id, other mesh
        assert fine.max() >= 1 << 6 and 0 <= small.max() < 1 << 6
        assert np.array_equal(fine >= 0, small >= 0)  # same surface, same silhouette
        with pytest.raises(ValueError, match="3, 3"):
            render_code_image(renderer, coarse, np.eye(2), gt.t_mm, cam.K)
