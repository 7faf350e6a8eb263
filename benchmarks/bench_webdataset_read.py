"""Reading a BOP-webdataset split: our WebdatasetStore (member index + seek) vs the webdataset library.

A scene-wise split of ``--images`` 640x480 images (rgb JPEG, 16-bit depth PNG, two instances with
masks, scene JSONs; seeded) is generated in a temporary folder and converted with
``hipose_bop.data.convert_layout`` (scene-wise -> imagewise -> webdataset, ``--maxcount`` images per
shard). Then every image and JSON of the split is read, best of ``--repeats`` runs (warm page cache):

- ``store, sorted`` / ``store, shuffled``: a fresh WebdatasetStore (its shard index built inside the
  timing), per image ``scene_json`` (camera, gt, gt_info), rgb, depth in mm and both masks, images
  visited in id order or in a random order (random access, as the evaluation reads targets);
- ``webdataset lib, sequential``: ``webdataset.WebDataset(shards, shardshuffle=False)`` iteration with the
  same decoding of every sample's bytes (the library's only access pattern), when it is importable;
- ``tarfile stream, sequential``: the standard library streaming each shard (``mode="r|"``), same decoding;
- the ``bytes only`` rows do the same reads without decoding (I/O and tar handling alone);
- ``eval subset``: camera + gt + depth of 10% of the images in random order: the store seeks to them,
  a sequential reader has to stream every shard to find them.

Prints a table and writes reports/bench_webdataset_read.json (atomically).
Usage: ``python -m benchmarks.bench_webdataset_read [--images 300] [--maxcount 100] [--repeats 3]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import random
import tarfile
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]

from benchmarks.common import environment  # noqa: E402
from hipose_bop.data.convert_layout import convert_split  # noqa: E402
from hipose_bop.data.io import atomic_write  # noqa: E402
from hipose_bop.data.stores import WebdatasetStore, decode_image_bytes, read_ref_bytes, rle_to_mask  # noqa: E402

try:
    import webdataset as wds
except ImportError:  # the package does not need it; the benchmark then times ours only
    wds = None

WIDTH, HEIGHT = 640, 480


def make_split(split: Path, n_images: int, images_per_scene: int, seed: int) -> None:
    """A PBR-like scene-wise split: rgb JPEG, depth PNG, 2 GT instances with masks per image."""
    import imageio.v2 as imageio

    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:HEIGHT, 0:WIDTH]
    for start in range(0, n_images, images_per_scene):
        scene = split / f"{start // images_per_scene + 1:06d}"
        for folder in ("rgb", "depth", "mask", "mask_visib"):
            (scene / folder).mkdir(parents=True, exist_ok=True)
        cams, gts, infos = {}, {}, {}
        for im_id in range(min(images_per_scene, n_images - start)):
            base = xx[..., None] // 3 + yy[..., None] // 2 + np.array([0, 70, 140]) + 13 * im_id
            rgb = ((base + rng.integers(0, 12, base.shape)) % 256).astype(np.uint8)
            depth = (800 + xx + yy // 2 + rng.integers(0, 20, xx.shape)).astype(np.uint16)
            imageio.imwrite(scene / "rgb" / f"{im_id:06d}.jpg", rgb, quality=95)
            imageio.imwrite(scene / "depth" / f"{im_id:06d}.png", depth)
            gt_list, info_list = [], []
            for gt_idx in range(2):
                x0, y0 = int(rng.integers(0, 400)), int(rng.integers(0, 300))
                mask = (xx >= x0) & (xx < x0 + 200) & (yy >= y0) & (yy < y0 + 150)
                visib = mask & ~((xx - x0 - 100) ** 2 + (yy - y0 - 75) ** 2 < 40 ** 2) if gt_idx else mask
                imageio.imwrite(scene / "mask" / f"{im_id:06d}_{gt_idx:06d}.png", mask.astype(np.uint8) * 255)
                imageio.imwrite(scene / "mask_visib" / f"{im_id:06d}_{gt_idx:06d}.png", visib.astype(np.uint8) * 255)
                gt_list.append({"cam_R_m2c": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                                "cam_t_m2c": [1.0, 2.0, 800.0], "obj_id": gt_idx + 1})
                info_list.append({"bbox_obj": [x0, y0, 199, 149], "bbox_visib": [x0, y0, 199, 149],
                                  "px_count_all": int(mask.sum()), "px_count_valid": int(mask.sum()),
                                  "px_count_visib": int(visib.sum()), "visib_fract": float(visib.sum() / mask.sum())})
            cams[str(im_id)] = {"cam_K": [572.4, 0.0, 325.3, 0.0, 573.6, 242.0, 0.0, 0.0, 1.0], "depth_scale": 0.1}
            gts[str(im_id)], infos[str(im_id)] = gt_list, info_list
        for name, content in (("scene_camera", cams), ("scene_gt", gts), ("scene_gt_info", infos)):
            (scene / f"{name}.json").write_text(json.dumps(content, allow_nan=False))


# ------------------------------------------------------------------------------------ the readers


def _decode_sample(fields: dict[str, bytes], key: str) -> int:
    """Decode one sample's members as the store does; returns the number of pixels decoded."""
    camera = json.loads(fields["camera.json"])
    json.loads(fields["gt.json"])
    json.loads(fields["gt_info.json"])
    rgb = decode_image_bytes(fields["rgb.jpg"], key, ".jpg")
    depth = decode_image_bytes(fields["depth.png"], key, ".png").astype(np.float32) * np.float32(camera["depth_scale"])
    pixels = rgb.shape[0] * rgb.shape[1] + depth.size
    for part in ("mask.json", "mask_visib.json"):
        for gt_idx, rle in json.loads(fields[part]).items():
            pixels += rle_to_mask(rle, key, gt_idx).size
    return pixels


