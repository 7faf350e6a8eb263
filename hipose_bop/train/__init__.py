"""HiPose training: typed YAML configs, the crop dataset over a BOP training split, checkpoints
and the training loop (``train(config) -> Path``, one :class:`Trainer` per network). Loading a
trained network for inference is :mod:`hipose_bop.model.loading`."""

from hipose_bop.train.checkpoint import latest_checkpoint, load_checkpoint, save_checkpoint
from hipose_bop.train.config import (
    DatasetConfig,
    LoggingConfig,
    LossConfig,
    ModelConfig,
    OptimConfig,
    ScheduleConfig,
    TrainConfig,
    load_config,
    preset_names,
)
from hipose_bop.train.dataset import BopFrameSource, CropDataset, InstanceRecord, split_train_val
from hipose_bop.train.loop import Trainer, train

__all__ = [
    "BopFrameSource",
    "CropDataset",
    "DatasetConfig",
    "InstanceRecord",
    "LoggingConfig",
    "LossConfig",
    "ModelConfig",
    "OptimConfig",
    "ScheduleConfig",
    "TrainConfig",
    "Trainer",
    "latest_checkpoint",
    "load_checkpoint",
    "load_config",
    "preset_names",
    "save_checkpoint",
    "split_train_val",
    "train",
]
