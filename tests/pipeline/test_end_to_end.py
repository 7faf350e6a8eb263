"""Real end-to-end smoke test of the default suite: a tiny generated BOP dataset -> encoding ->
a few training steps of the demo network -> detection file -> prediction -> solvers -> BOP CSV
that passes check-submission -> BOP19 evaluation. Nothing is mocked; sizes are tiny."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hipose_bop.cli import main as cli_main


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> dict:
    from hipose_bop.data import BopDataset
    from hipose_bop.detections import save_detections_dict_atomic
    from hipose_bop.encoding import cache_code_labels, encode_dataset
    from hipose_bop.pipeline import RunConfig, load_run_detections, run
    from hipose_bop.synth import DemoConfig, generate_demo_dataset
    from hipose_bop.train import load_config, train

    root = tmp_path_factory.mktemp("e2e")
    datasets = root / "datasets"
    config = DemoConfig.preset("tiny", obj_ids=(1, 5), n_distractors=(0, 1), seed=3)
    generate_demo_dataset(datasets, config, progress=False)
    dataset = BopDataset(datasets, "demo")
    encode_dataset(dataset, progress=False)
    cache_code_labels(dataset, "train_pbr", progress=False)
    train_config = load_config("demo", [
        f"dataset.root={datasets}", "dataset.name=demo", f"logging.out_dir={root / 'train'}",
        "schedule.iterations=2", "schedule.batch_size=2", "schedule.checkpoint_every=1", "schedule.val_every=2",
        "schedule.val_batches=1", "dataset.num_workers=0", "logging.tensorboard=false", "logging.progress=false",
        "dataset.val_fraction=0.0",
    ])
    run_dir = Path(train(train_config))
    checkpoint = run_dir / "model_final.pt"
    detections = load_run_detections(dataset, "test", "gt", gt_jitter_seed=0)
    det_path = root / "dets.json"
    save_detections_dict_atomic(det_path, detections)
    summary = run(RunConfig(datasets_root=datasets, dataset="demo", checkpoints=checkpoint, out_dir=root / "run",
                            detections=str(det_path), solvers=("A2", "A0"), min_score=0.5, n_workers=1,
                            progress=False))
    return {"root": root, "datasets": datasets, "summary": summary, "checkpoint": checkpoint,
            "n_detections": len(detections)}


def test_pipeline_writes_valid_submissions_and_scores(tiny_run: dict) -> None:
    from hipose_bop.results import load_bop19_csv, validate_bop19_csv

    summary = tiny_run["summary"]
    assert tiny_run["n_detections"] > 0
    assert summary.n_predictions == tiny_run["n_detections"]
    assert set(summary.csv_paths) == {"A2", "A0"}
    for variant, path in summary.csv_paths.items():
        assert path.name == f"hiposebop-{variant}-dets_demo-test.csv"  # detections label in the name
        assert validate_bop19_csv(path) == []
        estimates = load_bop19_csv(path)
        by_image: dict[tuple[int, int], set[float]] = {}
        for est in estimates:
            by_image.setdefault((est.scene_id, est.im_id), set()).add(round(est.time_s, 6))
            assert np.all(np.isfinite(est.R)) and est.time_s > 0
        assert all(len(times) == 1 for times in by_image.values())  # one time per image (BOP rule)
        scores = summary.scores[variant]
        assert 0.0 <= scores["bop19_average_recall"] <= 1.0
        assert scores["bop19_average_time_per_image"] > 0


def test_rerun_resumes_from_saved_predictions(tiny_run: dict) -> None:
    from hipose_bop.pipeline import load_image_predictions

    pred_dir = tiny_run["root"] / "run"
    files = sorted((pred_dir / "predictions").glob("*.json"))
    assert files
    scene_id, im_id = (int(v) for v in files[0].stem.split("_"))
    first = load_image_predictions(pred_dir, scene_id, im_id)
    assert first is not None and len(first.predict_times_s) == len(first.predictions)


def test_predictions_are_redone_when_the_weights_change(tiny_run: dict, tmp_path: Path) -> None:
    import torch

    from hipose_bop.data import BopDataset
    from hipose_bop.model.loading import load_trained_network
    from hipose_bop.pipeline import load_run_detections, predict_split

    dataset = BopDataset(tiny_run["datasets"], "demo")
    detections = load_run_detections(dataset, "test", "gt", gt_jitter_seed=0)
    network = load_trained_network(tiny_run["checkpoint"])
    networks = {obj_id: network for obj_id in network.obj_ids}
    first = predict_split(dataset, "test", detections, networks, tmp_path, progress=False)
    stamp = (tmp_path / "predictions" / "inputs.json").read_text()
    again = predict_split(dataset, "test", detections, networks, tmp_path, progress=False)  # resumed from disk
    assert [p.predict_times_s for p in again] == [p.predict_times_s for p in first]
    with torch.no_grad():
        next(network.model.parameters()).add_(0.5)  # another checkpoint: the saved files must not be reused
    changed = predict_split(dataset, "test", detections, networks, tmp_path, progress=False)
    assert (tmp_path / "predictions" / "inputs.json").read_text() != stamp
    assert [p.predict_times_s for p in changed] != [p.predict_times_s for p in first]


def test_cli_check_submission_and_evaluate(tiny_run: dict, capsys: pytest.CaptureFixture[str]) -> None:
    path = tiny_run["summary"].csv_paths["A2"]
    assert cli_main(["check-submission", str(path)]) == 0
    assert "OK" in capsys.readouterr().out
    out_dir = tiny_run["root"] / "scores_cli"
    assert cli_main(["evaluate", str(path), "--datasets-root", str(tiny_run["datasets"]), "--out", str(out_dir),
                     "--workers", "1", "--quiet"]) == 0
    assert (out_dir / "scores_bop19.json").is_file() or any(out_dir.rglob("scores_bop19.json"))


def test_reproduce_tables_simulated_run_and_reuse(tiny_run: dict, tmp_path: Path, monkeypatch) -> None:
    import json

    from hipose_bop.pipeline.reproduce import reproduce_tables

    repo = Path(__file__).resolve().parents[2]
    runs = tmp_path / "runs.yaml"
    runs.write_text("runs:\n  - {id: sim_small, kind: simulated, dataset: demo, simulation: paper_lmo, "
                    "max_instances: 3, variants: [A0, A2], tables: [tab1_ablation, tab2_outlier_precision]}\n"
                    "  - {id: lmo_network, kind: network, dataset: lmo, solvers: [A2], tables: [tab5_bop]}\n")
    monkeypatch.delenv("HIPOSE_BOP_DATASETS", raising=False)
    results, reports = tmp_path / "results", tmp_path / "reports"
    reproduce_tables(runs, tiny_run["datasets"], results, reports, baselines_dir=repo / "baselines")
    measured = json.loads((results / "measured" / "sim_small.json").read_text())["records"]
    rows = {(r["table"], r["row"]) for r in measured}
    assert ("tab1_ablation", "A0") in rows and ("tab1_ablation", "A2") in rows
    assert all(r["provenance"]["mode"] == "simulated" for r in measured)
    assert not (results / "measured" / "lmo_network.json").exists()  # real data not configured: skipped
    table = (reports / "tables" / "tab1_ablation.md").read_text()
    assert "measured" in table and "86.65" in table  # quoted paper value kept beside the measured one
    stamp = (results / "measured" / "sim_small.inputs").read_text()
    mtime = (results / "measured" / "sim_small.json").stat().st_mtime_ns
    reproduce_tables(runs, tiny_run["datasets"], results, reports, baselines_dir=repo / "baselines")
    assert (results / "measured" / "sim_small.json").stat().st_mtime_ns == mtime  # unchanged inputs: reused
    assert (results / "measured" / "sim_small.inputs").read_text() == stamp


def test_runs_file_validation(tmp_path: Path) -> None:
    from hipose_bop.pipeline.reproduce import RunSpec, load_runs_file, run_inputs_hash

    bad = tmp_path / "runs.yaml"
    for text, message in [
        ("runs:\n  - {id: a, kind: simulated, variants: [A2], colour: red}\n", r"run 0 \(a\): unknown key 'colour'"),
        ("runs:\n  - {id: a, kind: magic}\n", r"run 0 \(a\): kind must be 'simulated' or 'network'; got 'magic'"),
        ("runs:\n  - {id: a, kind: network, dataset: lmo}\n  - {id: a, kind: network, dataset: lmo}\n",
         "run 1: duplicate run id 'a'"),
        ("nothing: here\n", "list under 'runs'"),
        ("runs:\n  - {kind: network}\n", "run 0: every run needs 'id' and 'kind'"),
        ("runs:\n  - {id: a, kind: network, dataset: lmo, max_instances: many}\n", r"run 0 \(a\): max_instances: "
         "expected an integer"),
        ("runs:\n  - {id: a, kind: simulated}\n", "a simulated run needs 'variants'"),
        ("runs:\n  - {id: a, kind: network}\n", "a network run needs 'dataset'"),
        ("runs:\n  - {id: a, kind: simulated, variants: [A2], depth_variants: {x: 3}}\n", "depth_variants.x"),
        ("demo_dataset_presett: tiny\nruns: []\n", "unknown key 'demo_dataset_presett'"),
    ]:
        bad.write_text(text)
        with pytest.raises(ValueError, match=message) as info:
            load_runs_file(bad)
        assert str(bad) in str(info.value) and "\n" not in str(info.value)
    with pytest.raises(FileNotFoundError):
        load_runs_file(tmp_path / "missing.yaml")
    data = tmp_path / "input.bin"
    data.write_bytes(b"1")
    first = run_inputs_hash({"id": "a"}, [data])
    data.write_bytes(b"2")
    assert run_inputs_hash({"id": "a"}, [data]) != first
    assert run_inputs_hash({"id": "b"}, [data]) != run_inputs_hash({"id": "a"}, [data])
    # A run hashes as the file declared it (the keys it set), so the typed records keep the cache keys.
    declared = {"id": "s", "kind": "simulated", "variants": ["A0", "A2"], "tables": ["tab1_ablation"],
                "max_instances": 3}
    run = RunSpec(**declared)  # type: ignore[arg-type]
    assert run.declared() == declared and run_inputs_hash(run, [data]) == run_inputs_hash(declared, [data])


def test_runs_file_default_moved_into_the_package(tmp_path: Path, monkeypatch) -> None:
    from hipose_bop.pipeline.reproduce import DEFAULT_RUNS_FILE, load_runs, load_runs_file

    assert DEFAULT_RUNS_FILE.parent.name == "configs" and DEFAULT_RUNS_FILE.is_file()
    spec = load_runs_file()
    assert spec.demo_dataset_preset == "default" and "sim_table1" in {r.id for r in spec.runs}
    monkeypatch.chdir(tmp_path)  # no benchmarks/runs.yaml here: the old default path reads the moved file
    with pytest.warns(DeprecationWarning, match="moved to"):
        assert load_runs_file("benchmarks/runs.yaml") == spec
    with pytest.warns(DeprecationWarning, match="load_runs_file"):
        old = load_runs(DEFAULT_RUNS_FILE)
    assert [r["id"] for r in old["runs"]] == [r.id for r in spec.runs] and old["runs"][0]["kind"] == "simulated"


def test_big_input_files_are_hashed_by_content(tmp_path: Path) -> None:
    import os

    from hipose_bop.pipeline.reproduce import run_inputs_hash

    big = tmp_path / "model_final.pt"
    with open(big, "wb") as handle:
        handle.truncate(65 * 2**20)  # past the old 64 MiB size + mtime shortcut
    stat = big.stat()
    first = run_inputs_hash({"id": "a"}, [big])
    with open(big, "r+b") as handle:
        handle.seek(123)
        handle.write(b"x")
    os.utime(big, ns=(stat.st_atime_ns, stat.st_mtime_ns))  # same size, same mtime, other content
    assert run_inputs_hash({"id": "a"}, [big]) != first
