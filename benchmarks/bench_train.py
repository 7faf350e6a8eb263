"""Benchmark of the HiPose input pipeline and training step (CPU by default).

Measures, on the real LM-O frame of tests/fixtures:
  - input pipeline per crop: crop + back-projection + normals + sampling (ms), and with all the
    network's neighbour indices (ms) at 256 px / 2730 points;
  - colour + depth augmentation of a full 640x480 frame (ms);
  - training throughput (samples/s) of one optimisation step for the `demo` training preset
    (its crop size / point count) and batch size, and peak RSS memory.
Prints a table and writes reports/bench_train.json.

    .venv/bin/python -m benchmarks.bench_train [--repeats 5] [--batch 8] [--preset demo]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time
from functools import partial
from pathlib import Path

import numpy as np
import torch

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from benchmarks.common import environment  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
BOX = [375.75, 226.625, 60.0, 89.875]


def _time_ms(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000.0 * float(np.median(times))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--batch", type=int, default=None, help="training batch (default: the preset's)")
    parser.add_argument("--preset", default="demo", help="training config preset for the step benchmark")
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--out", default=str(REPO / "reports" / "bench_train.json"))
    args = parser.parse_args()

    from hipose_bop.data import BopDataset
    from hipose_bop.model.augment import augment_color, augment_depth_megapose
    from hipose_bop.model.inputs import crop_inputs_to_network_dict, frame_to_crop_inputs
    from hipose_bop.model.loss import hipose_loss, split_head_output
    from hipose_bop.model.network import synthetic_inputs
    from hipose_bop.model.presets import NetworkConfig
    from hipose_bop.model.randla import build_point_indices
    from hipose_bop.train.config import load_config
    from hipose_bop.train.loop import build_model

    ds = BopDataset(REPO / "tests" / "fixtures" / "lmo_real_frame", "lmo")
    rgb, depth, K = ds.rgb("test", 2, 3), ds.depth_mm("test", 2, 3), ds.camera("test", 2, 3).K
    rng = np.random.default_rng(0)
    net_full = NetworkConfig.preset("convnext_base")
    results: dict[str, float | int | str] = {
        "torch_threads": torch.get_num_threads(),
        "cpu_count": os.cpu_count() or 0,
        "load_avg_1min": os.getloadavg()[0],
    }
    results["crop_inputs_ms"] = _time_ms(lambda: frame_to_crop_inputs(rgb, depth, K, BOX, rng), args.repeats)
    builder = partial(build_point_indices, config=net_full)
    results["crop_inputs_with_indices_ms"] = _time_ms(
        lambda: crop_inputs_to_network_dict(frame_to_crop_inputs(rgb, depth, K, BOX, rng), builder), args.repeats
    )
    results["color_aug_full_frame_ms"] = _time_ms(lambda: augment_color(rgb, rng, p=1.0), args.repeats)
    results["depth_aug_full_frame_ms"] = _time_ms(lambda: augment_depth_megapose(depth, rng, p=1.0), args.repeats)

    cfg = load_config(args.preset)
    if cfg.torch_threads is not None:
        torch.set_num_threads(cfg.torch_threads)  # as train() does
    results["train_torch_threads"] = torch.get_num_threads()
    batch_size = args.batch or cfg.schedule.batch_size
    torch.manual_seed(0)
    model, net_cfg = build_model(cfg, 1)
    model.train()
    inputs = synthetic_inputs(net_cfg, batch_size, seed=0)
    n = net_cfg.n_points
    gen = torch.Generator().manual_seed(0)
    mask_gt = (torch.rand(batch_size, 1, n, generator=gen) > 0.5).float()
    code_gt = (torch.rand(batch_size, 16, n, generator=gen) > 0.5).float()
    opt = torch.optim.Adam(model.parameters(), lr=cfg.optim.lr)

    def step() -> None:
        opt.zero_grad(set_to_none=True)
        mask, code = split_head_output(model(inputs))
        hipose_loss(mask, code, mask_gt, code_gt).total.backward()
        opt.step()

    step_ms = _time_ms(step, args.steps)
    results.update(
        {
            "train_preset": args.preset,
            "train_crop_size": net_cfg.crop_size,
            "train_n_points": n,
            "train_batch": batch_size,
            "train_step_ms": step_ms,
            "train_samples_per_s": batch_size / (step_ms / 1000.0),
            "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        }
    )
    width = max(len(k) for k in results)
    for key, value in results.items():
        print(f"{key:<{width}}  {value:.2f}" if isinstance(value, float) else f"{key:<{width}}  {value}")
    results["environment"] = environment()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(results, indent=2, allow_nan=False) + "\n")
    os.replace(tmp, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
