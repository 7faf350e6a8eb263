"""Training: dataset over a (synthetic) BOP split, one step lowers the loss, bitwise resume, CLI, DDP env."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from hipose_bop.model.loading import load_trained_network, make_point_index_builder
from hipose_bop.model.placement import distributed_from_env
from hipose_bop.train.checkpoint import latest_checkpoint, list_checkpoints, load_checkpoint
from hipose_bop.train.config import TrainConfig
from hipose_bop.train.dataset import (
    BopFrameSource,
    CropDataset,
    StepSampler,
    collate_samples,
    split_train_val,
)
from hipose_bop.train.loop import Trainer, build_model, train, train_step


def small_config(root: Path, out_dir: Path, **schedule: int) -> TrainConfig:
    """The demo network shrunk to 64 px crops / 512 points so a CPU step takes about a second."""
    sched = {
        "batch_size": 2,
        "iterations": 2,
        "checkpoint_every": 1,
        "val_every": 100,
        "val_batches": 1,
        "log_every": 1,
    }
    sched.update(schedule)
    return TrainConfig.from_dict(
        {
            "name": "synth_test",
            "device": "cpu",
            "dataset": {
                "root": str(root),
                "name": "synth",
                "obj_ids": [1],
                "crop_size": 64,
                "n_points": 512,
                "num_workers": 0,
                "val_fraction": 0.2,
                "val_max_samples": 2,
            },
            "model": {"preset": "demo", "overrides": {"rndla_k": 8}},
            "optim": {"lr": 1e-3},
            "schedule": sched,
            "logging": {"out_dir": str(out_dir), "tensorboard": False, "progress": False},
        }
    )


def test_dataset_samples_are_seeded_and_labelled(synth_root: Path, tmp_path: Path) -> None:
    cfg = small_config(synth_root, tmp_path)
    source = BopFrameSource(cfg.dataset, [1])
    records = source.instances()
    assert len(records) == 6 and all(r.obj_id == 1 for r in records)
    train_recs, val_recs = split_train_val(records, 0.2, seed=0)
    assert len(val_recs) == 1 and not {(r.scene_id, r.im_id) for r in val_recs} & {
        (r.scene_id, r.im_id) for r in train_recs
    }
    _, net_cfg = build_model(cfg, 1)
    ds = CropDataset(source, train_recs, cfg.dataset, [1], train=True, seed=0,
                     point_index_builder=make_point_index_builder(net_cfg))
    a, b, c = ds[5], ds[5], ds[6]
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)
    assert not torch.equal(a["cld_rgb_nrm"], c["cld_rgb_nrm"])
    assert a["rgb"].shape == (3, 64, 64) and a["cld_rgb_nrm"].shape == (9, 512)
    assert a["code_gt"].shape == (16, 512) and a["mask_gt"].shape == (1, 512)
    vis = a["mask_gt"][0] > 0
    assert 20 < int(vis.sum()) < 512  # the sphere and the background plane are both sampled
    # Synthetic codes: 8 azimuth bits then 8 elevation bits; on the sphere the code is never 0.
    assert torch.all(a["code_gt"][:, vis].sum(0) > 0) and torch.all(a["code_gt"][:, ~vis] == 0)
    batch = collate_samples([a, c])
    assert batch["cld_nei_idx0"].shape == (2, 512, 8) and batch["obj_index"].tolist() == [0, 0]
    # Validation samples: GT box padded x1.5, no augmentation, deterministic.
    val = CropDataset(source, val_recs, cfg.dataset, [1], train=False, seed=0, length=1)
    torch.testing.assert_close(val[0]["rgb"], val[0]["rgb"], rtol=0, atol=0)
    with pytest.raises(ValueError, match="no training instances"):
        CropDataset(source, [], cfg.dataset, [1], train=True, seed=0)
    missing = dataclasses.replace(cfg.dataset, code_labels_dir="no_such_labels")
    with pytest.raises(FileNotFoundError, match="no_such_labels"):
        BopFrameSource(missing, [1]).code_image(0, 0, 0)


def test_step_sampler_indices() -> None:
    assert list(StepSampler(1, 3, 2)) == [2, 3, 4, 5]
    assert list(StepSampler(0, 2, 2, rank=1, world_size=2)) == [2, 3, 6, 7]
    assert len(StepSampler(5, 3, 4)) == 0


def test_one_step_lowers_the_loss_on_a_fixed_batch(synth_root: Path, tmp_path: Path) -> None:
    cfg = small_config(synth_root, tmp_path)
    torch.manual_seed(0)
    model, net_cfg = build_model(cfg, 1)
    source = BopFrameSource(cfg.dataset, [1])
    ds = CropDataset(source, source.instances(), cfg.dataset, [1], train=True, seed=0,
                     point_index_builder=make_point_index_builder(net_cfg))
    batch = collate_samples([ds[0], ds[1]])
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    scaler = torch.amp.GradScaler("cpu", enabled=False)
    model.train()
    from hipose_bop.train.loop import batch_to_loss

    def loss_now() -> float:
        torch.manual_seed(1)  # same dropout masks for both measurements
        with torch.no_grad():
            return float(batch_to_loss(model, batch, config=cfg, n_objects=1)[0].total)

    before = loss_now()
    torch.manual_seed(1)
    terms = train_step(model, batch, optimizer=optimizer, scaler=scaler, config=cfg, n_objects=1,
                       device=torch.device("cpu"))
    assert float(terms.total) == pytest.approx(before, rel=1e-4)
    assert loss_now() < before


def test_one_network_for_several_objects_reads_its_own_head(synth_root: Path, tmp_path: Path) -> None:
    from hipose_bop.train.loop import batch_to_loss

    cfg = small_config(synth_root, tmp_path)
    torch.manual_seed(0)
    model, net_cfg = build_model(cfg, 2)
    source = BopFrameSource(cfg.dataset, [1])
    ds = CropDataset(source, source.instances(), cfg.dataset, [1, 7], train=True, seed=0,
                     point_index_builder=make_point_index_builder(net_cfg))
    batch = collate_samples([ds[0], ds[1]])
    model.eval()
    with torch.no_grad():
        logits = model({k: v for k, v in batch.items() if k not in ("mask_gt", "code_gt", "obj_index")})["logits"]
        terms, mask_logit, code_logit = batch_to_loss(model, batch, config=cfg, n_objects=2)
    assert logits.shape == (2, 34, 512)  # 17 head channels per object
    torch.testing.assert_close(mask_logit[:, 0], logits[:, 0])  # obj_index 0 = first block
    torch.testing.assert_close(code_logit, logits[:, 1:17])
    assert torch.isfinite(terms.total)


def test_resume_is_bitwise_equal_to_an_uninterrupted_run(synth_root: Path, tmp_path: Path) -> None:
    full = train(small_config(synth_root, tmp_path / "full"))
    # "Killed" after step 1 (its checkpoint), then resumed for the last step.
    train(small_config(synth_root, tmp_path / "part", iterations=1))
    assert [p.name for p in list_checkpoints(tmp_path / "part" / "synth_test" / "checkpoints")] == ["step_00000001.pt"]
    resumed = train(small_config(synth_root, tmp_path / "part"), resume=True)
    a = torch.load(full / "model_final.pt", weights_only=True)["model_state_dict"]
    b = torch.load(resumed / "model_final.pt", weights_only=True)["model_state_dict"]
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key
    ck = load_checkpoint(latest_checkpoint(full / "checkpoints"))
    assert ck["step"] == 2 and ck["meta"]["obj_ids"] == [1]
    rows = (resumed / "train.csv").read_text().strip().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["1", "2"]  # no duplicated steps after resume
    full_rows = (full / "train.csv").read_text().strip().splitlines()
    assert rows[-1].split(",")[1] == full_rows[-1].split(",")[1]  # same loss at step 2
    assert (full / "val.csv").read_text().count("\n") == 2  # header + the validation at the end
    net = load_trained_network(full / "model_final.pt")
    assert net.obj_ids == [1] and net.crop_size == 64 and net.n_points == 512 and not net.model.training
    with pytest.raises(ValueError, match="trained for objects"):
        net.logits({}, 2)


def test_trainer_methods_resume_and_save(synth_root: Path, tmp_path: Path) -> None:
    """The Trainer's parts on their own: nothing to resume in a fresh run, a checkpoint and the
    final model after run(), and resume() of a new Trainer returns the checkpoint's step."""
    assert Trainer(small_config(synth_root, tmp_path), [1]).resume() == 0
    run_dir = Trainer(small_config(synth_root, tmp_path, iterations=1), [1]).run()
    assert (run_dir / "model_final.pt").is_file() and (run_dir / "config.yaml").is_file()
    trainer = Trainer(small_config(synth_root, tmp_path), [1])
    assert trainer.resume() == 1 and trainer.local_batch == 2 and trainer.n_bits == 16
    assert load_checkpoint(trainer.save_checkpoint(1))["meta"]["obj_ids"] == [1]
    # A final model whose meta or weights do not fit is refused with one line naming the file.
    final = torch.load(run_dir / "model_final.pt", weights_only=True)
    torch.save({**final, "meta": {"obj_ids": [1]}}, tmp_path / "no_net_config.pt")
    with pytest.raises(ValueError, match="no_net_config.pt: 'meta' lacks 'net_config'"):
        load_trained_network(tmp_path / "no_net_config.pt")
    state = dict(final["model_state_dict"])
    state.pop(next(iter(state)))
    torch.save({**final, "model_state_dict": state}, tmp_path / "short_state.pt")
    with pytest.raises(ValueError, match="short_state.pt: 'meta' / 'model_state_dict' do not describe a HiPose"):
        load_trained_network(tmp_path / "short_state.pt")


