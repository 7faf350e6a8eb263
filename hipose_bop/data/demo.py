"""Embedded demo dataset generator: a small synthetic RGB-D dataset in exact BOP layout.

``generate_demo_dataset(root, DemoConfig.preset("default"))`` writes ``root/demo/`` with
``models/`` and ``models_eval/`` (PLY in mm + ``models_info.json``), a PBR-like ``train_pbr`` split
(jpg rgb) and a ``test`` split (png rgb) with 16-bit depth, ``scene_camera.json``, ``scene_gt.json``,
``scene_gt_info.json``, ``mask/`` and ``mask_visib/`` (computed by :mod:`hipose_bop.data.gt_info`
with δ = 15 mm as BOP does), ``test_targets_bop19.json``, ``camera.json``, ``dataset_info.json``
(objects with their origin and licence) and a README.

Scenes: the target objects (the real LM-O can and pybullet_data meshes, see
:mod:`hipose_bop.data.demo_objects`) and random non-target distractors rest in stable poses with a
random yaw on a procedurally textured table, without overlapping footprints; every image has its
own camera on a hemisphere around the table, lights, background and sensor noise (depth noise,
edge holes, blob holes, dropout; RGB noise). Every random draw comes from a generator seeded by
``(seed, split, scene[, image])``, so a configuration always gives byte-identical files.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from hipose_bop.data.demo_objects import (
    DEMO_OBJECTS,
    PYBULLET_ORIGIN,
    DemoModel,
    distractor_to_model,
    model_to_ply,
    model_to_stable_poses,
    symmetry_residual_mm,
    vertices_to_diameter_mm,
)
from hipose_bop.data.demo_scene import (
    DepthNoiseConfig,
    SceneLight,
    depth_to_noisy_depth,
    footprints_to_positions,
    plane_to_mesh,
    rgb_to_noisy_rgb,
    rng_to_camera_w2c,
    rng_to_lights,
    rng_to_noise_texture,
    yaw_to_matrix,
)
from hipose_bop.data.io import (
    atomic_write,
    save_jpg_atomic,
    save_json_atomic,
    save_png_atomic,
)

__all__ = [
    "DemoConfig",
    "PRESETS",
    "LMO_K",
    "generate_demo_dataset",
    "validate_demo_dataset",
    "visib_to_targets",
]

GENERATOR_VERSION = "1"
# LM/LM-O Kinect intrinsics (docs/bop_rules.md §9 / tests/data/lmo_real_frame scene_camera.json).
LMO_K: tuple[float, ...] = (572.4114, 0.0, 325.2611, 0.0, 573.57043, 242.04899, 0.0, 0.0, 1.0)
_SPLITS = ("train_pbr", "test")
_PLANE_ID = 1_000_000  # renderer ids: targets 1..N, distractors 10_000 + k, the table plane
_DISTRACTOR_ID0 = 10_000


@dataclass(frozen=True)
class DemoConfig:
    """Everything that defines a demo dataset (lengths in mm, angles in degrees).

    Ranges are (min, max) inclusive. ``obj_ids`` index :data:`DEMO_OBJECTS` from 1. Images are
    ``width`` × ``height`` with intrinsics ``K`` (row-major 9 numbers); depth PNGs store
    round(depth_mm / depth_scale).
    """

    name: str = "demo"
    seed: int = 0
    n_train_scenes: int = 3
    train_images_per_scene: int = 10
    n_test_scenes: int = 1
    test_images_per_scene: int = 12
    width: int = 640
    height: int = 480
    K: tuple[float, ...] = LMO_K
    obj_ids: tuple[int, ...] = tuple(range(1, len(DEMO_OBJECTS) + 1))
    instances_per_object: tuple[int, int] = (1, 1)
    n_distractors: tuple[int, int] = (3, 5)
    distractor_pool: int = 8
    distractor_extent_mm: tuple[float, float] = (50.0, 110.0)
    area_radius_mm: float = 170.0
    placement_margin_mm: float = 4.0
    camera_distance_mm: tuple[float, float] = (600.0, 1000.0)
    camera_elevation_deg: tuple[float, float] = (20.0, 75.0)
    camera_roll_deg: float = 10.0
    target_jitter_mm: float = 60.0
    plane_size_mm: float = 1600.0
    texture_px: int = 256
    depth_scale: float = 0.1
    depth_noise: DepthNoiseConfig = field(default_factory=DepthNoiseConfig)
    rgb_noise_sigma: float = 2.0
    jpg_quality: int = 95
    visib_delta_mm: float = 15.0
    min_visib_fract_target: float = 0.1
    # "procedural": targets subdivided to texture_edge_mm and painted with a smooth random colour
    # field (demo_objects.procedural_colors), so a network trained from scratch on 2 CPU cores can
    # tell surface regions apart; "original": the files' own colours (flat paint for most).
    target_texture: str = "procedural"
    texture_edge_mm: float = 5.0

    def __post_init__(self) -> None:
        def bad(field_name: str, expected: str) -> ValueError:
            return ValueError(f"DemoConfig.{field_name} = {getattr(self, field_name)!r}: expected {expected}")

        if not self.name or os.sep in self.name:
            raise bad("name", "a non-empty folder name")
        for name in ("n_train_scenes", "train_images_per_scene", "n_test_scenes", "test_images_per_scene"):
            if int(getattr(self, name)) < 0:
                raise bad(name, "an int >= 0")
        if self.n_train_scenes * self.train_images_per_scene + self.n_test_scenes * self.test_images_per_scene == 0:
            raise bad("n_train_scenes", "at least one image in some split")
        if self.width < 16 or self.height < 16:
            raise bad("width", "width and height >= 16")
        if len(self.K) != 9 or not np.all(np.isfinite(self.K)) or self.K[0] <= 0 or self.K[4] <= 0:
            raise bad("K", "9 finite numbers, row-major, fx and fy > 0")
        if not self.obj_ids or any(i < 1 or i > len(DEMO_OBJECTS) for i in self.obj_ids):
            raise bad("obj_ids", f"a non-empty tuple of ids in 1..{len(DEMO_OBJECTS)}")
        if len(set(self.obj_ids)) != len(self.obj_ids):
            raise bad("obj_ids", "distinct ids")
        for name in ("instances_per_object", "n_distractors", "distractor_extent_mm", "camera_distance_mm",
                     "camera_elevation_deg"):
            lo, hi = getattr(self, name)
            if lo > hi or lo < 0:
                raise bad(name, "(min, max) with 0 <= min <= max")
        if self.instances_per_object[1] < 1:
            raise bad("instances_per_object", "max >= 1")
        if self.camera_elevation_deg[1] >= 90:
            raise bad("camera_elevation_deg", "max < 90 (a camera straight above has no defined yaw)")
        if self.n_distractors[1] > 0 and not 1 <= self.distractor_pool <= 1000:
            raise bad("distractor_pool", "1..1000 pybullet random_urdfs meshes")
        if not 0 < self.depth_scale <= 10:
            raise bad("depth_scale", "0 < depth_scale <= 10 (mm per depth unit)")
        if self.depth_noise.max_range_mm / self.depth_scale > 65535:
            raise bad("depth_scale", "a scale that keeps depth_noise.max_range_mm inside uint16")
        if not 1 <= self.jpg_quality <= 100:
            raise bad("jpg_quality", "1..100")
        if not 0 <= self.min_visib_fract_target <= 1:
            raise bad("min_visib_fract_target", "a fraction in [0, 1]")
        if self.target_texture not in ("procedural", "original"):
            raise bad("target_texture", "'procedural' or 'original'")
        if not self.texture_edge_mm > 0:
            raise bad("texture_edge_mm", "a length > 0 (mm)")

    @property
    def K_matrix(self) -> NDArray[np.float64]:
        """Intrinsics (3, 3)."""
        return np.asarray(self.K, dtype=np.float64).reshape(3, 3)

    @property
    def n_test_images(self) -> int:
        return self.n_test_scenes * self.test_images_per_scene

    @classmethod
    def preset(cls, preset_name: str, /, **overrides: Any) -> DemoConfig:
        """A named size preset (see :data:`PRESETS`) with fields overridden by keyword."""
        if preset_name not in PRESETS:
            raise ValueError(f"unknown demo preset {preset_name!r}; expected one of {sorted(PRESETS)}")
        return dataclasses.replace(PRESETS[preset_name], **overrides)

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_mapping(cls, mapping: dict[str, Any], source: str = "config") -> DemoConfig:
        """Build from a plain mapping (YAML/JSON): an optional ``preset`` key picks the base preset
        (default "default"), every other key overrides a field; lists become tuples and
        ``depth_noise`` may be a mapping of :class:`DepthNoiseConfig` fields."""
        if not isinstance(mapping, dict):
            raise ValueError(f"{source}: expected a mapping of DemoConfig fields; got {type(mapping).__name__}")
        values = dict(mapping)
        base = str(values.pop("preset", "default"))
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ValueError(f"{source}: unknown DemoConfig field(s) {unknown}; expected some of {sorted(names)}")
        if isinstance(values.get("depth_noise"), dict):
            noise_names = {f.name for f in dataclasses.fields(DepthNoiseConfig)}
            bad = sorted(set(values["depth_noise"]) - noise_names)
            if bad:
                raise ValueError(
                    f"{source}: unknown depth_noise field(s) {bad}; expected some of {sorted(noise_names)}"
                )
            values["depth_noise"] = DepthNoiseConfig(**values["depth_noise"])
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
        return cls.preset(base, **values)

    @classmethod
    def from_yaml(cls, path: str | Path) -> DemoConfig:
        """Load a YAML file of DemoConfig fields (see ``hipose_bop/configs/demo_dataset_*.yaml``)."""
        import yaml

        path = Path(path)
        if not path.is_file():
            raise ValueError(f"{path}: demo dataset config file not found")
        from hipose_bop.data.io import read_text

        try:
            data = yaml.safe_load(read_text(path, "demo dataset config")) or {}
        except yaml.YAMLError as error:
            raise ValueError(f"{path}: not valid YAML ({' '.join(str(error).split())})") from None
        return cls.from_mapping(data, source=str(path))


PRESETS: dict[str, DemoConfig] = {
    # A few images per split: unit tests.
    "tiny": DemoConfig(n_train_scenes=1, train_images_per_scene=2, n_test_scenes=1, test_images_per_scene=2,
                       n_distractors=(1, 2), distractor_pool=2),
    # `make demo` and the integration tests: builds in well under 2 minutes on 2 cores.
    "default": DemoConfig(),
    # Small studies (training smoke runs, solver comparisons).
    "medium": DemoConfig(n_train_scenes=10, train_images_per_scene=50, n_test_scenes=2,
                         test_images_per_scene=50, instances_per_object=(1, 2), distractor_pool=50),
    # Larger studies: about 10k training images.
    "large": DemoConfig(n_train_scenes=50, train_images_per_scene=200, n_test_scenes=5,
                        test_images_per_scene=100, instances_per_object=(1, 2), distractor_pool=200),
}


# --------------------------------------------------------------------------------------------- models


@dataclass(frozen=True)
class _Placeable:
    """A mesh with its resting poses (P, 4, 4), their probabilities (P,) and, per pose, the xy
    convex hull (K, 2) mm of the rested mesh (its footprint on the table)."""

    render_id: int
    obj_id: int  # BOP id for targets, 0 for distractors
    stable_T: NDArray[np.float64]
    stable_p: NDArray[np.float64]
    footprints_mm: tuple[NDArray[np.float64], ...]


def _model_to_placeable(model: DemoModel, render_id: int, obj_id: int) -> _Placeable:
    from scipy.spatial import ConvexHull

    T, p = model_to_stable_poses(model)
    pts = np.einsum("pij,vj->pvi", T[:, :2, :3], model.vertices_mm) + T[:, None, :2, 3]
    hulls = tuple(xy[ConvexHull(xy).vertices] for xy in pts)
    return _Placeable(render_id, obj_id, T, p, hulls)


def _config_to_models(config: DemoConfig) -> dict[int, DemoModel]:
    from hipose_bop.data.demo_objects import model_to_procedural_texture, spec_to_model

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
        "description": "Synthetic RGB-D demo dataset generated by hipose_bop.data.demo (BOP layout).",
        "generator": f"hipose_bop.data.demo v{GENERATOR_VERSION}",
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
        "Generated by `hipose_bop.data.demo.generate_demo_dataset` (deterministic for a seed); the full "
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


# --------------------------------------------------------------------------------------------- scenes


@dataclass(frozen=True)
class _SceneItem:
    """One placed mesh: renderer id, BOP obj_id (0 = distractor), world pose R (3, 3), t (3,) mm."""

    render_id: int
    obj_id: int
    R_w: NDArray[np.float64]
    t_w_mm: NDArray[np.float64]


def _rng_to_scene_items(
    rng: np.random.Generator, config: DemoConfig, targets: list[_Placeable], distractors: list[_Placeable]
) -> list[_SceneItem]:
    chosen: list[_Placeable] = []
    for item in targets:
        chosen.extend([item] * int(rng.integers(config.instances_per_object[0], config.instances_per_object[1] + 1)))
    if distractors:
        n = int(rng.integers(config.n_distractors[0], config.n_distractors[1] + 1))
        chosen.extend(distractors[int(k)] for k in rng.integers(0, len(distractors), size=n))
    poses = [int(rng.choice(len(c.stable_p), p=c.stable_p)) for c in chosen]
    yaws = rng.uniform(0, 2 * np.pi, size=len(chosen))
    if not chosen:
        return []
    footprints = [c.footprints_mm[p] @ yaw_to_matrix(yaw)[:2, :2].T for c, p, yaw in zip(chosen, poses, yaws)]
    xy = footprints_to_positions(rng, footprints, config.area_radius_mm, margin_mm=config.placement_margin_mm)
    items = []
    for c, p, yaw, pos in zip(chosen, poses, yaws, xy):
        if np.isnan(pos[0]):
            continue  # no free spot on the table
        Rz = yaw_to_matrix(yaw)
        T = c.stable_T[p]
        items.append(_SceneItem(c.render_id, c.obj_id, Rz @ T[:3, :3], Rz @ T[:3, 3] + np.array([*pos, 0.0])))
    # Targets first, ordered by obj_id (stable), then distractors: scene_gt lists only targets.
    return sorted(items, key=lambda it: (it.obj_id == 0, it.obj_id))


def _lights_to_camera(lights: Iterable[SceneLight], ambient: NDArray[np.float64],
                      R_w2c: NDArray[np.float64], t_w2c: NDArray[np.float64]) -> Any:
    from hipose_bop.render import DirectionalLight, Lighting, PointLight

    out = []
    for light in lights:
        color = tuple(float(c) for c in np.clip(light.rgb, 0, None))
        if light.kind == "directional":
            out.append(DirectionalLight(tuple(float(v) for v in R_w2c @ light.vector), color=color))
        else:
            out.append(PointLight(tuple(float(v) for v in R_w2c @ light.vector + t_w2c), color=color))
    return Lighting(ambient=tuple(float(a) for a in ambient), lights=tuple(out), specular=0.15, shininess=24.0)


def _render_image(
    renderer: Any, items: list[_SceneItem], R_w2c: NDArray[np.float64], t_w2c: NDArray[np.float64],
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


def _image_to_gt_info(
    renderer: Any, gt: list[tuple[int, NDArray[np.float64], NDArray[np.float64]]], K: NDArray[np.float64],
    depth_mm: NDArray[np.float32], delta_mm: float,
) -> tuple[list[Any], list[NDArray[np.bool_]], list[NDArray[np.bool_]]]:
    """GT info, full masks and visible masks (H, W) bool of instances [(obj_id, R, t_mm), ...] via
    :func:`hipose_bop.data.gt_info.compute_gt_info_for_image` (objects already in ``renderer``)."""
    from hipose_bop.data.bop import GtInstance
    from hipose_bop.data.gt_info import compute_gt_info_for_image

    instances = [GtInstance(int(o), np.asarray(R, np.float64), np.asarray(t, np.float64)) for o, R, t in gt]
    h, w = depth_mm.shape
    results = compute_gt_info_for_image(renderer, None, instances, K, depth_mm, (w, h), delta_mm=delta_mm)
    if any(r is None for r in results):
        raise ValueError("GT info: an instance's object is not loaded in the renderer")
    return [r.info for r in results], [r.mask for r in results], [r.mask_visib for r in results]


def _generate_split(
    out: Path, split: str, config: DemoConfig, renderer: Any, targets: list[_Placeable],
    distractors: list[_Placeable], progress: bool,
) -> dict[tuple[int, int], list[tuple[int, float]]]:
    """Write one split; returns {(scene_id, im_id): [(obj_id, visib_fract), ...]} for the targets."""
    from tqdm import tqdm

    split_index = _SPLITS.index(split)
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
        items = _rng_to_scene_items(scene_rng, config, targets, distractors)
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
            background = cv2.resize(rng_to_noise_texture(rng, 128), (config.width, config.height),
                                    interpolation=cv2.INTER_LINEAR)
            rgb, depth_clean, _ = _render_image(renderer, items, R_w2c, t_w2c, K, lighting, background)
            depth = depth_to_noisy_depth(depth_clean, rng, config.depth_noise)
            rgb = rgb_to_noisy_rgb(rgb, rng, config.rgb_noise_sigma)
            # GT info is computed on the depth exactly as it reads back from the PNG (BopDataset).
            raw = np.round(depth.astype(np.float64) / config.depth_scale).astype(np.uint16)
            depth_read = raw.astype(np.float32) * np.float32(config.depth_scale)
            gt = [(it.obj_id, R_w2c @ it.R_w, R_w2c @ it.t_w_mm + t_w2c) for it in targets_in_scene]
            infos, masks, masks_visib = _image_to_gt_info(renderer, gt, K, depth_read, config.visib_delta_mm)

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
    targets = []
    for (scene_id, im_id), rows in sorted(visib.items()):
        obj_ids = np.array([o for o, v in rows if v >= min_visib_fract], dtype=np.int64)
        ids, counts = np.unique(obj_ids, return_counts=True)
        targets.extend({"im_id": im_id, "inst_count": int(c), "obj_id": int(o), "scene_id": scene_id}
                       for o, c in zip(ids, counts))
    return targets


def _is_generated_demo(folder: Path) -> bool:
    try:
        with open(folder / "dataset_info.json") as handle:
            return str(json.load(handle).get("generator", "")).startswith("hipose_bop.data.demo")
    except (OSError, ValueError, AttributeError):
        return False


def generate_demo_dataset(root: str | Path, config: DemoConfig | None = None, progress: bool = True) -> Path:
    """Generate the demo dataset into ``root/<config.name>/`` (BOP layout) and return that folder.

    The output is a deterministic function of ``config`` (byte-identical JSON and images for the
    same config and seed). It is built in ``root/.<name>.partial`` and swapped in when complete, so
    an interrupted run never leaves a half-written dataset and a previous demo build (recognised by
    its ``dataset_info.json``) is replaced whole; any other existing folder is refused.
    """
    import shutil

    from hipose_bop.render import Renderer

    config = PRESETS["default"] if config is None else config
    if not isinstance(config, DemoConfig):
        raise ValueError(f"generate_demo_dataset: config must be a DemoConfig; got {type(config).__name__}")
    root = Path(root)
    final = root / config.name
    if final.exists() and not _is_generated_demo(final):
        raise ValueError(f"{final}: exists and is not a generated demo dataset (no dataset_info.json with "
                         "generator 'hipose_bop.data.demo'); refusing to replace it")
    out = root / f".{config.name}.partial"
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
            targets.append(_model_to_placeable(m, obj_id, obj_id))
        distractors = []
        for k, m in enumerate(distractor_models):
            renderer.add_object(_DISTRACTOR_ID0 + k, m.vertices_mm, m.faces, vertex_colors=m.colors,
                                normals=m.normals)
            distractors.append(_model_to_placeable(m, _DISTRACTOR_ID0 + k, 0))
        visib = {}
        for split in _SPLITS:
            split_visib = _generate_split(out, split, config, renderer, targets, distractors, progress)
            if split == "test":
                visib = split_visib
        if config.n_test_scenes * config.test_images_per_scene > 0:
            save_json_atomic(out / "test_targets_bop19.json", visib_to_targets(visib, config.min_visib_fract_target))
    finally:
        renderer.close()
    old = root / f".{config.name}.old"
    if old.exists():
        shutil.rmtree(old)
    if final.exists():
        os.replace(final, old)
    os.replace(out, final)
    if old.exists():
        shutil.rmtree(old)
    return final


# ------------------------------------------------------------------------------------------ validation


def _dataset_location(root: str | Path, name: str) -> tuple[Path, str]:
    root = Path(root)
    if (root / "models_eval" / "models_info.json").is_file() and not (root / name).is_dir():
        return root.parent, root.name
    return root, name


def validate_demo_dataset(root: str | Path, name: str = "demo", recompute_gt_info: bool = True,
                          progress: bool = False) -> list[str]:
    """Read every file of a generated dataset back through :class:`BopDataset` and check it.

    ``root`` is the datasets root holding ``<name>/`` (or the dataset folder itself). Checks the
    models (diameter and box against the vertices, symmetries mapping the vertex set onto itself),
    every image's camera, GT, GT info, rgb, depth and masks (mask_visib pixel count =
    px_count_visib; mask within the image <= px_count_all), ``test_targets_bop19.json`` against
    the GT info, and with ``recompute_gt_info`` recomputes GT info and masks with the renderer.
    Returns a list of problems, empty when the dataset is valid.
    """
    from tqdm import tqdm

    from hipose_bop.data.bop import BopDataset
    from hipose_bop.data.io import load_json

    root, name = _dataset_location(root, name)
    problems: list[str] = []
    try:
        ds = BopDataset(root, name)
        info_eval = ds.models_info("eval")
        info_full = ds.models_info("full")
        meta = load_json(ds.path / "dataset_info.json")
    except (ValueError, OSError) as error:
        return [f"cannot open the dataset: {error}"]
    min_visib = float(meta.get("test_targets_min_visib_fract", 0.1))
    delta_mm = float(meta.get("visib_delta_mm", 15.0))
    if set(info_eval) != set(info_full):
        problems.append(f"models/ and models_eval/ list different objects: {sorted(info_full)} vs {sorted(info_eval)}")
    meshes = {}
    for obj_id, info in info_eval.items():
        try:
            mesh = ds.load_model(obj_id, "eval")
            ds.load_model(obj_id, "full")
        except (ValueError, OSError) as error:
            problems.append(f"obj {obj_id}: {error}")
            continue
        meshes[obj_id] = mesh
        v = mesh.vertices_mm
        diameter = vertices_to_diameter_mm(v)
        if abs(diameter - info.diameter_mm) > 1e-5 * max(diameter, 1.0):
            problems.append(f"obj {obj_id}: diameter {info.diameter_mm} != recomputed {diameter}")
        if not np.allclose(v.min(0), info.min_xyz_mm, atol=1e-5) or not np.allclose(
                v.max(0) - v.min(0), info.size_xyz_mm, atol=1e-5):
            problems.append(f"obj {obj_id}: min_xyz/size_xyz do not match the vertices")
        if not np.allclose(0.5 * (v.min(0) + v.max(0)), 0.0, atol=1e-3):
            problems.append(f"obj {obj_id}: model is not centred at its bbox centre")
        for k, S in enumerate(info.symmetries_discrete):
            residual = symmetry_residual_mm(v, S, mesh.faces)
            if residual > 1e-3 * info.diameter_mm:
                problems.append(f"obj {obj_id}: symmetries_discrete[{k}] moves vertices by {residual:.4f} mm")
    renderer = None
    if recompute_gt_info and meshes:
        from hipose_bop.render import Renderer

        W, H = ds.params.im_size
        renderer = Renderer(W, H)
        for obj_id, mesh in meshes.items():
            renderer.add_object(obj_id, mesh.vertices_mm, mesh.faces)
    try:
        counted: dict[tuple[int, int], dict[int, int]] = {}
        for split in _SPLITS:
            scene_ids = ds.scene_ids(split) if ds.split_path(split).is_dir() else []
            if not scene_ids:
                problems.append(f"split {split}: no scenes")
            jobs = [(s, i) for s in scene_ids for i in ds.image_ids(split, s)]
            for scene_id, im_id in tqdm(jobs, desc=f"validate {split}", disable=not progress):
                where = f"{split}/{scene_id:06d}/{im_id:06d}"
                try:
                    cam = ds.camera(split, scene_id, im_id)
                    gts = ds.gt(split, scene_id, im_id)
                    infos = ds.gt_info(split, scene_id, im_id)
                    rgb = ds.rgb(split, scene_id, im_id)
                    depth = ds.depth_mm(split, scene_id, im_id)
                    masks = [ds.mask(split, scene_id, im_id, k) for k in range(len(gts))]
                    masks_visib = [ds.mask(split, scene_id, im_id, k, visible=True) for k in range(len(gts))]
                except (ValueError, OSError) as error:
                    problems.append(f"{where}: {error}")
                    continue
                shape = (cam.height, cam.width)
                if rgb.shape != shape + (3,) or depth.shape != shape:
                    problems.append(f"{where}: rgb {rgb.shape} / depth {depth.shape} do not match camera {shape}")
                if len(infos) != len(gts):
                    problems.append(f"{where}: {len(gts)} GT instances but {len(infos)} GT-info records")
                    continue
                for k, (gt, info, m, mv) in enumerate(zip(gts, infos, masks, masks_visib)):
                    if gt.obj_id not in info_eval:
                        problems.append(f"{where} gt {k}: obj_id {gt.obj_id} has no model")
                    if int(mv.sum()) != info.px_count_visib or not np.all(m[mv]):
                        problems.append(f"{where} gt {k}: mask_visib disagrees with px_count_visib / mask")
                    if int(m.sum()) > info.px_count_all:
                        problems.append(f"{where} gt {k}: mask has more pixels than px_count_all")
                if renderer is not None:
                    gt_list = [(g.obj_id, g.R, g.t_mm) for g in gts if g.obj_id in meshes]
                    if len(gt_list) == len(gts):
                        new_infos, new_masks, new_vis = _image_to_gt_info(renderer, gt_list, cam.K, depth, delta_mm)
                        for k, (a, b) in enumerate(zip(infos, new_infos)):
                            if a.to_json() != b.to_json() and not _infos_close(a.to_json(), b.to_json()):
                                problems.append(f"{where} gt {k}: stored GT info {a.to_json()} != recomputed "
                                                f"{b.to_json()}")
                        for k, (m, mv, nm, nmv) in enumerate(zip(masks, masks_visib, new_masks, new_vis)):
                            if not (np.array_equal(m, nm) and np.array_equal(mv, nmv)):
                                problems.append(f"{where} gt {k}: stored masks differ from recomputed ones")
                if split == "test":
                    per_obj = counted.setdefault((scene_id, im_id), {})
                    for gt, info in zip(gts, infos):
                        if info.visib_fract >= min_visib:
                            per_obj[gt.obj_id] = per_obj.get(gt.obj_id, 0) + 1
        try:
            stored = {(t.scene_id, t.im_id, t.obj_id): t.inst_count for t in ds.targets_bop19()}
        except (ValueError, OSError) as error:
            problems.append(f"test_targets_bop19.json: {error}")
            stored = {}
        expected = {(s, i, o): c for (s, i), objs in counted.items() for o, c in objs.items()}
        if stored != expected:
            diff = sorted(set(stored.items()) ^ set(expected.items()))[:5]
            problems.append(f"test_targets_bop19.json disagrees with the GT info (first differences {diff})")
    finally:
        if renderer is not None:
            renderer.close()
    return problems


def _infos_close(a: dict[str, Any], b: dict[str, Any]) -> bool:
    return all(a[k] == b[k] for k in a if k != "visib_fract") and abs(a["visib_fract"] - b["visib_fract"]) < 1e-9

