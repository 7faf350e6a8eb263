"""The shipped demo network is the step-S checkpoint of a longer run (constant learning rate, no
schedule that reads the total number of iterations), and ``hipose-bop demo --retrain`` reproduces it
with a run of exactly S iterations. That holds only if a run's weights at step S do not depend on how
many iterations it was scheduled for: checked here bitwise, validation steps included."""

from __future__ import annotations

from pathlib import Path

import torch

from hipose_bop.train.loop import train

from .test_train import small_config


def test_checkpoint_at_step_s_equals_a_run_of_s_iterations(synth_root: Path, tmp_path: Path) -> None:
    short = train(small_config(synth_root, tmp_path / "short", iterations=2, val_every=1))
    longer = train(small_config(synth_root, tmp_path / "long", iterations=3, val_every=1, keep_last=5))
    a = torch.load(short / "model_final.pt", weights_only=True)["model_state_dict"]
    b = torch.load(longer / "checkpoints" / "step_00000002.pt", weights_only=True)["model_state_dict"]
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key
    c = torch.load(longer / "model_final.pt", weights_only=True)["model_state_dict"]
    assert any(not torch.equal(a[k], c[k]) for k in a if a[k].is_floating_point())  # step 3 moved on
