"""Training configs: presets load, unknown keys and wrong types fail with the key named."""

from __future__ import annotations

from pathlib import Path

import pytest

from hipose_bop.train.config import (
    TrainConfig,
    apply_overrides,
    config_to_dict,
    dict_to_config,
    load_config,
    preset_names,
    save_config,
)


def test_presets_load_with_paper_values() -> None:
    names = preset_names()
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


def test_unknown_key_is_named(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("dataset:\n  nmae: lmo\n")
    with pytest.raises(ValueError, match=r"unknown key 'dataset\.nmae'") as info:
        load_config(path)
    assert str(path) in str(info.value)
    with pytest.raises(ValueError, match="unknown key 'optimiser'"):
        dict_to_config({"optimiser": {}})


def test_wrong_types_and_values() -> None:
    with pytest.raises(ValueError, match=r"schedule\.batch_size: expected an integer"):
        dict_to_config({"schedule": {"batch_size": "32"}})
    # PyYAML reads 1e-4 (no dot) as a string: the error must say so, not train with a string.
    with pytest.raises(ValueError, match=r"optim\.lr: expected a number"):
        dict_to_config({"optim": {"lr": "1e-4"}})
    with pytest.raises(ValueError, match=r"loss\.kind"):
        dict_to_config({"loss": {"kind": "mse"}})
    with pytest.raises(ValueError, match=r"dataset\.obj_ids\[1\]"):
        dict_to_config({"dataset": {"obj_ids": [1, "x"]}})
    with pytest.raises(ValueError, match="dataset: expected a mapping"):
        dict_to_config({"dataset": 3})


def test_overrides_and_roundtrip(tmp_path: Path) -> None:
    cfg = load_config("lmo", ["schedule.iterations=10", "dataset.obj_ids=[5]", "loss.kind=l1", "optim.lr=0.001"])
    assert cfg.schedule.iterations == 10 and cfg.dataset.obj_ids == [5]
    assert cfg.loss.kind == "l1" and cfg.optim.lr == pytest.approx(1e-3)
    with pytest.raises(ValueError, match="key.sub=value"):
        apply_overrides({}, ["schedule.iterations"])
    with pytest.raises(ValueError, match=r"unknown key 'schedule\.iters'"):
        load_config("lmo", ["schedule.iters=3"])
    path = save_config(cfg, tmp_path / "cfg.yaml")
    assert config_to_dict(load_config(path)) == config_to_dict(cfg)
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
