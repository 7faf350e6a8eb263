"""Original checkpoint layout <-> our network (`docs/method.md` §6.6, §11)."""

from __future__ import annotations

import collections
import copy
from pathlib import Path

import pytest
import torch

from hipose_bop.model import (
    CheckpointError,
    compare_state_dict,
    extract_state_dict,
    load_checkpoint_file,
    load_original_checkpoint,
    ours_to_original,
    read_key_list,
    save_original_checkpoint,
)
from hipose_bop.model.convert import detect_preset, original_to_ours, tied_key_groups

TIED = [
    ("cnn_up_stages.2.0.0.weight", "cnn_up_stages.3.1.0.weight"),
    ("cnn_up_stages.2.0.0.bias", "cnn_up_stages.3.1.0.bias"),
]


def _synthetic_original_state(keys: dict[str, tuple[int, ...]], seed: int = 0) -> dict[str, torch.Tensor]:
    """Random tensors of the listed shapes, with the original's tied `final` conv kept equal."""
    gen = torch.Generator().manual_seed(seed)
    state: dict[str, torch.Tensor] = {}
    for key, shape in keys.items():
        if key.endswith("num_batches_tracked"):
            state[key] = torch.randint(0, 1000, shape, generator=gen, dtype=torch.int64)
        elif key.endswith("running_var"):
            state[key] = torch.rand(shape, generator=gen) + 0.5
        else:
            state[key] = torch.randn(shape, generator=gen)
    for a, b in TIED:
        state[b] = state[a].clone()
    return state


def test_read_key_list_known_answer(key_list_path) -> None:
    keys = read_key_list(key_list_path("convnext_base"))
    assert len(keys) == 747
    assert keys["cnn_pre_stages.0.weight"] == (128, 3, 4, 4)
    assert keys["rndla_pre_stages.bn.bn.num_batches_tracked"] == ()
    assert keys["prediction_head.3.conv.bias"] == (17,)


def test_read_key_list_bad_line(tmp_path: Path) -> None:
    bad = tmp_path / "keys.txt"
    bad.write_text("a.weight\t(1, 2)\nno-tab-here\n")
    with pytest.raises(CheckpointError, match="keys.txt:2"):
        read_key_list(bad)


@pytest.mark.parametrize("preset", ["convnext_base", "convnext_large"])
def test_every_listed_key_maps_with_its_shape(preset: str, meta_network, key_list_path) -> None:
    keys = read_key_list(key_list_path(preset))
    net = meta_network(preset)
    ours = net.state_dict()
    mapped = original_to_ours({k: torch.empty(0) for k in keys})
    assert list(mapped) == list(ours)  # same keys, same order
    report = compare_state_dict(ours, {k: torch.empty(s, device="meta") for k, s in keys.items()})
    assert report.ok, report.summary()
    assert sorted(tied_key_groups(net)) == sorted(TIED)
    assert list(ours_to_original({k: torch.empty(0) for k in ours})) == list(keys)


def test_load_synthetic_original_checkpoint_strictly(tmp_path: Path, empty_network, key_list_path) -> None:
    keys = read_key_list(key_list_path("convnext_base"))
    original = _synthetic_original_state(keys)
    # DataParallel-style prefix inside the train.py wrapper (docs/method.md §11)
    wrapped = {
        "model_state_dict": collections.OrderedDict(("module." + k, v) for k, v in original.items()),
        "optimizer_state_dict": {"state": {}, "param_groups": [{"lr": 1e-4, "params": [0]}]},
        "iteration_step": 214000,
        "best_score": 0.7824,
    }
    path = tmp_path / "0_7824step214000"
    torch.save(wrapped, path)
    net = empty_network("convnext_base")
    report = load_original_checkpoint(net, path)
    assert report.ok and report.wrapper_key == "model_state_dict" and report.stripped_prefixes == ["module."]
    state = net.state_dict()
    for key, value in original.items():
        assert torch.equal(state[key], value), key

    # reverse mapping: ours -> original layout, exact round trip
    out = tmp_path / "roundtrip.pth"
    save_original_checkpoint(net, out, iteration_step=214000)
    back = torch.load(out, map_location="cpu", weights_only=True)
    assert back["iteration_step"] == 214000
    assert list(back["model_state_dict"]) == list(keys)
    for key, value in original.items():
        assert torch.equal(back["model_state_dict"][key], value), key


