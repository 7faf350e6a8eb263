"""Full-size HiPose network throughput on a GPU (issue #6 "Speed"; one prepared device run).

For each preset (default `convnext_base`, `convnext_large`; 256x256 crops, 2730 points):
* inference latency per crop at batch 1 and 32 (eval, inference_mode), in fp32 and with AMP;
* training samples/s at batch 32 with AMP (forward + BCE-with-logits + backward + Adam);
* neighbour-index construction per crop on the device (`build_point_indices`, torch backend);
* peak device memory of each phase.

Every phase is isolated (an out-of-memory error is recorded and the run goes on). The JSON goes to
``--out`` (atomic write). Smoke check on a CPU-only machine::

    .venv/bin/python -m benchmarks.gpu_model_throughput --device cpu --quick --out /tmp/gpu_smoke.json

GPU run (the lead, on a lent machine)::

    python -m benchmarks.gpu_model_throughput --device cuda --out reports/gpu_model_throughput.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import torch  # noqa: E402

from benchmarks.common import environment  # noqa: E402
from hipose_bop.model import build_network, build_point_indices, count_parameters, synthetic_inputs  # noqa: E402


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _timed(fn: Callable[[], Any], device: torch.device, iters: int, warmup: int) -> dict[str, float]:
    for _ in range(warmup):
        fn()
    _sync(device)
    times = []
    for _ in range(iters):
        start = time.perf_counter()
        fn()
        _sync(device)
        times.append((time.perf_counter() - start) * 1e3)
    return {"median_ms": statistics.median(times), "min_ms": min(times), "max_ms": max(times), "iters": iters}


def _reset_peak(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats(device)


def _peak_mb(device: torch.device) -> float | None:
    return torch.cuda.max_memory_allocated(device) / 2**20 if device.type == "cuda" else None


def _phase(name: str, results: dict[str, Any], fn: Callable[[], dict[str, Any]], device: torch.device) -> None:
    _reset_peak(device)
    try:
        out = fn()
        out["peak_mem_mb"] = _peak_mb(device)
        results[name] = out
    except torch.OutOfMemoryError as error:  # keep going: the other phases are still worth having
        results[name] = {"error": f"out of memory: {str(error).splitlines()[0]}"}
    except RuntimeError as error:
        results[name] = {"error": str(error).splitlines()[0]}
    finally:
        if device.type == "cuda":
            torch.cuda.empty_cache()
    print(f"  {name}: {results[name]}", flush=True)


def bench_preset(preset: str, args: argparse.Namespace, device: torch.device) -> dict[str, Any]:
    amp_dtype = torch.bfloat16 if args.amp_dtype == "bf16" else torch.float16
    torch.manual_seed(0)
    net = build_network(preset, crop_size=args.crop, n_points=args.n_points).to(device)
    cfg = net.config
    res: dict[str, Any] = {"preset": preset, "parameters": count_parameters(net), "crop": cfg.crop_size,
                           "n_points": cfg.n_points}
    inputs_cache: dict[int, dict[str, torch.Tensor]] = {}

    def inputs_for(bs: int) -> dict[str, torch.Tensor]:
        if bs not in inputs_cache:
            inputs_cache[bs] = synthetic_inputs(cfg, batch_size=bs, seed=bs, device=device)
        return inputs_cache[bs]

    for bs in args.batch_sizes:
        for amp in (False, True):
            def infer(bs: int = bs, amp: bool = amp) -> dict[str, Any]:
                net.eval()
                inputs = inputs_for(bs)
                with torch.inference_mode(), torch.autocast(device.type, dtype=amp_dtype, enabled=amp):
                    stats = _timed(lambda: net(inputs), device, args.iters, args.warmup)
                stats["per_crop_ms"] = stats["median_ms"] / bs
                stats["crops_per_s"] = 1e3 * bs / stats["median_ms"]
                return stats

            _phase(f"infer_bs{bs}_{'amp_' + args.amp_dtype if amp else 'fp32'}", res, infer, device)

    def train() -> dict[str, Any]:
        bs = args.train_batch
        net.train()
        inputs = inputs_for(bs)
        target = (torch.rand(bs, cfg.n_outputs, cfg.n_points, device=device) > 0.5).float()
        optimiser = torch.optim.Adam(net.parameters(), lr=1e-4)
        scaler = torch.amp.GradScaler(device.type, enabled=amp_dtype == torch.float16 and device.type == "cuda")

        def step() -> None:
            optimiser.zero_grad(set_to_none=True)
            with torch.autocast(device.type, dtype=amp_dtype):
                logits = net(inputs)["logits"]
            loss = torch.nn.functional.binary_cross_entropy_with_logits(logits.float(), target)
            scaler.scale(loss).backward()
            scaler.step(optimiser)
            scaler.update()

        stats = _timed(step, device, args.iters, args.warmup)
        stats.update(batch=bs, samples_per_s=1e3 * bs / stats["median_ms"], amp_dtype=args.amp_dtype)
        return stats

    _phase(f"train_bs{args.train_batch}_amp_{args.amp_dtype}", res, train, device)

    def indices() -> dict[str, Any]:
        bs = max(args.batch_sizes)
        gen = torch.Generator().manual_seed(0)
        xyz = (torch.rand(bs, cfg.crop_size, cfg.crop_size, 3, generator=gen) + torch.tensor([0.0, 0.0, 0.5]))
        choose = torch.stack([torch.randperm(cfg.crop_size**2, generator=gen)[: cfg.n_points] for _ in range(bs)])
        xyz, choose = xyz.to(device), choose.to(device)
        stats = _timed(lambda: build_point_indices(xyz, choose, cfg, backend="torch"), device, args.iters,
                       args.warmup)
        stats.update(batch=bs, per_crop_ms=stats["median_ms"] / bs)
        return stats

    _phase("index_build_torch", res, indices, device)
    return res


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cuda", help="cuda, cuda:N or cpu")
    parser.add_argument("--quick", action="store_true", help="tiny shapes and few iterations (smoke check)")
    parser.add_argument("--out", type=Path, default=REPO / "reports" / "gpu_model_throughput.json")
    parser.add_argument("--presets", nargs="+", default=["convnext_base", "convnext_large"])
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 32])
    parser.add_argument("--train-batch", type=int, default=32)
    parser.add_argument("--iters", type=int, default=20)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--amp-dtype", choices=["bf16", "fp16"], default="bf16")
    parser.add_argument("--crop", type=int, default=256)
    parser.add_argument("--n-points", type=int, default=2730)
    args = parser.parse_args(argv)
    if args.quick:
        args.batch_sizes, args.train_batch, args.iters, args.warmup = [1, 2], 2, 2, 1
        args.crop, args.n_points = 64, 1024
    device = torch.device(args.device)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            print("CUDA is not available; use --device cpu --quick for a smoke check", file=sys.stderr)
            return 2
        torch.backends.cudnn.benchmark = True
        torch.backends.cuda.matmul.allow_tf32 = True
        torch.backends.cudnn.allow_tf32 = True

    report: dict[str, Any] = {
        "benchmark": "gpu_model_throughput",
        "device": torch.cuda.get_device_name(device) if device.type == "cuda" else platform.processor() or "cpu",
        "torch": torch.__version__,
        "cuda": torch.version.cuda,
        "environment": environment(),
        "settings": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "results": [],
    }
    for preset in args.presets:
        print(f"{preset}:", flush=True)
        report["results"].append(bench_preset(preset, args, device))

    print(f"\n{'preset':<16}{'phase':<26}{'median ms':>12}{'per crop ms':>13}{'samples/s':>12}{'peak MB':>10}")
    for res in report["results"]:
        for phase, stats in res.items():
            if not isinstance(stats, dict):
                continue
            if "error" in stats:
                print(f"{res['preset']:<16}{phase:<26}  {stats['error']}")
                continue
            rate = stats.get("samples_per_s", stats.get("crops_per_s", float("nan")))
            peak = stats["peak_mem_mb"] if stats["peak_mem_mb"] is not None else float("nan")
            print(f"{res['preset']:<16}{phase:<26}{stats['median_ms']:>12.2f}"
                  f"{stats.get('per_crop_ms', float('nan')):>13.2f}{rate:>12.1f}{peak:>10.0f}")

    from hipose_bop.data.io import atomic_write

    with atomic_write(args.out) as handle:
        json.dump(report, handle, indent=2, allow_nan=False)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
