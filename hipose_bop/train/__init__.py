"""HiPose training: typed YAML configs, the crop dataset over a BOP training split, checkpoints
and the training loop (``train(config) -> Path``)."""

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
from hipose_bop.train.export import TrainedNetwork, load_trained_network
from hipose_bop.train.loop import train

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
    "TrainedNetwork",
    "latest_checkpoint",
    "load_checkpoint",
    "load_config",
    "load_trained_network",
    "preset_names",
    "save_checkpoint",
    "split_train_val",
    "train",
]
