"""The HiPose network (`docs/method.md` §6): presets, pure-torch RandLA point branch, PSP decoder,
the FFB6D-style fusion network, the original-checkpoint converter, loading a trained network for
inference (``loading``) and the torchrun process placement (``placement``)."""

from hipose_bop.model.convert import (
    CheckpointError,
    ConversionReport,
    compare_state_dict,
    detect_preset,
    extract_state_dict,
    load_checkpoint_file,
    load_original_checkpoint,
    original_to_ours,
    ours_to_original,
    read_key_list,
    save_original_checkpoint,
)
from hipose_bop.model.loading import TrainedNetwork, load_trained_network, make_point_index_builder
from hipose_bop.model.network import (
    HiPoseNet,
    build_network,
    count_parameters,
    synthetic_inputs,
)
from hipose_bop.model.placement import DistInfo, distributed_from_env
from hipose_bop.model.presets import NETWORK_PRESETS, NetworkConfig, get_preset, n_points_for_crop, preset_names
from hipose_bop.model.randla import build_point_indices, knn_indices, point_index_shapes

__all__ = [
    "NETWORK_PRESETS",
    "CheckpointError",
    "ConversionReport",
    "DistInfo",
    "HiPoseNet",
    "NetworkConfig",
    "TrainedNetwork",
    "build_network",
    "build_point_indices",
    "compare_state_dict",
    "count_parameters",
    "detect_preset",
    "distributed_from_env",
    "extract_state_dict",
    "get_preset",
    "knn_indices",
    "load_checkpoint_file",
    "load_original_checkpoint",
    "load_trained_network",
    "make_point_index_builder",
    "n_points_for_crop",
    "original_to_ours",
    "ours_to_original",
    "point_index_shapes",
    "preset_names",
    "read_key_list",
    "save_original_checkpoint",
    "synthetic_inputs",
]
