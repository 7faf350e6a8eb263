"""The demo generator's own checks of a generated dataset, on top of the general BOP checks.

:func:`validate_demo_dataset` runs :func:`hipose_bop.data.validate.validate_bop_dataset` (layout,
JSON fields, image sizes, ids, masks, targets) and then what only holds for a dataset this package
generated: the splits ``train_pbr`` and ``test`` hold the scenes and images the config stamped in
``dataset_info.json`` asks for; every model is centred at its box centre,
its ``models_info`` diameter and box match the stored float32 vertices, and its discrete symmetries
map the vertex set onto itself; ``test_targets_bop19.json`` equals the count of GT instances with
``visib_fract >=`` the threshold stamped in ``dataset_info.json``; and (``recompute_gt_info``) GT
info and masks re-rendered from the stored poses equal the stored ones.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from hipose_bop.data.bop import BopDataset, GtInfo, Mesh, ModelInfo, load_mesh_geometry
from hipose_bop.data.io import load_json
from hipose_bop.data.validate import dataset_location, validate_bop_dataset
from hipose_bop.synth.objects import symmetry_residual_mm, vertices_to_diameter_mm
from hipose_bop.synth.writer import SPLITS, image_to_gt_info

__all__ = ["validate_demo_dataset"]


def _model_problems(obj_id: int, mesh: Mesh, info: ModelInfo) -> list[str]:
    """The generator's model rules: diameter and box from the stored vertices, centred, exact symmetries."""
    problems = []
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
    return problems


def _infos_close(a: dict[str, Any], b: dict[str, Any]) -> bool:
    return all(a[k] == b[k] for k in a if k != "visib_fract") and abs(a["visib_fract"] - b["visib_fract"]) < 1e-9


def _recomputed_problems(renderer: Any, ds: BopDataset, split: str, scene_id: int, im_id: int,
                         infos: list[GtInfo], delta_mm: float) -> list[str]:
    """Stored GT info and masks against a re-render of the stored poses (objects in ``renderer``)."""
    where = f"{split}/{scene_id:06d}/{im_id:06d}"
    gts = ds.gt(split, scene_id, im_id)
    cam = ds.camera(split, scene_id, im_id)
    depth = ds.depth_mm(split, scene_id, im_id)
    masks = [ds.mask(split, scene_id, im_id, k) for k in range(len(gts))]
    masks_visib = [ds.mask(split, scene_id, im_id, k, visible=True) for k in range(len(gts))]
    new_infos, new_masks, new_vis = image_to_gt_info(renderer, [(g.obj_id, g.R, g.t_mm) for g in gts], cam.K,
                                                     depth, delta_mm)
    problems = []
    for k, (a, b) in enumerate(zip(infos, new_infos)):
        if a.to_json() != b.to_json() and not _infos_close(a.to_json(), b.to_json()):
            problems.append(f"{where} gt {k}: stored GT info {a.to_json()} != recomputed {b.to_json()}")
    for k, (m, mv, nm, nmv) in enumerate(zip(masks, masks_visib, new_masks, new_vis)):
        if not (np.array_equal(m, nm) and np.array_equal(mv, nmv)):
            problems.append(f"{where} gt {k}: stored masks differ from recomputed ones")
    return problems


def _split_size_problems(ds: BopDataset, split: str, scene_ids: list[int], config: Any) -> list[str]:
    """The split holds the scenes and images its stamped config asks for (both splits, when the
    stamp has no config)."""
    keys = ("n_train_scenes", "train_images_per_scene") if split == "train_pbr" else (
        "n_test_scenes", "test_images_per_scene")
    if not isinstance(config, dict) or not all(isinstance(config.get(k), int) for k in keys):
        return [] if scene_ids else [f"split {split}: no scenes"]
    n_scenes, n_images = (config[k] for k in keys)
    if n_scenes * n_images == 0:
        return [f"split {split}: scenes {scene_ids}; the config asks for none"] if scene_ids else []
    if not scene_ids:
        return [f"split {split}: no scenes"]
    if scene_ids != list(range(n_scenes)):
        return [f"split {split}: scenes {scene_ids}; the config asks for 0..{n_scenes - 1}"]
    try:
        counts = {s: len(ds.image_ids(split, s)) for s in scene_ids}
    except (ValueError, OSError):
        return []  # an unreadable scene_camera.json: reported by the general checks
    return [f"{split}/{s:06d}: {n} images; the config asks for {n_images}" for s, n in counts.items() if n != n_images]


