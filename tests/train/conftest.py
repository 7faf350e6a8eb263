"""Fixtures of the training tests: a tiny synthetic BOP training split written to a tmp dir.

The scene is analytic, so every label is exact: one sphere (obj 1, radius 40 mm) in front of a
tilted plane, seen by a pinhole camera. Depth comes from ray/sphere and ray/plane intersection,
``mask_visib`` is the sphere's pixels, and the GT code image gives every sphere pixel a 16-bit
code from its *model-frame* surface direction (8 bits of azimuth, 8 of elevation), so the code
of a surface point does not depend on the pose, as with HiPose's encoding. The sphere's colour
also follows the model-frame direction, so the RGB carries the code information.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from hipose_bop.data.io import save_depth_png_atomic, save_json_atomic, save_png_atomic
from hipose_bop.encoding.labels import save_code_label_png
from hipose_bop.geometry import random_rotations

RADIUS_MM = 40.0
W, H = 128, 96
K = np.array([[150.0, 0.0, 64.0], [0.0, 150.0, 48.0], [0.0, 0.0, 1.0]])


def render_sphere_frame(R: np.ndarray, t_mm: np.ndarray) -> dict[str, np.ndarray]:
    """Analytic RGB (H, W, 3) uint8, depth (H, W) mm, mask (H, W) bool, code (H, W) int64."""
    v, u = np.indices((H, W), dtype=np.float64)
    rays = np.stack([(u + 0.5 - K[0, 2]) / K[0, 0], (v + 0.5 - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    # Sphere: |s r - t| = R  ->  s^2 |r|^2 - 2 s r.t + |t|^2 - R^2 = 0.
    a = (rays**2).sum(-1)
    b = -2.0 * (rays @ t_mm)
    c = t_mm @ t_mm - RADIUS_MM**2
    disc = b * b - 4 * a * c
    hit = disc > 0
    s_sphere = np.where(hit, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), np.inf)
    # Background plane z = 700 + 0.3 x (mm): s = 700 / (1 - 0.3 r_x).
    s_plane = 700.0 / (1.0 - 0.3 * rays[..., 0])
    mask = hit & (s_sphere < s_plane)
    s = np.where(mask, s_sphere, s_plane)
    depth = (s * rays[..., 2]).astype(np.float32)
    points_c = rays * s[..., None]
    dirs_m = (points_c - t_mm) @ R / RADIUS_MM  # model-frame unit directions (R^T (x - t))
    az = (np.arctan2(dirs_m[..., 1], dirs_m[..., 0]) + np.pi) / (2 * np.pi)
    el = (np.clip(dirs_m[..., 2], -1, 1) + 1) / 2
    code = (np.minimum((az * 256).astype(np.int64), 255) << 8) | np.minimum((el * 256).astype(np.int64), 255)
    code = np.where(mask, code, 0)
    rgb = np.full((H, W, 3), 90, np.uint8)
    rgb[..., 1] = (40 + 60 * (u / W)).astype(np.uint8)
    colour = np.clip(127.5 * (dirs_m + 1.0), 0, 255).astype(np.uint8)
    rgb[mask] = colour[mask]
    return {"rgb": rgb, "depth_mm": depth, "mask": mask, "code": code}


def write_synthetic_bop(root: Path, n_images: int = 6, seed: int = 0) -> Path:
    """Write ``root/synth/train_pbr/000000`` with ``n_images`` frames; returns ``root``."""
    rng = np.random.default_rng(seed)
    ds = root / "synth"
    scene = ds / "train_pbr" / "000000"
    Rs = random_rotations(n_images, seed)
    cams, gts, infos = {}, {}, {}
    for im_id in range(n_images):
        t = np.array([rng.uniform(-30, 30), rng.uniform(-20, 20), rng.uniform(420, 520)])
        f = render_sphere_frame(Rs[im_id], t)
        save_png_atomic(scene / "rgb" / f"{im_id:06d}.png", f["rgb"])
        save_depth_png_atomic(scene / "depth" / f"{im_id:06d}.png", f["depth_mm"], 0.1)
        save_png_atomic(scene / "mask_visib" / f"{im_id:06d}_000000.png", f["mask"].astype(np.uint8) * 255)
        save_png_atomic(scene / "mask" / f"{im_id:06d}_000000.png", f["mask"].astype(np.uint8) * 255)
        # The encoding layer's RGBA label format (background = -1).
        save_code_label_png(
            ds / "train_pbr_GT" / "000000" / f"{im_id:06d}_000000.png", np.where(f["mask"], f["code"], -1)
        )
        ys, xs = np.nonzero(f["mask"])
        box = [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)]
        cams[str(im_id)] = {"cam_K": K.reshape(-1).tolist(), "depth_scale": 0.1}
        gts[str(im_id)] = [{"cam_R_m2c": Rs[im_id].reshape(-1).tolist(), "cam_t_m2c": t.tolist(), "obj_id": 1}]
        n = int(f["mask"].sum())
        infos[str(im_id)] = [
            {
                "bbox_obj": box,
                "bbox_visib": box,
                "px_count_all": n,
                "px_count_valid": n,
                "px_count_visib": n,
                "visib_fract": 1.0,
            }
        ]
    save_json_atomic(scene / "scene_camera.json", cams)
    save_json_atomic(scene / "scene_gt.json", gts)
    save_json_atomic(scene / "scene_gt_info.json", infos)
    save_json_atomic(
        ds / "models" / "models_info.json",
        {
            "1": {
                "diameter": 2 * RADIUS_MM,
                "min_x": -RADIUS_MM,
                "min_y": -RADIUS_MM,
                "min_z": -RADIUS_MM,
                "size_x": 2 * RADIUS_MM,
                "size_y": 2 * RADIUS_MM,
                "size_z": 2 * RADIUS_MM,
            }
        },
    )
    save_json_atomic(
        ds / "camera.json",
        {"cx": K[0, 2], "cy": K[1, 2], "fx": K[0, 0], "fy": K[1, 1], "width": W, "height": H, "depth_scale": 0.1},
    )
    return root


@pytest.fixture(scope="session")
def synth_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """BOP datasets root with the synthetic dataset ``synth`` (6 training images)."""
    return write_synthetic_bop(tmp_path_factory.mktemp("bop"))


@pytest.fixture(autouse=True)
def _one_torch_thread() -> Iterator[None]:
    """The tests run many tiny ops on a shared 2-core machine: one intra-op thread avoids the
    oversubscription stalls of two (restored afterwards)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
