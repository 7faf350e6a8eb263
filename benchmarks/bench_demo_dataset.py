"""Build time of the embedded demo dataset (default preset unless told otherwise) and of its validation.

Prints a table and writes reports/bench_demo_dataset.json (atomically).
Usage: ``python -m benchmarks.bench_demo_dataset [--preset default] [--keep DIR]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
REPO = Path(__file__).resolve().parents[1]

from benchmarks.common import environment  # noqa: E402
from hipose_bop.data.io import atomic_write  # noqa: E402
from hipose_bop.synth import DemoConfig, generate_demo_dataset, validate_demo_dataset  # noqa: E402


def _folder_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="default")
    parser.add_argument("--keep", type=Path, default=None, help="build here instead of a temporary folder")
    parser.add_argument("--out", type=Path, default=REPO / "reports" / "bench_demo_dataset.json")
    args = parser.parse_args()
    config = DemoConfig.preset(args.preset)
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep if args.keep is not None else Path(tmp)
        t0 = time.perf_counter()
        out = generate_demo_dataset(root, config, progress=True)
        t_build = time.perf_counter() - t0
        t0 = time.perf_counter()
        problems = validate_demo_dataset(root, config.name)
        t_validate = time.perf_counter() - t0
        n_train = config.n_train_scenes * config.train_images_per_scene
        size = _folder_bytes(out)
    result = {
        "preset": args.preset, "train_images": n_train, "test_images": config.n_test_images,
        "objects": len(config.obj_ids), "build_s": round(t_build, 2), "validate_s": round(t_validate, 2),
        "s_per_image": round(t_build / max(n_train + config.n_test_images, 1), 3),
        "size_mb": round(size / 1e6, 2), "problems": len(problems),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
        "environment": environment(),
    }
    print("| preset | images (train+test) | build s | s/image | validate s | size MB | problems |")
    print("|---|---|---|---|---|---|---|")
    print(f"| {args.preset} | {n_train}+{config.n_test_images} | {t_build:.1f} | {result['s_per_image']} | "
          f"{t_validate:.1f} | {result['size_mb']} | {len(problems)} |")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(args.out) as handle:
        json.dump(result, handle, indent=1, sort_keys=True, allow_nan=False)
    return 0 if not problems else 1


if __name__ == "__main__":
    raise SystemExit(main())
