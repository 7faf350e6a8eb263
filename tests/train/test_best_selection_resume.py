"""The best-weights selection (``schedule.select: best_val``) keeps its best score in memory: a resumed run
restores it from ``model_best.pt`` and ends bitwise equal to an uninterrupted one; a stale
``model_best.pt`` of an earlier run in the same folder is not compared with."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from hipose_bop.train.config import TrainConfig
from hipose_bop.train.loop import Trainer, train

from .test_train import small_config


def _best_val(root: Path, out_dir: Path, **schedule: int) -> TrainConfig:
    config = small_config(root, out_dir, val_every=1, **schedule)
    return dataclasses.replace(config, schedule=dataclasses.replace(config.schedule, select="best_val"))


def _load(path: Path) -> dict:
    return torch.load(path, weights_only=True)


def _assert_same_weights(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key


def test_resumed_best_selection_equals_an_uninterrupted_run(synth_root: Path, tmp_path: Path) -> None:
    full = train(_best_val(synth_root, tmp_path / "full", iterations=3))
    train(_best_val(synth_root, tmp_path / "part", iterations=1))  # "killed" after step 1 (validated, checkpointed)
    trainer = Trainer(_best_val(synth_root, tmp_path / "part", iterations=3), [1])
    assert trainer.best_score == -float("inf") and trainer.resume() == 1
    assert trainer.best_score == _load(trainer.run_dir / "model_best.pt")["score"]  # read once, on resume
    resumed = train(_best_val(synth_root, tmp_path / "part", iterations=3), resume=True)
    for name in ("model_best.pt", "model_final.pt"):
        a, b = _load(full / name), _load(resumed / name)
        assert (a["step"], a.get("score"), a["meta"]["selected_step"]) == \
            (b["step"], b.get("score"), b["meta"]["selected_step"]), name  # (the configs differ in out_dir only)
        _assert_same_weights(a["model_state_dict"], b["model_state_dict"])
    assert _load(full / "model_final.pt")["meta"]["selected_step"] == _load(full / "model_best.pt")["step"]


def test_a_stale_best_file_of_an_earlier_run_is_ignored(synth_root: Path, tmp_path: Path) -> None:
    config = _best_val(synth_root, tmp_path, iterations=1)
    run_dir = Trainer(config, [1]).run_dir
    run_dir.mkdir(parents=True)
    stale = {"model_state_dict": {}, "step": 99, "score": 2.0, "meta": {"selected_step": 99}}  # no score beats 2.0
    torch.save(stale, run_dir / "model_best.pt")
    train(config)
    best, final = _load(run_dir / "model_best.pt"), _load(run_dir / "model_final.pt")
    assert best["step"] == final["step"] == 1 and best["score"] <= 1.0
    _assert_same_weights(best["model_state_dict"], final["model_state_dict"])
