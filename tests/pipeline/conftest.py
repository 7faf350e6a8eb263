"""Helpers of the pipeline tests: a checkpoint of an untrained network in the training format, and
a copy of the real LM-O frame with a second image (for sharding)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import torch


def write_untrained_checkpoint(path: Path, obj_ids: list[int], backbone_weights: Path | None = None,
                               seed: int = 0) -> Path:
    """A ``model_final.pt`` exactly as :func:`hipose_bop.train.train` writes it, for the demo network
    with its initial weights (backbone from ``backbone_weights`` when given). Its poses mean nothing:
    it serves tests of the file formats and of the run machinery."""
    from hipose_bop.data.io import atomic_write
    from hipose_bop.train import load_config
    from hipose_bop.train.loop import build_model

    overrides = [f"dataset.obj_ids={obj_ids}"]
    if backbone_weights is not None:
        overrides.append(f"model.backbone_weights={backbone_weights}")
    config = load_config("demo", overrides)
    torch.manual_seed(seed)
    model, net_config = build_model(config, len(obj_ids))
    meta = {"config": config.to_dict(), "net_config": net_config.to_dict(), "obj_ids": obj_ids,
            "n_objects": len(obj_ids), "backbone_weights": model.backbone_weights_info.to_dict(),
            "selection": "last"}
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path, "wb") as handle:
        torch.save({"model_state_dict": model.state_dict(), "step": 0, "meta": meta}, handle)
    return path


def copy_lmo_frame(source_root: Path, target_root: Path, extra_im_ids: tuple[int, ...] = ()) -> Path:
    """Copy the real LM-O frame dataset; each extra image id repeats image 3 (same pixels, camera, GT)."""
    shutil.copytree(source_root, target_root)
    scene = target_root / "lmo" / "test" / "000002"
    for name in ("scene_camera.json", "scene_gt.json"):
        data = json.loads((scene / name).read_text())
        for im_id in extra_im_ids:
            data[str(im_id)] = data["3"]
        (scene / name).write_text(json.dumps(data))
    for folder in ("rgb", "depth"):
        for im_id in extra_im_ids:
            shutil.copy(scene / folder / "000003.png", scene / folder / f"{im_id:06d}.png")
    return target_root
