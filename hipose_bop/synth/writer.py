"""Embedded demo dataset generator: a small synthetic RGB-D dataset in exact BOP layout.

``generate_demo_dataset(datasets_root, DemoConfig.preset("default"))`` writes ``datasets_root/demo/`` with
``models/`` and ``models_eval/`` (PLY in mm + ``models_info.json``), a PBR-like ``train_pbr`` split
(jpg rgb) and a ``test`` split (png rgb) with 16-bit depth, ``scene_camera.json``, ``scene_gt.json``,
``scene_gt_info.json``, ``mask/`` and ``mask_visib/`` (computed by :mod:`hipose_bop.data.gt_info`
with δ = 15 mm as BOP does), ``test_targets_bop19.json``, ``camera.json``, ``dataset_info.json``
(objects with their origin and licence) and a README.

Scenes: the target objects (the real LM-O can and pybullet_data meshes, see
:mod:`hipose_bop.synth.objects`) and random non-target distractors rest in stable poses with a
random yaw on a procedurally textured table, without overlapping footprints; every image has its
own camera on a hemisphere around the table, lights, background and sensor noise (depth noise,
edge holes, blob holes, dropout; RGB noise). Every random draw comes from a generator seeded by
``(seed, split, scene[, image])``, so a configuration always gives byte-identical files.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from hipose_bop.atomic import swap_in_folder
from hipose_bop.data.bop import GtInstance
from hipose_bop.data.gt_info import compute_gt_info_for_image
from hipose_bop.data.io import atomic_write, save_jpg_atomic, save_json_atomic, save_png_atomic
from hipose_bop.deprecation import renamed_keywords
from hipose_bop.synth.config import DEMO_PRESETS, DemoConfig
from hipose_bop.synth.objects import (
    DEMO_OBJECTS,
    PYBULLET_ORIGIN,
    DemoModel,
    distractor_to_model,
    model_to_ply,
    model_to_procedural_texture,
    spec_to_model,
)
from hipose_bop.synth.scene import (
    Placeable,
    SceneItem,
    SceneLight,
    depth_to_noisy_depth,
    model_to_placeable,
    plane_to_mesh,
    rgb_to_noisy_rgb,
    rng_to_camera_w2c,
    rng_to_lights,
    rng_to_noise_texture,
    rng_to_scene_items,
)

__all__ = [
    "GENERATOR_ID",
    "GENERATOR_VERSION",
    "SPLITS",
    "generate_demo_dataset",
    "image_to_gt_info",
    "is_generated_demo",
    "visib_to_targets",
]

GENERATOR_VERSION = "1"
# The generator's name stamped into dataset_info.json and the README. It keeps the module path of
# its first home (hipose_bop.data.demo) on purpose: the stamp is how an earlier build is recognised
# (and replaced), and the files of a config stay byte-identical across the move to hipose_bop.synth.
GENERATOR_ID = "hipose_bop.data.demo"
SPLITS = ("train_pbr", "test")
_PLANE_ID = 1_000_000  # renderer ids: targets 1..N, distractors 10_000 + k, the table plane
_DISTRACTOR_ID0 = 10_000


def _config_to_models(config: DemoConfig) -> dict[int, DemoModel]:
    models = {obj_id: spec_to_model(obj_id, DEMO_OBJECTS[obj_id - 1]) for obj_id in config.obj_ids}
    if config.target_texture == "procedural":
        models = {obj_id: model_to_procedural_texture(m, DEMO_OBJECTS[obj_id - 1].symmetry,
                                                      seed=1000 * config.seed + obj_id,
                                                      max_edge_mm=config.texture_edge_mm)
                  for obj_id, m in models.items()}
    return models


def _config_to_distractors(config: DemoConfig) -> list[DemoModel]:
    if config.n_distractors[1] == 0:
        return []
    rng = np.random.default_rng([config.seed, 99])
    indices = np.sort(rng.choice(1000, size=config.distractor_pool, replace=False))
    extents = rng.uniform(*config.distractor_extent_mm, size=len(indices))
    colors = rng.integers(0, 256, size=(len(indices), 3)).astype(np.uint8)
    return [distractor_to_model(int(i), float(e), c) for i, e, c in zip(indices, extents, colors)]


def _write_models(out: Path, models: dict[int, DemoModel]) -> None:
    info = {obj_id: m.info.to_json() for obj_id, m in models.items()}
    for folder in ("models", "models_eval"):
        # The meshes are already small and fairly uniform, so models_eval holds the same meshes.
        for obj_id, model in models.items():
            model_to_ply(model, out / folder / f"obj_{obj_id:06d}.ply")
        save_json_atomic(out / folder / "models_info.json", info)


def _write_metadata(out: Path, config: DemoConfig, models: dict[int, DemoModel],
                    distractors: list[DemoModel]) -> None:
    K = config.K_matrix
    save_json_atomic(out / "camera.json", {
        "cx": K[0, 2], "cy": K[1, 2], "fx": K[0, 0], "fy": K[1, 1],
        "depth_scale": config.depth_scale, "width": config.width, "height": config.height,
    })
    objects = [
        {"obj_id": obj_id, "name": m.name, "origin": DEMO_OBJECTS[obj_id - 1].origin,
         "licence": DEMO_OBJECTS[obj_id - 1].licence, "diameter_mm": m.info.diameter_mm,
         "symmetry": DEMO_OBJECTS[obj_id - 1].symmetry}
        for obj_id, m in models.items()
    ]
    save_json_atomic(out / "dataset_info.json", {
        "name": config.name,
        "description": f"Synthetic RGB-D demo dataset generated by {GENERATOR_ID} (BOP layout).",
        "generator": f"{GENERATOR_ID} v{GENERATOR_VERSION}",
        "config": config.to_json(),
        "objects": objects,
        "distractors": [{"name": d.name, "origin": PYBULLET_ORIGIN + f"random_urdfs/{d.name[-3:]}/{d.name[-3:]}.obj",
                         "licence": "zlib (pybullet LICENSE)"} for d in distractors],
        "licence": "Images and annotations generated from the meshes listed; objects derived from BOP LM-O "
                   "data are CC BY-SA 4.0, so the dataset as a whole is CC BY-SA 4.0.",
        "splits": {"train_pbr": {"rgb": "jpg", "depth": "png uint16"}, "test": {"rgb": "png", "depth": "png uint16"}},
        "test_targets_min_visib_fract": config.min_visib_fract_target,
        "visib_delta_mm": config.visib_delta_mm,
    })
    rows = "\n".join(
        f"| {o['obj_id']} | {o['name']} | {o['diameter_mm']:.1f} | {o['symmetry']} | {o['origin']} | {o['licence']} |"
        for o in objects
    )
    text = (
        f"# {config.name}: synthetic RGB-D demo dataset (BOP layout)\n\n"
        f"Generated by `{GENERATOR_ID}.generate_demo_dataset` (deterministic for a seed); the full "
        "configuration is in `dataset_info.json`.\n\n"
        f"- train_pbr: {config.n_train_scenes} scenes x {config.train_images_per_scene} images (jpg rgb)\n"
        f"- test: {config.n_test_scenes} scenes x {config.test_images_per_scene} images (png rgb), "
        "targets in `test_targets_bop19.json`\n"
        f"- {config.width}x{config.height}, LM-O-like intrinsics, depth_scale {config.depth_scale} mm\n\n"
        "| obj_id | name | diameter (mm) | symmetry | origin | licence |\n|---|---|---|---|---|---|\n"
        f"{rows}\n\nDistractors (not targets): procedural meshes from pybullet_data/random_urdfs "
        "(pybullet wheel, zlib licence).\n\nLicence of the dataset: CC BY-SA 4.0 (it contains a derivative "
        "of the BOP LM-O can model).\n"
    )
    with atomic_write(out / "README.md") as handle:
        handle.write(text)


def _lights_to_camera(lights: Iterable[SceneLight], ambient: NDArray[np.float64],
                      R_w2c: NDArray[np.float64], t_w2c: NDArray[np.float64]) -> Any:
    from hipose_bop.render import DirectionalLight, Lighting, PointLight  # lazy: see generate_demo_dataset

    out: list[DirectionalLight | PointLight] = []
    for light in lights:
        color = _vec3(np.clip(light.rgb, 0, None))
        if light.kind == "directional":
            out.append(DirectionalLight(_vec3(R_w2c @ light.vector), color=color))
        else:
            out.append(PointLight(_vec3(R_w2c @ light.vector + t_w2c), color=color))
    return Lighting(ambient=_vec3(ambient), lights=tuple(out), specular=0.15, shininess=24.0)


def _vec3(values: NDArray[np.float64]) -> tuple[float, float, float]:
    x, y, z = (float(v) for v in values)
    return x, y, z


def _render_image(
    renderer: Any, items: list[SceneItem], R_w2c: NDArray[np.float64], t_w2c: NDArray[np.float64],
    K: NDArray[np.float64], lighting: Any, background: NDArray[np.uint8],
) -> tuple[NDArray[np.uint8], NDArray[np.float32], NDArray[np.int32]]:
    """Clean rgb (H, W, 3), depth (H, W) mm and instance index (H, W) (-1 = table/background).

    Objects and the table are rendered in two passes and merged by depth: the table reaches behind
    the camera, which would stretch a shared near/far range and cost z-buffer precision between
    objects; the renderer's depth is the interpolated camera Z, so the merge is exact.
    """
    instances = [(it.render_id, R_w2c @ it.R_w, R_w2c @ it.t_w_mm + t_w2c) for it in items]
    objs = renderer.render(instances, K, modes=("depth", "rgb", "instance"), lights=lighting)
    plane = renderer.render([(_PLANE_ID, R_w2c, t_w2c)], K, modes=("depth", "rgb"), lights=lighting)
    obj_front = (objs.depth_mm > 0) & ((plane.depth_mm <= 0) | (objs.depth_mm <= plane.depth_mm))
    depth = np.where(obj_front, objs.depth_mm, plane.depth_mm).astype(np.float32)
    rgb = np.where(obj_front[..., None], objs.rgb, np.where((plane.depth_mm > 0)[..., None], plane.rgb, background))
    instance = np.where(obj_front, objs.instance, -1).astype(np.int32)
    return rgb.astype(np.uint8), depth, instance


def image_to_gt_info(
    renderer: Any, gt: list[tuple[int, NDArray[np.float64], NDArray[np.float64]]], K: NDArray[np.float64],
    depth_mm: NDArray[np.float32], delta_mm: float,
) -> tuple[list[Any], list[NDArray[np.bool_]], list[NDArray[np.bool_]]]:
    """GT info, full masks and visible masks (H, W) bool of instances [(obj_id, R, t_mm), ...] via
    :func:`hipose_bop.data.gt_info.compute_gt_info_for_image` (objects already in ``renderer``)."""
    instances = [GtInstance(int(o), np.asarray(R, np.float64), np.asarray(t, np.float64)) for o, R, t in gt]
    h, w = depth_mm.shape
    results = compute_gt_info_for_image(renderer, None, instances, K, depth_mm, (w, h), delta_mm=delta_mm)
    done = [r for r in results if r is not None]
    if len(done) != len(results):
        raise ValueError("GT info: an instance's object is not loaded in the renderer")
    return [r.info for r in done], [r.mask for r in done], [r.mask_visib for r in done]


def _generate_split(
    out: Path, split: str, config: DemoConfig, renderer: Any, targets: list[Placeable],
    distractors: list[Placeable], progress: bool,
) -> dict[tuple[int, int], list[tuple[int, float]]]:
    """Write one split; returns {(scene_id, im_id): [(obj_id, visib_fract), ...]} for the targets."""
    split_index = SPLITS.index(split)
    n_scenes, n_images = ((config.n_train_scenes, config.train_images_per_scene) if split == "train_pbr"
                          else (config.n_test_scenes, config.test_images_per_scene))
    K = config.K_matrix
    ext = "jpg" if split == "train_pbr" else "png"
    visib: dict[tuple[int, int], list[tuple[int, float]]] = {}
    bar = tqdm(total=n_scenes * n_images, desc=f"demo {split}", disable=not progress, unit="im")
    plane_v, plane_f, plane_uv = plane_to_mesh(config.plane_size_mm, texture_repeats=1.0)
    for scene_id in range(n_scenes):
        scene_rng = np.random.default_rng([config.seed, split_index, scene_id])
        renderer.add_object(_PLANE_ID, plane_v, plane_f, uv=plane_uv,
                            texture=rng_to_noise_texture(scene_rng, config.texture_px),
                            normals=np.tile([0.0, 0.0, 1.0], (4, 1)))
        items = rng_to_scene_items(scene_rng, config, targets, distractors)
        targets_in_scene = [it for it in items if it.obj_id > 0]
        scene_dir = out / split / f"{scene_id:06d}"
        scene_camera: dict[int, Any] = {}
        scene_gt: dict[int, Any] = {}
        scene_gt_info: dict[int, Any] = {}
        for im_id in range(n_images):
            rng = np.random.default_rng([config.seed, split_index, scene_id, 1 + im_id])
            R_w2c, t_w2c = rng_to_camera_w2c(rng, config.camera_distance_mm, config.camera_elevation_deg,
                                             config.target_jitter_mm, config.camera_roll_deg)
            lights, ambient = rng_to_lights(rng)
            lighting = _lights_to_camera(lights, ambient, R_w2c, t_w2c)
            background = np.asarray(cv2.resize(rng_to_noise_texture(rng, 128), (config.width, config.height),
                                               interpolation=cv2.INTER_LINEAR), dtype=np.uint8)
            rgb, depth_clean, _ = _render_image(renderer, items, R_w2c, t_w2c, K, lighting, background)
            depth = depth_to_noisy_depth(depth_clean, rng, config.depth_noise)
            rgb = rgb_to_noisy_rgb(rgb, rng, config.rgb_noise_sigma)
            # GT info is computed on the depth exactly as it reads back from the PNG (BopDataset).
            raw = np.round(depth.astype(np.float64) / config.depth_scale).astype(np.uint16)
            depth_read = raw.astype(np.float32) * np.float32(config.depth_scale)
            gt = [(it.obj_id, R_w2c @ it.R_w, R_w2c @ it.t_w_mm + t_w2c) for it in targets_in_scene]
            infos, masks, masks_visib = image_to_gt_info(renderer, gt, K, depth_read, config.visib_delta_mm)

            name = f"{im_id:06d}"
            if ext == "jpg":
                save_jpg_atomic(scene_dir / "rgb" / f"{name}.jpg", rgb, quality=config.jpg_quality)
            else:
                save_png_atomic(scene_dir / "rgb" / f"{name}.png", rgb)
            save_png_atomic(scene_dir / "depth" / f"{name}.png", raw)
            for gt_idx, (m_all, m_vis) in enumerate(zip(masks, masks_visib)):
                save_png_atomic(scene_dir / "mask" / f"{name}_{gt_idx:06d}.png", m_all.astype(np.uint8) * 255)
                save_png_atomic(scene_dir / "mask_visib" / f"{name}_{gt_idx:06d}.png", m_vis.astype(np.uint8) * 255)
            scene_camera[im_id] = {
                "cam_K": [float(v) for v in K.reshape(-1)],
                "cam_R_w2c": [float(v) for v in R_w2c.reshape(-1)],
                "cam_t_w2c": [float(v) for v in t_w2c],
                "depth_scale": float(config.depth_scale),
            }
            scene_gt[im_id] = [
                {"cam_R_m2c": [float(v) for v in R.reshape(-1)], "cam_t_m2c": [float(v) for v in t],
                 "obj_id": int(obj_id)}
                for obj_id, R, t in gt
            ]
            scene_gt_info[im_id] = [info.to_json() for info in infos]
            visib[(scene_id, im_id)] = [(obj_id, float(info.visib_fract)) for (obj_id, _, _), info in zip(gt, infos)]
            bar.update(1)
        save_json_atomic(scene_dir / "scene_camera.json", scene_camera)
        save_json_atomic(scene_dir / "scene_gt.json", scene_gt)
        save_json_atomic(scene_dir / "scene_gt_info.json", scene_gt_info)
    bar.close()
    return visib


def visib_to_targets(
    visib: dict[tuple[int, int], list[tuple[int, float]]], min_visib_fract: float
) -> list[dict[str, int]]:
    """BOP'19 targets: one entry per (scene, image, object) with ``inst_count`` = number of that
    object's instances with visib_fract >= ``min_visib_fract``; sorted by scene, image, object."""
    targets: list[dict[str, int]] = []
    for (scene_id, im_id), rows in sorted(visib.items()):
        obj_ids = np.array([o for o, v in rows if v >= min_visib_fract], dtype=np.int64)
        ids, counts = np.unique(obj_ids, return_counts=True)
        targets.extend({"im_id": im_id, "inst_count": int(c), "obj_id": int(o), "scene_id": scene_id}
                       for o, c in zip(ids, counts))
    return targets