def store_read(web: Path, order: str, decode: bool, subset: float = 1.0) -> int:
    store = WebdatasetStore(web)
    images = [(s, i) for s in store.scene_ids() for i in store.image_ids(s)]
    if order == "shuffled":
        random.Random(0).shuffle(images)
    images = images[: max(1, int(len(images) * subset))]
    total = 0
    for scene_id, im_id in images:
        camera = store.scene_json(scene_id, "scene_camera")[im_id]
        gt = store.scene_json(scene_id, "scene_gt")[im_id]
        depth_ref = store.find_image(scene_id, im_id, "depth", (".png",))
        if subset < 1.0:  # the evaluation's reads: camera, GT, depth
            total += store.read_depth(depth_ref, camera["depth_scale"]).size
            continue
        store.scene_json(scene_id, "scene_gt_info")
        rgb_ref = store.find_image(scene_id, im_id, "rgb", (".png", ".jpg"))
        if not decode:
            total += len(read_ref_bytes(rgb_ref)) + len(read_ref_bytes(depth_ref))
            for folder in ("mask", "mask_visib"):
                image = store._scene(scene_id)[im_id]
                ref = store._part_ref(image, folder, ".json")
                assert ref is not None
                total += len(read_ref_bytes(ref))
            continue
        rgb = store.read_image(rgb_ref)
        depth = store.read_depth(depth_ref, camera["depth_scale"])
        total += rgb.shape[0] * rgb.shape[1] + depth.size
        for gt_idx in range(len(gt)):
            total += store.mask(scene_id, im_id, gt_idx, "mask").size
            total += store.mask(scene_id, im_id, gt_idx, "mask_visib").size
    return total


def _tar_stream_samples(shards: list[Path]) -> Iterator[tuple[str, dict[str, bytes]]]:
    """Group the members of each shard, streamed in order, into samples (key, {field: bytes})."""
    for shard in shards:
        key, fields = None, {}
        with tarfile.open(shard, "r|") as tar:
            for member in tar:
                if not member.isfile():
                    continue
                handle = tar.extractfile(member)
                assert handle is not None
                k, _, field = member.name.partition(".")
                if k != key and key is not None:
                    yield key, fields
                    fields = {}
                key = k
                fields[field] = handle.read()
        if key is not None:
            yield key, fields


def _wds_samples(shards: list[Path]) -> Iterator[tuple[str, dict[str, bytes]]]:
    assert wds is not None
    for sample in wds.WebDataset([str(s) for s in shards], shardshuffle=False):
        yield sample["__key__"], {k: v for k, v in sample.items() if not k.startswith("__")}