def validate_demo_dataset(root: str | Path, name: str = "demo", *, recompute_gt_info: bool = True,
                          progress: bool = False) -> list[str]:
    """Every problem of a generated demo dataset: the general BOP checks plus the generator's own
    (module docstring). ``root`` is the datasets root holding ``<name>/`` (or the dataset folder
    itself). Returns a list of one-line problems, empty when the dataset is valid."""
    root, name = dataset_location(root, name)
    problems = validate_bop_dataset(root, name, progress=progress)
    if problems and problems[0].startswith("cannot open the dataset"):
        return problems
    ds = BopDataset(root, name)
    try:
        info_eval = ds.models_info("eval")
        meta = load_json(ds.path / "dataset_info.json")
    except (ValueError, OSError) as error:
        return problems + [f"cannot open the dataset: {error}"]
    min_visib = float(meta.get("test_targets_min_visib_fract", 0.1))
    delta_mm = float(meta.get("visib_delta_mm", 15.0))
    meshes = {}
    for obj_id, info in info_eval.items():
        try:
            meshes[obj_id] = load_mesh_geometry(ds.model_path(obj_id, "eval"))  # vertices and faces suffice
        except (ValueError, OSError):
            continue  # reported by the general checks
        problems += _model_problems(obj_id, meshes[obj_id], info)
    renderer = None
    if recompute_gt_info and meshes:
        from hipose_bop.render import Renderer  # lazy: torchvision, pyrender and OpenGL only when re-rendering

        W, H = ds.params.im_size
        renderer = Renderer(W, H)
        for obj_id, mesh in meshes.items():
            renderer.add_object(obj_id, mesh.vertices_mm, mesh.faces)
    try:
        counted: dict[tuple[int, int, int], int] = {}
        for split in SPLITS:
            scene_ids = ds.scene_ids(split) if ds.split_path(split).is_dir() else []
            problems += _split_size_problems(ds, split, scene_ids, meta.get("config"))
            if renderer is None and split != "test":
                continue  # only the test split's GT info is needed for the targets
            jobs = [(s, i) for s in scene_ids for i in ds.image_ids(split, s)]
            for scene_id, im_id in tqdm(jobs, desc=f"validate {split} (demo)", disable=not progress):
                try:
                    gts = ds.gt(split, scene_id, im_id)
                    infos = ds.gt_info(split, scene_id, im_id)
                    if len(infos) != len(gts) or any(g.obj_id not in meshes for g in gts):
                        continue  # reported by the general checks
                    if renderer is not None:
                        problems += _recomputed_problems(renderer, ds, split, scene_id, im_id, infos, delta_mm)
                except (ValueError, OSError):
                    continue  # reported by the general checks
                if split == "test":
                    for gt, gt_info in zip(gts, infos):
                        if gt_info.visib_fract >= min_visib:
                            key = (scene_id, im_id, gt.obj_id)
                            counted[key] = counted.get(key, 0) + 1
        try:
            stored = {(t.scene_id, t.im_id, t.obj_id): t.inst_count for t in ds.targets_bop19()}
        except (ValueError, OSError) as error:
            problems.append(f"test_targets_bop19.json: {error}")
            stored = {}
        if stored != counted:
            diff = sorted(set(stored.items()) ^ set(counted.items()))[:5]
            problems.append(f"test_targets_bop19.json disagrees with the GT info (first differences {diff})")
    finally:
        if renderer is not None:
            renderer.close()
    return problems
