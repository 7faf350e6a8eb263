"""Untrusted inputs: peak memory of the readers on decompression bombs and on 10^6-record files.

Every case runs in a fresh Python process that imports the reader, notes its peak resident set (RSS)
after the imports, reads the file and reports its peak RSS (``VmHWM`` of ``/proc/self/status``; Linux's
``getrusage`` ru_maxrss would keep the parent's peak across exec), the time and the outcome (records
read, or the one-line refusal). The readers:

- ``detections``: ``hipose_bop.detections.load_detections`` (format auto: the HiPose dict or COCO list);
- ``coco``: the same with ``format="coco"``, the reader of ``evaluate-coco`` / ``compare-detections``;
- ``bounded_read``: ``hipose_bop.bounded_read.read_input_bytes``, the bounded reader of every untrusted file;
- ``csv``: ``hipose_bop.results.load_bop19_csv``;
- ``whole-file gzip (before)``: what the detection reader did before the bounded reader (gzip.decompress,
  UTF-8 decode, json.loads of the whole file), as a reference.

Inputs (seeded, in a temporary folder): a 1 GiB bomb (one gzip member of spaces inside valid JSON, about
1 MiB on disk) in both detection formats, the same bomb as 1024 gzip members, a 4 GiB sparse results CSV,
and ``--records`` (10^6) records as a dict JSON, a COCO ``.json.gz`` and a results CSV. The bombs must be
refused under 500 MB of peak RSS with the default cap (``HIPOSE_BOP_MAX_INPUT_MB`` unset: 256 MiB).

Prints a table and writes reports/bench_untrusted.json (atomically).
Usage: ``python -m benchmarks.bench_untrusted [--records 1000000] [--bomb-mib 1024]``.
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import platform
import random
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]

from benchmarks.common import environment  # noqa: E402
from hipose_bop.atomic import atomic_write  # noqa: E402
from hipose_bop.bounded_read import DEFAULT_MAX_INPUT_MB, MAX_INPUT_ENV  # noqa: E402
from hipose_bop.results import BOP19_HEADER  # noqa: E402

MIB = 1 << 20
BOMB_LIMIT_MB = 500

_CHILD = r"""
import json, sys, time
reader, path = sys.argv[1], sys.argv[2]
def rss_mb():  # VmHWM: this process's peak RSS (getrusage's ru_maxrss keeps the parent's across exec)
    with open("/proc/self/status") as status:
        return next(int(line.split()[1]) for line in status if line.startswith("VmHWM:")) / 1024
if reader in ("detections", "coco"):
    from hipose_bop.detections import load_detections
    read = lambda p: len(load_detections(p, format="auto" if reader == "detections" else "coco"))
elif reader == "bounded_read":
    from hipose_bop.bounded_read import read_input_bytes
    read = lambda p: len(read_input_bytes(p))
elif reader == "csv":
    from hipose_bop.results import load_bop19_csv
    read = lambda p: len(load_bop19_csv(p))
else:  # the whole-file reader the detection files had before the bounded reader
    import gzip
    def read(p):
        data = json.loads(gzip.decompress(open(p, "rb").read()).decode("utf-8"))
        return len(data)
import warnings
warnings.simplefilter("ignore")
base = rss_mb()
start = time.perf_counter()
try:
    n, outcome = read(path), "read"
except (ValueError, OSError, MemoryError) as error:
    n, outcome = None, f"{type(error).__name__}: {' '.join(str(error).split())}"
print(json.dumps({"records": n, "outcome": outcome, "seconds": time.perf_counter() - start,
                  "rss_after_imports_mb": base, "peak_rss_mb": rss_mb()}))