def sequential_read(samples: Callable[[list[Path]], Iterator[tuple[str, dict[str, bytes]]]], web: Path,
                    decode: bool, subset: float = 1.0) -> int:
    shards = sorted(web.glob("shard-*.tar"))
    wanted = None
    if subset < 1.0:
        keys = sorted(json.loads((web / "key_to_shard.json").read_text()))
        random.Random(0).shuffle(keys)
        wanted = set(keys[: max(1, int(len(keys) * subset))])
    total = 0
    for key, fields in samples(shards):
        if wanted is not None:
            if key in wanted:
                camera = json.loads(fields["camera.json"])
                json.loads(fields["gt.json"])
                total += (decode_image_bytes(fields["depth.png"], key, ".png").astype(np.float32)
                          * np.float32(camera["depth_scale"])).size
            continue
        total += _decode_sample(fields, key) if decode else sum(len(v) for v in fields.values())
    return total


def _best(fn: Callable[[], int], repeats: int) -> tuple[float, int]:
    times, result = [], 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return min(times), result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, default=300)
    parser.add_argument("--images-per-scene", type=int, default=50)
    parser.add_argument("--maxcount", type=int, default=100, help="images per shard")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=REPO / "reports" / "bench_webdataset_read.json")
    args = parser.parse_args()
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        split = Path(tmp) / "train_pbr"
        t0 = time.perf_counter()
        make_split(split, args.images, args.images_per_scene, args.seed)
        t_make = time.perf_counter() - t0
        t0 = time.perf_counter()
        converted = convert_split(split, Path(tmp) / "train_pbr_web", "webdataset", max_images_per_shard=args.maxcount,
                                  progress=False)
        t_convert = time.perf_counter() - t0
        web = converted.path
        size = sum(p.stat().st_size for p in web.iterdir())
        cases: list[tuple[str, str, Callable[[], int]]] = [
            ("store, sorted", "all", lambda: store_read(web, "sorted", True)),
            ("store, shuffled", "all", lambda: store_read(web, "shuffled", True)),
            ("tarfile stream, sequential", "all", lambda: sequential_read(_tar_stream_samples, web, True)),
            ("store, shuffled, bytes only", "all", lambda: store_read(web, "shuffled", False)),
            ("tarfile stream, bytes only", "all", lambda: sequential_read(_tar_stream_samples, web, False)),
            ("store, eval subset (10%, shuffled)", "subset", lambda: store_read(web, "shuffled", True, 0.1)),
            ("tarfile stream, eval subset (10%)", "subset", lambda: sequential_read(_tar_stream_samples, web, True,
                                                                                      0.1)),
        ]
        if wds is not None:
            cases[3:3] = [("webdataset lib, sequential", "all", lambda: sequential_read(_wds_samples, web, True))]
            cases.insert(-2, ("webdataset lib, bytes only", "all", lambda: sequential_read(_wds_samples, web, False)))
            cases.append(("webdataset lib, eval subset (10%)", "subset",
                          lambda: sequential_read(_wds_samples, web, True, 0.1)))
        for name, scope, fn in cases:
            fn()  # warm the page cache and the imports
            seconds, _ = _best(fn, args.repeats)
            n = args.images if scope == "all" else max(1, int(args.images * 0.1))
            rows.append({"reader": name, "images": n, "seconds": round(seconds, 4),
                         "ms_per_image": round(1000 * seconds / n, 3), "images_per_s": round(n / seconds, 1)})
    result = {
        "images": args.images, "size": f"{WIDTH}x{HEIGHT}", "shards": converted.shards,
        "images_per_shard": args.maxcount, "split_mb": round(size / 1e6, 2), "make_split_s": round(t_make, 2),
        "convert_scenewise_to_webdataset_s": round(t_convert, 2), "repeats": args.repeats,
        "webdataset_version": getattr(wds, "__version__", None), "rows": rows,
        "note": None if wds is not None else "webdataset is not importable: only our readers were timed",
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
        "environment": environment(),
    }
    if wds is None:
        print("webdataset is not importable (pip install webdataset): timing our readers only")
    print(f"{args.images} images {WIDTH}x{HEIGHT}, {converted.shards} shards, {result['split_mb']} MB; best of "
          f"{args.repeats}")
    print("| reader | images | s | ms/image | images/s |")
    print("|---|---|---|---|---|")
    for row in rows:
        cells = (row["reader"], row["images"], row["seconds"], row["ms_per_image"], row["images_per_s"])
        print("| " + " | ".join(str(c) for c in cells) + " |")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(args.out) as handle:
        json.dump(result, handle, indent=1, sort_keys=True, allow_nan=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