def is_generated_demo(folder: Path) -> bool:
    try:
        with open(folder / "dataset_info.json") as handle:
            return str(json.load(handle).get("generator", "")).startswith(GENERATOR_ID)
    except (OSError, ValueError, AttributeError):
        return False


@renamed_keywords(root="datasets_root")
def generate_demo_dataset(datasets_root: str | Path, config: DemoConfig | None = None, *,
                          progress: bool = True) -> Path:
    """Generate the demo dataset into ``datasets_root/<config.name>/`` (BOP layout) and return that folder.

    The output is a deterministic function of ``config`` (byte-identical JSON and images for the
    same config and seed). It is built in ``datasets_root/.<name>.partial`` and swapped in when complete, so
    an interrupted run never leaves a half-written dataset and a previous demo build (recognised by
    its ``dataset_info.json``) is replaced whole; any other existing folder is refused.
    """
    # Lazy: the render package loads torchvision, pyrender and OpenGL (EGL); reading a DemoConfig or
    # validating a dataset without re-rendering must not pay for that.
    from hipose_bop.render import Renderer

    config = DEMO_PRESETS["default"] if config is None else config
    if not isinstance(config, DemoConfig):
        raise ValueError(f"generate_demo_dataset: config must be a DemoConfig; got {type(config).__name__}")
    datasets_root = Path(datasets_root)
    final = datasets_root / config.name
    if final.exists() and not is_generated_demo(final):
        raise ValueError(f"{final}: exists and is not a generated demo dataset (no dataset_info.json with "
                         f"generator '{GENERATOR_ID}'); refusing to replace it")
    out = datasets_root / f".{config.name}.partial"
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    models = _config_to_models(config)
    distractor_models = _config_to_distractors(config)
    _write_models(out, models)
    _write_metadata(out, config, models, distractor_models)

    renderer = Renderer(config.width, config.height)
    try:
        targets = []
        for obj_id, m in models.items():
            renderer.add_object(obj_id, m.vertices_mm, m.faces, vertex_colors=m.colors, normals=m.normals)
            targets.append(model_to_placeable(m, obj_id, obj_id))
        distractors = []
        for k, m in enumerate(distractor_models):
            renderer.add_object(_DISTRACTOR_ID0 + k, m.vertices_mm, m.faces, vertex_colors=m.colors,
                                normals=m.normals)
            distractors.append(model_to_placeable(m, _DISTRACTOR_ID0 + k, 0))
        visib = {}
        for split in SPLITS:
            split_visib = _generate_split(out, split, config, renderer, targets, distractors, progress)
            if split == "test":
                visib = split_visib
        if config.n_test_scenes * config.test_images_per_scene > 0:
            save_json_atomic(out / "test_targets_bop19.json", visib_to_targets(visib, config.min_visib_fract_target))
    finally:
        renderer.close()
    return swap_in_folder(out, final, aside=datasets_root / f".{config.name}.old")
