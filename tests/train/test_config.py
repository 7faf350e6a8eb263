"""Training configs: presets load, unknown keys and wrong types fail with the key named."""

from __future__ import annotations

from pathlib import Path

import pytest

from hipose_bop.train import config as config_module
from hipose_bop.train.config import (
    TrainConfig,
    apply_overrides,
    load_config,
    save_config,
)


def test_presets_load_with_paper_values() -> None:
    names = TrainConfig.preset_names()
    assert {"lmo", "ycbv", "tless", "lmo_all", "demo"} <= set(names)
    for name in ("lmo", "ycbv", "tless"):
        cfg = load_config(name)
        assert isinstance(cfg, TrainConfig)
        assert cfg.optim.name == "adam" and cfg.optim.lr == pytest.approx(1e-4)
        assert cfg.schedule.batch_size == 32 and cfg.schedule.iterations == 380_000
        assert cfg.dataset.per_object and cfg.dataset.split == "train_pbr"
        assert cfg.loss.alpha == 3.0 and cfg.dataset.n_points == 2730
    assert load_config("lmo").dataset.obj_ids == [1, 5, 6, 8, 9, 10, 11, 12]
    assert not load_config("lmo_all").dataset.per_object
    assert load_config("demo").model.preset == "demo"


def test_train_presets_are_only_training_configs() -> None:
    """hipose_bop/configs also holds the runs file and the demo dataset configs: they are no train presets."""
    names = TrainConfig.preset_names()
    assert {"demo", "demo_network", "lmo"} <= set(names)
    assert "runs" not in names and "demo_dataset_study" not in names
    for name in ("runs", "demo_dataset_study"):
        with pytest.raises(ValueError, match=f"unknown config '{name}': not a file and not a preset") as info:
            TrainConfig.preset(name)
        assert "'runs'" not in str(info.value).split("preset", 1)[1]  # not offered in the list either
    assert TrainConfig.preset("demo", ["schedule.iterations=3"]) == load_config("demo", ["schedule.iterations=3"])


def test_old_spellings_warn_and_agree() -> None:
    cfg = load_config("demo")
    with pytest.warns(DeprecationWarning, match=r"config_to_dict\(\) is deprecated.*TrainConfig\.to_dict\(\)"):
        assert config_module.config_to_dict(cfg) == cfg.to_dict()
    with pytest.warns(DeprecationWarning, match="TrainConfig.from_dict"):
        assert config_module.dict_to_config(cfg.to_dict()) == cfg
    with pytest.warns(DeprecationWarning, match="TrainConfig.preset_names"):
        assert config_module.preset_names() == TrainConfig.preset_names()
    with pytest.raises(ValueError, match=r"^<dict>: unknown key 'optimiser'"):  # the same source as before
        TrainConfig.from_dict({"optimiser": {}})


def test_unknown_key_is_named(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("dataset:\n  nmae: lmo\n")
    with pytest.raises(ValueError, match=r"unknown key 'dataset\.nmae'") as info:
        load_config(path)
    assert str(path) in str(info.value)
    with pytest.raises(ValueError, match="unknown key 'optimiser'"):
        TrainConfig.from_dict({"optimiser": {}})


def test_wrong_types_and_values() -> None:
    with pytest.raises(ValueError, match=r"schedule\.batch_size: expected an integer"):
        TrainConfig.from_dict({"schedule": {"batch_size": "32"}})
    # PyYAML reads 1e-4 (no dot) as a string: the error must say so, not train with a string.
    with pytest.raises(ValueError, match=r"optim\.lr: expected a number"):
        TrainConfig.from_dict({"optim": {"lr": "1e-4"}})
    with pytest.raises(ValueError, match=r"loss\.kind"):
        TrainConfig.from_dict({"loss": {"kind": "mse"}})
    with pytest.raises(ValueError, match=r"dataset\.obj_ids\[1\]"):
        TrainConfig.from_dict({"dataset": {"obj_ids": [1, "x"]}})
    with pytest.raises(ValueError, match="dataset: expected a mapping"):
        TrainConfig.from_dict({"dataset": 3})


def test_overrides_and_roundtrip(tmp_path: Path) -> None:
    cfg = load_config("lmo", ["schedule.iterations=10", "dataset.obj_ids=[5]", "loss.kind=l1", "optim.lr=0.001"])
    assert cfg.schedule.iterations == 10 and cfg.dataset.obj_ids == [5]
    assert cfg.loss.kind == "l1" and cfg.optim.lr == pytest.approx(1e-3)
    with pytest.raises(ValueError, match="key.sub=value"):
        apply_overrides({}, ["schedule.iterations"])
    with pytest.raises(ValueError, match=r"unknown key 'schedule\.iters'"):
        load_config("lmo", ["schedule.iters=3"])
    path = save_config(cfg, tmp_path / "cfg.yaml")
    assert load_config(path).to_dict() == cfg.to_dict()
    with pytest.raises(ValueError, match="unknown config"):
        load_config("no_such_preset")


def test_override_scientific_notation_is_a_number() -> None:
    from hipose_bop.train.config import load_config

    assert load_config("demo", ["optim.lr=4e-3"]).optim.lr == 0.004


def test_bit_weight_decay_config() -> None:
    assert load_config("lmo").loss.bit_weight_decay == 1.0  # paper preset: the original's uniform BCE
    assert load_config("demo").loss.bit_weight_decay == 0.6
    with pytest.raises(ValueError, match="bit_weight_decay"):
        load_config("demo", ["loss.bit_weight_decay=0"])