def test_checkpoint_rejects_foreign_files(tmp_path: Path) -> None:
    bad = tmp_path / "step_00000001.pt"
    torch.save({"model_state_dict": {}}, bad)
    with pytest.raises(ValueError, match="lacks keys"):
        load_checkpoint(bad)
    (tmp_path / "step_00000002.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable checkpoint"):
        load_checkpoint(tmp_path / "step_00000002.pt")


def test_distributed_env(monkeypatch: pytest.MonkeyPatch) -> None:
    for key in ("RANK", "WORLD_SIZE", "LOCAL_RANK"):
        monkeypatch.delenv(key, raising=False)
    d = distributed_from_env()
    assert (d.rank, d.world_size, d.enabled, d.is_main) == (0, 1, False, True)
    d = distributed_from_env({"RANK": "1", "WORLD_SIZE": "2", "LOCAL_RANK": "1"})
    assert d.enabled and not d.is_main
    with pytest.raises(ValueError, match="RANK"):
        distributed_from_env({"RANK": "2", "WORLD_SIZE": "2"})


def test_cli_train_print_config_and_errors(capsys: pytest.CaptureFixture[str]) -> None:
    from hipose_bop.cli import main

    assert main(["train", "--config", "demo", "--set", "schedule.iterations=7", "--print-config"]) == 0
    assert "iterations: 7" in capsys.readouterr().out
    assert main(["train", "--config", "demo", "--set", "schedule.iterationz=7"]) == 2
    assert "schedule.iterationz" in capsys.readouterr().err


def _ddp_worker(rank: int, root: str, out: str, port: int) -> None:
    os.environ.update(
        {
            "RANK": str(rank),
            "WORLD_SIZE": "2",
            "LOCAL_RANK": str(rank),
            "MASTER_ADDR": "127.0.0.1",
            "MASTER_PORT": str(port),
        }
    )
    torch.set_num_threads(1)
    train(small_config(Path(root), Path(out), iterations=2, batch_size=2))
    torch.distributed.destroy_process_group()


@pytest.mark.slow
def test_two_process_gloo_ddp(synth_root: Path, tmp_path: Path) -> None:
    import torch.multiprocessing as mp

    port = 29500 + int(np.random.default_rng().integers(0, 1000))
    mp.spawn(_ddp_worker, args=(str(synth_root), str(tmp_path), port), nprocs=2, join=True)
    ck = load_checkpoint(latest_checkpoint(tmp_path / "synth_test" / "checkpoints"))
    assert ck["step"] == 2