"""


def write_bomb(path: Path, head: bytes, tail: bytes, mib: int, members: int = 1) -> None:
    """``mib`` MiB of spaces between ``head`` and ``tail``, gzip level 9, in ``members`` gzip members."""
    block = b" " * MIB
    with open(path, "wb") as out:
        per_member = max(1, mib // members)
        written = 0
        for member in range(members):
            comp = zlib.compressobj(9, zlib.DEFLATED, 31)
            if member == 0:
                out.write(comp.compress(head))
            count = per_member if member < members - 1 else mib - written
            for _ in range(count):
                out.write(comp.compress(block))
            written += count
            if member == members - 1:
                out.write(comp.compress(tail))
            out.write(comp.flush())


def write_sparse_csv(path: Path, gib: int) -> None:
    with open(path, "wb") as out:
        out.write(BOP19_HEADER.encode() + b"\n")
        out.truncate(gib << 30)  # a hole: no disk used, read back as NUL bytes without a newline


def write_records(folder: Path, n: int, seed: int) -> dict[str, Path]:
    rng = random.Random(seed)
    per_image = 10
    paths = {"dict": folder / "dets_1e6.json", "coco": folder / "dets_1e6_coco.json.gz",
             "csv": folder / "res_lmo-test.csv"}
    boxes = [[round(rng.uniform(0, 600), 2), round(rng.uniform(0, 440), 2), round(rng.uniform(10, 200), 2),
              round(rng.uniform(10, 200), 2)] for _ in range(997)]
    with open(paths["dict"], "w") as out:
        out.write("{\n")
        for image in range(n // per_image):
            recs = [{"bbox_est": boxes[(image * per_image + k) % 997], "obj_id": 1 + k % 8,
                     "score": round(0.3 + 0.07 * k, 3), "time": 0.12} for k in range(per_image)]
            key = f'"{1 + image // 1000}/{image % 1000}": '
            out.write(("" if image == 0 else ",\n") + key + json.dumps(recs, allow_nan=False))
        out.write("\n}\n")
    with gzip.open(paths["coco"], "wt", compresslevel=6) as out:
        out.write("[\n")
        for i in range(n):
            image = i // per_image
            rec = {"bbox": boxes[i % 997], "category_id": 1 + i % 8, "image_id": image % 1000,
                   "scene_id": 1 + image // 1000, "score": round(0.3 + 0.07 * (i % per_image), 3), "time": 0.12}
            out.write(("" if i == 0 else ",\n") + json.dumps(rec, allow_nan=False))
        out.write("\n]\n")
    with open(paths["csv"], "w") as out:
        out.write(BOP19_HEADER + "\n")
        R = "0.36 0.48 -0.8 -0.8 0.6 0.0 0.48 0.64 0.6"  # a rotation
        for i in range(n):
            image = i // per_image
            out.write(f"{1 + image // 1000},{image % 1000},{1 + i % 8},{0.3 + 0.07 * (i % per_image):.3f},{R},"
                      f"{boxes[i % 997][0]} {boxes[i % 997][1]} 812.5,0.12\n")
    return paths


def run_case(reader: str, path: Path, timeout: float) -> dict[str, Any]:
    env = {k: v for k, v in os.environ.items() if k != MAX_INPUT_ENV}  # the default cap
    proc = subprocess.run([sys.executable, "-c", _CHILD, reader, str(path)], capture_output=True, text=True,
                          env=env, timeout=timeout, cwd=REPO)
    if proc.returncode != 0:
        return {"records": None, "outcome": f"exit {proc.returncode}: {proc.stderr.strip().splitlines()[-1:]}",
                "seconds": None, "rss_after_imports_mb": None, "peak_rss_mb": None}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--records", type=int, default=1_000_000)
    parser.add_argument("--bomb-mib", type=int, default=1024, help="decompressed size of the gzip bombs")
    parser.add_argument("--csv-gib", type=int, default=4, help="apparent size of the sparse CSV")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=900.0, help="seconds per case")
    parser.add_argument("--skip-reference", action="store_true",
                        help="do not run the whole-file reference reader (it takes ~2 GB on the bomb)")
    parser.add_argument("--out", type=Path, default=REPO / "reports" / "bench_untrusted.json")
    args = parser.parse_args()
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        t0 = time.perf_counter()
        bomb_coco, bomb_dict, bomb_members = (folder / "bomb_coco.json.gz", folder / "bomb_dict.json.gz",
                                              folder / "bomb_members.json.gz")
        write_bomb(bomb_coco, b"[", b"]", args.bomb_mib)
        write_bomb(bomb_dict, b'{"1/1": []', b"}", args.bomb_mib)
        write_bomb(bomb_members, b"[", b"]", args.bomb_mib, members=args.bomb_mib)
        sparse_csv = folder / "sparse_lmo-test.csv"
        write_sparse_csv(sparse_csv, args.csv_gib)
        records = write_records(folder, args.records, args.seed)
        t_make = time.perf_counter() - t0
        bomb = f"{args.bomb_mib} MiB gzip bomb"
        cases: list[tuple[str, str, str, Path]] = [
            ("bomb", f"{bomb}, COCO list", "coco", bomb_coco),
            ("bomb", f"{bomb}, HiPose dict", "detections", bomb_dict),
            ("bomb", f"{bomb}, {args.bomb_mib} gzip members", "coco", bomb_members),
            ("bomb", f"{bomb}, COCO list", "bounded_read", bomb_coco),
            ("bomb", f"{args.csv_gib} GiB sparse results CSV", "csv", sparse_csv),
            ("records", f"{args.records} records, HiPose dict .json", "detections", records["dict"]),
            ("records", f"{args.records} records, COCO .json.gz", "coco", records["coco"]),
            ("records", f"{args.records} rows, results CSV", "csv", records["csv"]),
        ]
        if not args.skip_reference:
            cases.append(("reference", f"{bomb}, COCO list", "whole-file gzip (before)", bomb_coco))
        for kind, name, reader, path in cases:
            result = run_case(reader, path, args.timeout)
            row: dict[str, Any] = {"kind": kind, "input": name, "reader": reader,
                                   "bytes_on_disk": path.stat().st_blocks * 512,
                   **{k: (round(v, 2) if isinstance(v, float) else v) for k, v in result.items()}}
            rows.append(row)
            print(f"{name} / {reader}: peak {row['peak_rss_mb']} MB, {row['seconds']} s, {str(row['outcome'])[:100]}",
                  flush=True)
    bombs = [r for r in rows if r["kind"] == "bomb"]
    ok = all(r["peak_rss_mb"] is not None and r["peak_rss_mb"] < BOMB_LIMIT_MB and r["outcome"] != "read"
             for r in bombs)
    result_doc = {
        "records": args.records, "bomb_mib": args.bomb_mib, "cap_mib": DEFAULT_MAX_INPUT_MB,
        "bomb_peak_rss_limit_mb": BOMB_LIMIT_MB, "bombs_refused_under_limit": ok,
        "make_inputs_s": round(t_make, 1), "rows": rows,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
        "environment": environment(),
    }
    print(f"\ncap {DEFAULT_MAX_INPUT_MB} MiB (default); every bomb refused under {BOMB_LIMIT_MB} MB peak RSS: {ok}")
    print("| input | reader | on disk MB | peak RSS MB | RSS after imports MB | s | outcome |")
    print("|---|---|---|---|---|---|---|")
    for row in rows:
        outcome = row["outcome"] if row["outcome"] == "read" else row["outcome"].split(":")[0] + ": refused"
        cells = (row["input"], row["reader"], round(row["bytes_on_disk"] / 1e6, 2), row["peak_rss_mb"],
                 row["rss_after_imports_mb"], row["seconds"],
                 f"{row['records']} records" if row["outcome"] == "read" else outcome)
        print("| " + " | ".join(str(c) for c in cells) + " |")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(args.out) as handle:
        json.dump(result_doc, handle, indent=1, sort_keys=True, allow_nan=False)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
