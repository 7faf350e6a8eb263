"""Sharding a run's images across torchrun ranks: the per-image files and the CSV do not depend on
the number of ranks. Fast: two ranks emulated by two threads on the real LM-O frame; slow: a real
2-process ``torchrun`` (gloo, CPU) run against a single-process run on demo data."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from hipose_bop.pipeline.shard import DistInfo, rank_device, shard_keys

from .conftest import copy_lmo_frame, write_untrained_checkpoint


def test_shard_keys_partition_and_devices() -> None:
    keys = [(2, i) for i in (9, 1, 5, 3, 7, 2, 4)]
    shards = [shard_keys(keys, r, 3) for r in range(3)]
    assert sorted(k for s in shards for k in s) == sorted(keys)  # a partition, whatever the input order
    assert shards[0] == [(2, 1), (2, 4), (2, 9)]
    assert shard_keys(list(reversed(keys)), 1, 3) == shards[1]
    with pytest.raises(ValueError, match="bad shard"):
        shard_keys(keys, 3, 3)
    assert rank_device("cuda", DistInfo(1, 2, 1)) == "cuda:1" and rank_device("cpu", DistInfo(1, 2, 1)) == "cpu"
    assert rank_device("cuda", DistInfo()) == "cuda"


def test_two_ranks_write_the_files_of_one_process(tmp_path: Path, lmo_frame_root: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib

    from hipose_bop.data import BopDataset
    from hipose_bop.detections import load_detections
    from hipose_bop.pipeline.predict import load_networks, predict_split

    root = copy_lmo_frame(lmo_frame_root, tmp_path / "datasets", extra_im_ids=(4,))
    box = [375.75, 226.625, 60.0, 89.875]  # the YOLOX box of the can in 2/3
    dets = {f"2/{i}": [{"bbox_est": box, "obj_id": 5, "score": 0.95, "time": 0.05}] for i in (3, 4)}
    (tmp_path / "dets.json").write_text(json.dumps(dets))
    detections = load_detections(tmp_path / "dets.json")
    networks = load_networks(write_untrained_checkpoint(tmp_path / "ckpt" / "model_final.pt", [5]))
    dataset = BopDataset(root, "lmo")
    single = predict_split(dataset, "test", detections, networks, tmp_path / "single", progress=False)

    predict_module = importlib.import_module("hipose_bop.pipeline.predict")  # the package re-exports predict()
    gate = threading.Barrier(2, timeout=120)
    monkeypatch.setattr(predict_module, "barrier", lambda shard: gate.wait())
    results: dict[int, list] = {}
    errors: list[BaseException] = []

    def rank(r: int) -> None:
        try:
            results[r] = predict_split(dataset, "test", detections, networks, tmp_path / "sharded", progress=False,
                                       shard=DistInfo(r, 2, r))
        except BaseException as error:  # noqa: BLE001 - re-raised in the main thread
            errors.append(error)
            gate.abort()

    threads = [threading.Thread(target=rank, args=(r,)) for r in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    assert [(i.scene_id, i.im_id) for i in results[1]] == [(2, 4)]  # its share: sorted keys [1::2]
    assert [(i.scene_id, i.im_id) for i in results[0]] == [(2, 3), (2, 4)]  # rank 0 merges all
    for a, b in zip(single, results[0]):
        assert (a.scene_id, a.im_id) == (b.scene_id, b.im_id)
        for p, q in zip(a.predictions, b.predictions, strict=True):
            np.testing.assert_array_equal(p.xyz_m, q.xyz_m)
            np.testing.assert_array_equal(p.mask_prob, q.mask_prob)
            np.testing.assert_array_equal(p.code_prob, q.code_prob)


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _csv_rows_without_time(path: Path) -> list[list[str]]:
    lines = path.read_text().strip().splitlines()
    return [line.split(",")[:-1] for line in lines]


@pytest.mark.slow
def test_torchrun_two_cpu_ranks_equal_one_process(tmp_path: Path) -> None:
    from hipose_bop.data import BopDataset
    from hipose_bop.encoding import encode_dataset
    from hipose_bop.pipeline import RunConfig, load_image_predictions, run
    from hipose_bop.synth import DemoConfig, generate_demo_dataset

    datasets = tmp_path / "datasets"
    generate_demo_dataset(datasets, DemoConfig.preset("tiny", obj_ids=(1, 5), n_distractors=(0, 1), seed=3),
                          progress=False)
    encode_dataset(BopDataset(datasets, "demo"), progress=False)
    ckpt = write_untrained_checkpoint(tmp_path / "ckpt" / "model_final.pt", [1, 5])
    common = dict(datasets_root=datasets, dataset="demo", checkpoints=ckpt, detections="gt", gt_jitter_seed=0,
                  solvers=("A2", "A0"), evaluate=False, progress=False, image_set="test_all")
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as each rank below (OMP_NUM_THREADS=1): same float reduction order, same bits
    try:
        single = run(RunConfig(out_dir=tmp_path / "single", **common))
    finally:
        torch.set_num_threads(threads)
    env = {k: v for k, v in os.environ.items() if k not in ("RANK", "WORLD_SIZE", "LOCAL_RANK")}
    env["OMP_NUM_THREADS"] = "1"
    command = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2", f"--master_port={_free_port()}",
               "-m", "hipose_bop", "run", "--datasets-root", str(datasets), "--dataset", "demo",
               "--checkpoints", str(ckpt), "--detections", "gt", "--gt-jitter-seed", "0", "--image-set", "test_all",
               "--out-dir", str(tmp_path / "sharded"), "--solvers", "A2", "A0", "--no-eval", "--no-progress"]
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((tmp_path / "sharded" / "run_summary.json").read_text())
    assert summary["metadata"]["world_size"] == 2 and summary["metadata"]["detections"]["label"] == "oracle"
    assert summary["n_images"] == single.n_images >= 2
    for variant, path in single.csv_paths.items():
        assert path.name == f"hiposebop-{variant}-oracle_demo-test.csv"  # oracle marked in the name
        other = tmp_path / "sharded" / path.name
        assert _csv_rows_without_time(other) == _csv_rows_without_time(path)  # times are measured, all else equal
    for npz in sorted((tmp_path / "single" / "predictions").glob("*.json")):
        if npz.name == "inputs.json":
            continue
        scene_id, im_id = (int(v) for v in npz.stem.split("_"))
        a = load_image_predictions(tmp_path / "single", scene_id, im_id)
        b = load_image_predictions(tmp_path / "sharded", scene_id, im_id)
        assert a is not None and b is not None and len(a.predictions) == len(b.predictions)
        for p, q in zip(a.predictions, b.predictions):
            np.testing.assert_array_equal(p.code_prob, q.code_prob)
            np.testing.assert_array_equal(p.xyz_m, q.xyz_m)