def test_bare_state_dict_and_compile_prefix(network_cache) -> None:
    net = copy.deepcopy(network_cache("demo"))
    state = {"_orig_mod." + k: v.clone() for k, v in net.state_dict().items()}
    extracted, wrapper, stripped = extract_state_dict(state)
    assert wrapper is None and stripped == ["_orig_mod."]
    assert load_original_checkpoint(net, state).ok


def test_shape_mismatch_and_missing_keys_are_reported(empty_network, key_list_path) -> None:
    net = empty_network("convnext_base")
    before = net.prediction_head[3].conv.bias.clone()
    state = _synthetic_original_state(read_key_list(key_list_path("convnext_base")), seed=1)
    state["prediction_head.3.conv.weight"] = torch.zeros(9, 128, 1)  # d = 8 instead of 16
    del state["up_4.1.bias"]
    state["extra.weight"] = torch.zeros(1)
    with pytest.raises(CheckpointError) as info:
        load_original_checkpoint(net, {"model_state_dict": state})
    message = str(info.value)
    assert "prediction_head.3.conv.weight" in message and "(17, 128, 1)" in message and "(9, 128, 1)" in message
    assert "up_4.1.bias" in message and "extra.weight" in message
    assert torch.equal(net.prediction_head[3].conv.bias, before)  # strict failure loads nothing

    report = load_original_checkpoint(net, {"model_state_dict": state}, strict=False)
    assert not report.ok
    assert report.missing == ["up_4.1.bias"] and report.unexpected == ["extra.weight"]
    assert [m[0] for m in report.mismatched] == ["prediction_head.3.conv.weight"]
    assert torch.equal(net.prediction_head[3].conv.bias, state["prediction_head.3.conv.bias"])


def test_tied_weight_conflict_is_an_error(network_cache) -> None:
    net = copy.deepcopy(network_cache("demo"))
    state = {k: v.clone() for k, v in net.state_dict().items()}
    state["cnn_up_stages.3.1.0.weight"] += 1.0
    with pytest.raises(CheckpointError, match="tied"):
        load_original_checkpoint(net, state)


class _NotAWeight:
    def __init__(self) -> None:
        self.payload = "arbitrary code could run here"


def test_weights_only_refuses_pickled_objects(tmp_path: Path) -> None:
    path = tmp_path / "evil.pth"
    torch.save({"model_state_dict": {"a": torch.zeros(1)}, "obj": _NotAWeight()}, path)
    with pytest.raises(CheckpointError, match="weights-only"):
        load_checkpoint_file(path)


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (b"this is not a torch file", "cannot be read"),
        (None, "not tensors"),
        ("list", "expected a dict"),
    ],
)
def test_bad_checkpoint_gives_clear_error(tmp_path: Path, network_cache, content: object, match: str) -> None:
    path = tmp_path / "bad.pth"
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is None:
        torch.save({"model_state_dict": {"a.weight": [1, 2, 3]}}, path)
    else:
        torch.save([torch.zeros(1)], path)
    with pytest.raises(CheckpointError, match=match):
        load_original_checkpoint(network_cache("demo"), path)


def test_missing_file(tmp_path: Path, network_cache) -> None:
    with pytest.raises(FileNotFoundError, match="no such file"):
        load_original_checkpoint(network_cache("demo"), tmp_path / "nope.pth")


def test_detect_preset_from_key_lists(key_list_path) -> None:
    for preset in ("convnext_base", "convnext_large"):
        keys = read_key_list(key_list_path(preset))
        layout = {"model_state_dict": {"module." + k: torch.empty(s, device="meta") for k, s in keys.items()}}
        assert detect_preset(layout) == preset
    bad = {k: torch.empty(s, device="meta") for k, s in read_key_list(key_list_path("convnext_base")).items()}
    bad["prediction_head.3.conv.bias"] = torch.empty(5, device="meta")
    with pytest.raises(CheckpointError, match="closest is 'convnext_base'"):
        detect_preset(bad)
