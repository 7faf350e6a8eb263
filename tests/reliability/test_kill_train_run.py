"""Kill tests for ``train`` and ``run``: SIGTERM mid-way exits 143 with one line, no traceback, no
process left, only complete files on disk (every checkpoint loads, no temp file), and the job resumes."""

from __future__ import annotations

import importlib.util
import json
import signal
import subprocess
from pathlib import Path

import pytest
import yaml

from .test_signals import _cli, _env, _finish, _wait_for

TRAIN_CONFTEST = Path(__file__).resolve().parents[1] / "train" / "conftest.py"


def _synthetic_root(folder: Path) -> Path:
    """The analytic sphere dataset of the training tests (tests/train/conftest.py)."""
    spec = importlib.util.spec_from_file_location("train_fixtures", TRAIN_CONFTEST)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.write_synthetic_bop(folder, n_images=6)


def _config(root: Path, out_dir: Path, iterations: int) -> dict:
    return {
        "name": "synth_kill", "device": "cpu", "torch_threads": 1,
        "dataset": {"root": str(root), "name": "synth", "obj_ids": [1], "crop_size": 64, "n_points": 512,
                    "num_workers": 0, "val_fraction": 0.2, "val_max_samples": 2},
        "model": {"preset": "demo", "overrides": {"rndla_k": 8}},
        "optim": {"lr": 1e-3},
        "schedule": {"batch_size": 2, "iterations": iterations, "checkpoint_every": 1, "val_every": 1000,
                     "val_batches": 1, "log_every": 1},
        "logging": {"out_dir": str(out_dir), "tensorboard": False, "progress": False},
    }


def _temp_files(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if p.name.startswith(".") or ".tmp" in p.name]


@pytest.mark.parametrize("resume", [False, pytest.param(True, marks=pytest.mark.slow)], ids=["kill", "kill_resume"])
def test_sigterm_during_train(resume: bool, tmp_path: Path) -> None:
    from hipose_bop.train import load_checkpoint

    root = _synthetic_root(tmp_path / "bop")
    out = tmp_path / "runs"
    config = tmp_path / "train.yaml"
    config.write_text(yaml.safe_dump(_config(root, out, iterations=50)))
    ckpts = out / "synth_kill" / "checkpoints"
    proc = subprocess.Popen(_cli("train", "--config", config), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True, env=_env())
    _wait_for(lambda: len(list(ckpts.glob("step_*.pt"))) >= 2, proc, timeout_s=120)
    code, err = _finish(proc, signal.SIGTERM, False)
    assert code == 143 and "Traceback" not in err and "interrupted by SIGTERM" in err, err
    assert _temp_files(out) == []
    steps = sorted(ckpts.glob("step_*.pt"))
    for path in steps:
        assert load_checkpoint(path)["step"] == int(path.stem.split("_")[1])
    assert not (out / "synth_kill" / "model_final.pt").exists()
    if not resume:
        return
    # resume for two more steps from the newest checkpoint
    last = load_checkpoint(steps[-1])["step"]
    config.write_text(yaml.safe_dump(_config(root, out, iterations=last + 2)))
    resumed = subprocess.run(_cli("train", "--config", config, "--resume"), capture_output=True, env=_env(),
                             timeout=300)
    assert resumed.returncode == 0, resumed.stderr.decode()[-2000:]
    assert (out / "synth_kill" / "model_final.pt").is_file()
    assert load_checkpoint(ckpts / f"step_{last + 2:08d}.pt")["step"] == last + 2


@pytest.mark.slow
def test_sigterm_during_run_then_resume(tmp_path: Path) -> None:
    from hipose_bop.train import train
    from hipose_bop.train.config import TrainConfig

    root = _synthetic_root(tmp_path / "bop")
    run_dir = train(TrainConfig.from_dict(_config(root, tmp_path / "runs", iterations=1)))
    out = tmp_path / "run_out"
    args = ("run", "--datasets-root", root, "--dataset", "synth", "--split", "train_pbr", "--checkpoints",
            run_dir / "model_final.pt", "--out-dir", out, "--detections", "gt", "--no-progress", "--no-eval",
            "--image-set", "test_all")
    proc = subprocess.Popen(_cli(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
                            env=_env())
    _wait_for(lambda: len(list(out.rglob("*.npz"))) >= 1, proc, timeout_s=180)
    code, err = _finish(proc, signal.SIGTERM, False)
    assert code == 143 and "Traceback" not in err, err
    assert _temp_files(out) == []
    for path in out.rglob("*.json"):
        json.loads(path.read_text())  # every JSON present is complete
    # the predictions resume (the synthetic dataset has no meshes, so stop before solving)
    again = subprocess.run(_cli("predict", *[a for a in args[1:] if a != "--no-eval"]), capture_output=True,
                           env=_env(), timeout=600)
    assert again.returncode == 0, again.stderr.decode()[-2000:]
