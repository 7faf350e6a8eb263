"""``inspect``: what the toolkit knows of a dataset (its registry entry, or the facts it guessed for a
dataset the registry does not know) and what is on disk (splits, scenes, images, layout)."""

from __future__ import annotations

from typing import Any

from hipose_bop.data.bop import BopDataset
from hipose_bop.data.io import BopFormatError
from hipose_bop.dataset_registry import REGISTRY, DatasetEntry, known_dataset_names, parse_split_folder

__all__ = ["inspect_dataset", "registry_table_markdown"]


def _split_summary(ds: BopDataset, split: str) -> dict[str, Any] | None:
    try:
        scenes = ds.scene_ids(split)
    except BopFormatError:  # not a split (e.g. models/) or of no layout that can be told
        return None
    if not scenes:
        return None
    images, streams = 0, set()
    for scene_id in sorted(scenes):
        try:
            images += len(ds.image_ids(split, scene_id))
            stream = ds.eval_stream(split, scene_id)
        except BopFormatError:
            continue  # a scene the registry does not place, or without scene_camera: counted, not read
        if stream is not None:
            streams.add("/".join(stream))
    out: dict[str, Any] = {"layout": ds.layout(split), "scenes": len(scenes), "images": images}
    if streams:
        out["eval_streams"] = sorted(streams)
    return out


def inspect_dataset(ds: BopDataset) -> dict[str, Any]:
    """A JSON-ready summary of a dataset: registry facts (``guessed`` lists the facts that were not
    read from the registry or the files), the tasks it can be scored with, and its splits on disk."""
    entry = ds.entry
    summary: dict[str, Any] = {
        "dataset": ds.name,
        "display_name": entry.display_name,
        "path": str(ds.path),
        "in_registry": ds.name in known_dataset_names(),
        "obj_ids": list(entry.obj_ids),
        "symmetric_obj_ids": list(entry.symmetric_obj_ids),
        "test_split": entry.test_split,
        "test_image_size": list(ds.params.im_size),
        "sensors": [s.name for s in entry.sensors],
        "supported_error_types": list(entry.supported_error_types),
        "tasks": {"bop19": entry.bop19_refusal() or "yes", "bop24": "yes", "coco": "yes"},
        "vsd_delta_mm": entry.vsd_delta_mm,
        "bop24_max_estimates_per_image": entry.bop24_max_estimates_per_image,
    }
    if entry.guessed:
        summary["guessed"] = list(entry.guessed)
    splits = {}
    for split_dir in sorted(p for p in ds.path.iterdir() if p.is_dir()):
        info = _split_summary(ds, split_dir.name)
        if info is not None:
            splits[split_dir.name] = info
    summary["splits"] = splits
    return summary


def _ids(ids: tuple[int, ...]) -> str:
    """Compact id list: ``1..30``, ``1, 5, 6``."""
    if not ids:
        return "—"
    if len(ids) > 3 and tuple(range(ids[0], ids[-1] + 1)) == ids:
        return f"{ids[0]}..{ids[-1]}"
    return ", ".join(str(i) for i in ids)


def _layout(entry: DatasetEntry) -> str:
    if not entry.is_multi_sensor:
        return "classic"
    streams = (", ".join(f"{s.sensor}/{s.modality}" for s in entry.eval_streams) if entry.eval_streams
               else f"{entry.eval_sensor}/{entry.eval_modality}")
    kind = "per-stream (HOT3D)" if entry.flat_image_folders else "multi-sensor (BOP-Industrial)"
    return f"{kind}: sensors {', '.join(s.name for s in entry.sensors)}; evaluated on {streams}"


def registry_table_markdown() -> str:
    """The registry as the Markdown table of ``docs/datasets.md`` (one row per dataset; a test keeps the
    document equal to this)."""
    head = ("| dataset | name | objects | symmetric | test split | test image size (W×H) | layout | "
            "BOP'19 | BOP'24 cap | VSD δ (mm) |")
    rows = [head, "|" + "---|" * 10]
    for entry in REGISTRY.values():
        split, split_type = parse_split_folder(entry.test_split)
        scenes = entry.split_scene_ids(split, split_type) or (0,)
        sizes = sorted({entry.eval_im_size(split, split_type, s) for s in (scenes[0], scenes[-1])})
        size = ", ".join(f"{w}×{h}" for w, h in sizes)
        refusal = entry.bop19_refusal()
        bop19 = "yes" if refusal is None else ("refused: no VSD" if not entry.supports("vsd") else
                                               "refused: no VSD δ in the toolkit")
        rows.append(f"| `{entry.name}` | {entry.display_name} | {_ids(entry.obj_ids)} | "
                    f"{_ids(entry.symmetric_obj_ids)} | `{entry.test_split}` | {size} | {_layout(entry)} | {bop19} | "
                    f"{entry.bop24_max_estimates_per_image} | {entry.vsd_delta_mm if entry.vsd_delta_mm else '—'} |")
    return "\n".join(rows) + "\n"
