"""CPU benchmark of the HiPose network (issue #6 "Speed"): latency, training throughput, memory.

Measures, each in a fresh subprocess (so the peak RSS belongs to one configuration):
* forward latency per crop (batch 1, 256x256 crop, 2730 points, eval + inference_mode) for the
  `demo` and `convnext_base` presets;
* neighbour-index construction per crop (`build_point_indices`, done by the input pipeline), with
  the torch cdist/topk and the scipy KD-tree backends;
* `demo` training throughput, samples/s of forward + backward + Adam step on a fixed random batch of
  the real input shapes;
* peak resident memory (``resource.getrusage(RUSAGE_SELF).ru_maxrss``) of each subprocess.

Prints a table and writes ``reports/bench_model.json`` atomically. Usage::

    .venv/bin/python -m benchmarks.bench_model [--threads 1] [--repeats 5] [--train-batch 8] [--out PATH]

The machine load average is recorded: on a shared 2-core machine the numbers move a lot.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import resource
import statistics
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from benchmarks.common import environment  # noqa: E402


def _median_ms(fn: Any, repeats: int, warmup: int = 1) -> tuple[float, list[float]]:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times), times


def _job(
    kind: str, preset: str, crop: int, n_points: int, threads: int | None, repeats: int, train_batch: int,
    queue: Any,
) -> None:
    import torch

    from hipose_bop.model import build_network, build_point_indices, count_parameters, synthetic_inputs

    if threads:
        torch.set_num_threads(threads)
    torch.manual_seed(0)
    result: dict[str, Any] = {
        "kind": kind, "preset": preset, "crop": crop, "n_points": n_points,
        "threads": torch.get_num_threads(),
    }
    start = time.perf_counter()
    net = build_network(preset, crop_size=crop, n_points=n_points)
    result["build_s"] = time.perf_counter() - start
    result["parameters"] = count_parameters(net)
    cfg = net.config
    if kind == "forward":
        net.eval()
        inputs = synthetic_inputs(cfg, batch_size=1, seed=0)
        with torch.inference_mode():
            result["forward_ms_median"], result["forward_ms_all"] = _median_ms(lambda: net(inputs), repeats)
        # index building of one crop, from the xyz map the pipeline has
        xyz_map = torch.rand(cfg.crop_size, cfg.crop_size, 3) + torch.tensor([0.0, 0.0, 0.5])
        choose = torch.randperm(cfg.crop_size * cfg.crop_size)[: cfg.n_points]
        for backend in ("torch", "kdtree"):
            result[f"index_build_{backend}_ms_median"], _ = _median_ms(
                lambda b=backend: build_point_indices(xyz_map, choose, cfg, backend=b), repeats
            )
    elif kind == "train":
        net.train()
        inputs = synthetic_inputs(cfg, batch_size=train_batch, seed=0)
        target = (torch.rand(train_batch, cfg.n_outputs, cfg.n_points) > 0.5).float()
        optimiser = torch.optim.Adam(net.parameters(), lr=1e-4)
        losses: list[float] = []

        def step() -> None:
            optimiser.zero_grad(set_to_none=True)
            loss = torch.nn.functional.binary_cross_entropy_with_logits(net(inputs)["logits"], target)
            loss.backward()
            optimiser.step()
            losses.append(float(loss.detach()))

        median_ms, all_ms = _median_ms(step, repeats)
        result.update(
            train_batch=train_batch,
            step_ms_median=median_ms,
            step_ms_all=all_ms,
            samples_per_s=train_batch / (median_ms / 1e3),
            loss_first_last=[losses[0], losses[-1]],
        )
    result["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    queue.put(result)


def _run(kind: str, preset: str, args: argparse.Namespace, crop: int = 256, n_points: int = 2730) -> dict[str, Any]:
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    job_args = (kind, preset, crop, n_points, args.threads, args.repeats, args.train_batch, queue)
    proc = ctx.Process(target=_job, args=job_args)
    proc.start()
    while True:  # a crashed job must not hang the benchmark
        try:
            result = queue.get(timeout=5.0)
            break
        except Exception:  # queue.Empty
            if not proc.is_alive():
                raise RuntimeError(f"benchmark job {kind}/{preset}@{crop} died (exit code {proc.exitcode})") from None
    proc.join()
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--train-batch", type=int, default=8)
    parser.add_argument("--presets", nargs="+", default=["demo", "convnext_base"])
    parser.add_argument("--out", type=Path, default=REPO / "reports" / "bench_model.json")
    args = parser.parse_args(argv)

    rows = [_run("forward", preset, args) for preset in args.presets]
    rows.append(_run("train", "demo", args))
    # A cheaper demo setting: 128x128 crops with 1024 points (the fewest 4 RandLA levels with k=16
    # allow); the input pipeline sets crop_size / n_points.
    rows.append(_run("forward", "demo", args, crop=128, n_points=1024))
    rows.append(_run("train", "demo", args, crop=128, n_points=1024))
    report = {
        "benchmark": "bench_model",
        "machine": {
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "load_average_at_end": os.getloadavg(),
            "python": platform.python_version(),
        },
        "environment": environment(),
        "settings": {"repeats": args.repeats, "threads": args.threads, "train_batch": args.train_batch},
        "results": rows,
    }
    print(f"{'measure':<34}{'preset@crop':<20}{'value':>12}  unit      peak RSS MB  threads")
    for row in rows:
        tag = f"{row['preset']}@{row['crop']}"
        if row["kind"] == "forward":
            print(f"{'forward latency / crop (bs 1)':<34}{tag:<20}{row['forward_ms_median']:>12.1f}  ms     "
                  f"{row['peak_rss_mb']:>12.0f}  {row['threads']}")
            for backend in ("torch", "kdtree"):
                label = f"index build / crop ({backend})"
                print(f"{label:<34}{tag:<20}{row[f'index_build_{backend}_ms_median']:>12.1f}  ms")
        else:
            label = f"train fwd+bwd+Adam (bs {row['train_batch']})"
            print(f"{label:<34}{tag:<20}{row['samples_per_s']:>12.2f}  samples/s"
                  f"{row['peak_rss_mb']:>12.0f}  {row['threads']}")
    print(f"load average at end: {report['machine']['load_average_at_end']}")

    from hipose_bop.data.io import atomic_write

    with atomic_write(args.out) as handle:
        json.dump(report, handle, indent=2, allow_nan=False)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
