"""The code-level figure and its camera helper."""

from __future__ import annotations

import numpy as np
import pytest

from hipose_bop.encoding import mesh_to_encoding
from hipose_bop.encoding.figure import look_at_pose, plot_code_levels


def test_look_at_pose_centres_the_object() -> None:
    centre = np.array([10.0, -5.0, 3.0])
    R, t = look_at_pose(centre, (1.0, -1.0, 0.5), 500.0)
    assert np.allclose(R @ R.T, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
    assert np.allclose(R @ centre + t, [0, 0, 500.0])  # straight ahead, 500 mm away
    top = R @ (centre + [0, 0, 50.0]) + t
    assert top[1] < 0  # model +z (up) appears upwards in the image (OpenCV y down)


def test_plot_code_levels(lmo_dataset, tmp_path) -> None:
    mesh = lmo_dataset.load_model(5)
    enc = mesh_to_encoding(mesh.vertices_mm, mesh.faces, n_bits=8, seed=0, obj_id=5)
    path = plot_code_levels(enc, (1, 4, 8), tmp_path / "fig" / "codes.png", size_px=160)
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    import imageio.v2 as imageio

    img = np.asarray(imageio.imread(path))
    assert img.shape[1] > img.shape[0]  # one column per level
    assert np.unique(img.reshape(-1, img.shape[-1]), axis=0).shape[0] > 50  # coloured, not blank
    with pytest.raises(ValueError, match="levels"):
        plot_code_levels(enc, (0, 9), tmp_path / "bad.png")
