"""Training-recipe schedules (hipose_bop.train.recipe): learning rate and per-bit weights as pure
functions of the step, their configs, and a scheduled run that resumes bitwise."""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from hipose_bop.model.loading import load_trained_network
from hipose_bop.model.loss import hipose_loss
from hipose_bop.train import recipe
from hipose_bop.train.config import LossConfig, ModelConfig, OptimConfig, TrainConfig
from hipose_bop.train.loop import build_model, train

from .test_train import small_config


def test_constant_lr_is_the_configured_one() -> None:
    optim = OptimConfig(lr=5e-3)
    assert [recipe.lr_at(s, 100, optim) for s in (0, 50, 99)] == [5e-3] * 3


def test_cosine_warms_up_then_decays_to_the_floor() -> None:
    optim = OptimConfig(lr=1e-2, lr_schedule="cosine", warmup_steps=10, lr_min_fraction=0.1)
    lrs = np.array([recipe.lr_at(s, 110, optim) for s in range(110)])
    np.testing.assert_allclose(lrs[:10], 1e-2 * np.arange(1, 11) / 10)  # linear warm-up, lr reached at step 9
    assert lrs[10] == pytest.approx(1e-2)  # cosine starts at the top
    assert np.all(np.diff(lrs[10:]) <= 0)  # then only goes down
    assert recipe.lr_at(110, 110, optim) == pytest.approx(1e-3)  # floor at the end of the run
    assert lrs[60] == pytest.approx(1e-3 + 0.5 * 9e-3)  # half-way: the midpoint


def test_step_decay_at_the_milestones() -> None:
    optim = OptimConfig(lr=1.0, lr_schedule="step", lr_step_milestones=[0.5, 0.75], lr_step_gamma=0.1)
    got = [recipe.lr_at(s, 100, optim) for s in (0, 49, 50, 74, 75, 99)]
    np.testing.assert_allclose(got, [1.0, 1.0, 0.1, 0.1, 0.01, 0.01])


def test_fixed_bit_weights_leave_the_loss_to_its_decay() -> None:
    assert recipe.bit_weights_at(7, 100, 16, LossConfig(bit_weight_decay=0.6)) is None


def test_anneal_goes_from_the_decay_to_uniform() -> None:
    loss = LossConfig(bit_weight_decay=0.6, bit_weight_schedule="anneal")
    start, middle, end = (recipe.bit_weights_at(s, 100, 16, loss) for s in (0, 50, 100))
    np.testing.assert_allclose(start, recipe.decay_weights(0.6, 16), rtol=1e-6)
    np.testing.assert_allclose(middle, recipe.decay_weights(0.8, 16), rtol=1e-6)
    np.testing.assert_allclose(end, np.ones(16), rtol=1e-6)
    for weights in (start, middle, end):
        assert weights.mean() == pytest.approx(1.0)  # every schedule keeps the loss scale


def test_curriculum_opens_the_levels_in_order() -> None:
    loss = LossConfig(bit_weight_schedule="curriculum", bit_schedule_fraction=0.5)
    n_open = [int((recipe.bit_weights_at(s, 160, 16, loss) > 0).sum()) for s in (0, 4, 5, 40, 79, 80, 159)]
    assert n_open == [1, 1, 2, 9, 16, 16, 16]
    weights = recipe.bit_weights_at(40, 160, 16, loss)
    assert np.all(weights[:9] == weights[0]) and weights.mean() == pytest.approx(1.0)


def test_explicit_bit_weights_equal_the_decay_they_encode() -> None:
    gen = torch.Generator().manual_seed(0)
    code_logit = torch.randn(2, 16, 50, generator=gen)
    code_gt = (torch.rand(2, 16, 50, generator=gen) > 0.5).float()
    mask_logit = torch.randn(2, 1, 50, generator=gen)
    mask_gt = (torch.rand(2, 1, 50, generator=gen) > 0.3).float()
    by_decay = hipose_loss(mask_logit, code_logit, mask_gt, code_gt, code_mask="gt", bit_weight_decay=0.6)
    explicit = torch.from_numpy(recipe.decay_weights(0.6, 16))
    by_weights = hipose_loss(mask_logit, code_logit, mask_gt, code_gt, code_mask="gt", bit_weights=explicit)
    torch.testing.assert_close(by_weights.total, by_decay.total)
    with pytest.raises(ValueError, match="bit_weights must have shape"):
        hipose_loss(mask_logit, code_logit, mask_gt, code_gt, bit_weights=torch.ones(3))


@pytest.mark.parametrize("bad, match", [
    ({"lr_schedule": "linear"}, "optim.lr_schedule must be one of"),
    ({"warmup_steps": -1}, "optim.warmup_steps"),
    ({"lr_step_milestones": [1.5]}, "optim.lr_step_milestones"),
    ({"lr_step_gamma": 0.0}, "optim.lr_step_gamma"),
])
def test_bad_optim_settings_are_refused(bad: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        OptimConfig(**bad)


def test_bad_loss_and_head_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="loss.bit_weight_schedule must be one of"):
        LossConfig(bit_weight_schedule="sometimes")
    with pytest.raises(ValueError, match="loss.bit_schedule_fraction"):
        LossConfig(bit_schedule_fraction=0.0)
    with pytest.raises(ValueError, match="model.head must be one of"):
        ModelConfig(head="many")


def _scheduled(config: TrainConfig) -> TrainConfig:
    return dataclasses.replace(
        config,
        optim=dataclasses.replace(config.optim, lr_schedule="cosine", warmup_steps=2),
        loss=dataclasses.replace(config.loss, bit_weight_schedule="curriculum"),
    )


def test_a_scheduled_run_resumes_bitwise(synth_root: Path, tmp_path: Path) -> None:
    config = _scheduled(small_config(synth_root, tmp_path / "full", iterations=3))
    full = train(config)
    # "Killed" after step 1: a run of the same schedule whose later checkpoints and final model are gone.
    part_config = _scheduled(small_config(synth_root, tmp_path / "part", iterations=3))
    part = train(part_config)
    for stale in [part / "model_final.pt", *sorted((part / "checkpoints").glob("step_*.pt"))[1:]]:
        stale.unlink()
    resumed = train(part_config, resume=True)
    a = torch.load(full / "model_final.pt", weights_only=True)["model_state_dict"]
    b = torch.load(resumed / "model_final.pt", weights_only=True)["model_state_dict"]
    for key in a:
        assert torch.equal(a[key], b[key]), key
    with (full / "train.csv").open(newline="") as handle:
        lrs = [float(row["lr"]) for row in csv.DictReader(handle)]
    assert lrs == pytest.approx([recipe.lr_at(s, 3, config.optim) for s in range(3)])
    assert lrs[0] < lrs[1]  # warm-up, then the cosine: the schedule was applied


def test_a_shared_head_trains_and_loads(synth_root: Path, tmp_path: Path) -> None:
    config = small_config(synth_root, tmp_path)
    config = dataclasses.replace(config, model=dataclasses.replace(config.model, head="shared"))
    model, _ = build_model(config, 2)
    assert model.config.n_code_bits == 16  # one 17-channel head for both objects
    run = train(dataclasses.replace(config, dataset=dataclasses.replace(config.dataset, obj_ids=[1, 7],
                                                                         per_object=False)))
    net = load_trained_network(run / "model_final.pt")
    assert net.obj_ids == [1, 7] and net.meta["head"] == "shared"
