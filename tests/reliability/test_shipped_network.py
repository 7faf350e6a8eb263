"""The shipped network is verified even without its card (failure class 4).

A checkpoint that claims to be the shipped demo network, by its file name (``demo_network.pt``) or by
the shipped ``format`` key (top level or in ``meta``), is checked against the SHA-256 of the model card
in the package's own assets when no card lies beside it: an edited copy is refused with one line naming
it (exit 2), before any prediction. Every other checkpoint is loaded as it is, and its SHA-256 goes
into the run's metadata and the printout, marked as not verified."""

from __future__ import annotations

import hashlib
import json
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
import torch

from hipose_bop.model.shipped import SHIPPED_FORMAT
from hipose_bop.pipeline.demo import SHIPPED_DEMO_NETWORK

from .conftest import CliResult, changed, snapshot

PACKAGE_CARD = SHIPPED_DEMO_NETWORK.with_name("demo_network.card.json")


def _flip_one_bit(path: Path) -> Path:
    data = bytearray(path.read_bytes())
    data[-100] ^= 0x10  # inside the last tensors: torch.load still reads the file
    path.write_bytes(bytes(data))
    return path


def _copy_alone(folder: Path, name: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    copy = folder / name
    shutil.copy(SHIPPED_DEMO_NETWORK, copy)
    return copy


def _flipped_shipped_name(folder: Path) -> Path:
    return _flip_one_bit(_copy_alone(folder, "demo_network.pt"))


def _flipped_renamed(folder: Path) -> Path:
    return _flip_one_bit(_copy_alone(folder, "my_network.pt"))


def _format_key_in_meta(folder: Path) -> Path:
    data = torch.load(SHIPPED_DEMO_NETWORK, weights_only=True)
    data["model_state_dict"] = {k: v.clone() for k, v in data["model_state_dict"].items()}
    first = next(k for k, v in data["model_state_dict"].items() if v.is_floating_point())
    data["model_state_dict"][first].view(-1)[0] += 1  # other weights
    del data["format"]
    data["meta"]["format"] = SHIPPED_FORMAT
    folder.mkdir(parents=True, exist_ok=True)
    torch.save(data, folder / "net.pt")
    return folder / "net.pt"


# (case id, builder of the checkpoint file, fragment of the one-line message)
REFUSED_CASES: list[tuple[str, Callable[[Path], Path], str]] = [
    ("flipped_bit_alone_shipped_name", _flipped_shipped_name, "does not match the package's model card"),
    ("flipped_bit_alone_renamed", _flipped_renamed, "claims to be a shipped network"),
    ("shipped_format_key_in_meta", _format_key_in_meta, "claims to be a shipped network"),
]


def _detections(folder: Path) -> Path:
    """A detection file of the real LM-O frame (scene 2, image 3) without a box: nothing to predict."""
    path = folder / "dets.json"
    path.write_text(json.dumps({"2/3": []}))
    return path


@pytest.mark.parametrize("command", ["predict", "run"])
@pytest.mark.parametrize(("case", "build", "fragment"), REFUSED_CASES, ids=[c[0] for c in REFUSED_CASES])
def test_edited_shipped_network_refused_without_its_card(case: str, build: Callable[[Path], Path], fragment: str,
                                                          command: str, tmp_path: Path, lmo_root: Path,
                                                          cli: Callable[..., CliResult]) -> None:
    checkpoint = build(tmp_path / "ck")
    dets = _detections(tmp_path)
    before = snapshot(tmp_path)
    result = cli(command, "--datasets-root", lmo_root, "--dataset", "lmo", "--checkpoints", checkpoint,
                 "--out-dir", tmp_path / "out", "--detections", dets, "--no-progress")
    lines = [ln for ln in result.err.splitlines() if ln.strip() and ": warning: " not in ln]
    assert result.rc == 2, (case, result.out, result.err)
    assert len(lines) == 1 and "Traceback" not in result.err and str(checkpoint) in lines[0], result.err
    assert "SHA-256" in lines[0] and fragment in lines[0], lines[0]
    assert changed(before, snapshot(tmp_path)) == []


def test_unedited_copy_alone_is_verified_against_the_package_card(tmp_path: Path) -> None:
    from hipose_bop.model.loading import load_trained_network

    copy = _copy_alone(tmp_path, "demo_network.pt")
    network = load_trained_network(copy)
    card = json.loads(PACKAGE_CARD.read_text())
    assert network.sha256 == card["sha256"]
    assert network.verification.startswith("verified") and str(PACKAGE_CARD) in network.verification
    renamed = _copy_alone(tmp_path / "other", "net.pt")  # the shipped format key, same bytes: verified too
    assert load_trained_network(renamed).verification == network.verification


def test_other_checkpoint_sha256_in_printout_and_metadata(tmp_path: Path, lmo_root: Path,
                                                           cli: Callable[..., CliResult]) -> None:
    """An ordinary checkpoint (no card, no shipped claim) loads; the printout and run_summary.json give
    its SHA-256, marked as not verified. Detections that cover the images without a box keep it fast."""
    data = torch.load(SHIPPED_DEMO_NETWORK, weights_only=True)
    del data["format"]
    checkpoint = tmp_path / "model_final.pt"
    torch.save(data, checkpoint)
    sha = hashlib.sha256(checkpoint.read_bytes()).hexdigest()
    common = ("--datasets-root", lmo_root, "--dataset", "lmo", "--checkpoints", checkpoint,
              "--detections", _detections(tmp_path), "--no-progress")
    predicted = cli("predict", *common, "--out-dir", tmp_path / "p")
    assert predicted.rc == 0, predicted.err
    assert f"checkpoint {checkpoint}: sha256 {sha} (not verified: no model card)" in predicted.out
    ran = cli("run", *common, "--out-dir", tmp_path / "r", "--no-eval")
    assert ran.rc == 0, ran.err
    assert f"checkpoint {checkpoint}: sha256 {sha}" in ran.out
    meta = json.loads((tmp_path / "r" / "run_summary.json").read_text())["metadata"]
    assert meta["checkpoints"] == {str(checkpoint): sha}
    assert meta["checkpoint_verification"] == {str(checkpoint): "not verified: no model card"}
