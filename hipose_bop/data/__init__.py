"""BOP dataset layer: reader, dataset parameters, file I/O. GT-info (``hipose_bop.data.gt_info``, it
renders) and the general dataset validator (``hipose_bop.data.validate``) are imported on demand; the
synthetic demo generator is a floor above, in ``hipose_bop.synth``."""

from hipose_bop.data.bop import (
    BopDataset,
    Camera,
    ContinuousSymmetry,
    GtInfo,
    GtInstance,
    Mesh,
    ModelInfo,
    Target,
    load_mesh,
    parse_model_info,
)
from hipose_bop.data.io import BopFormatError, atomic_write, load_json, save_json_atomic
from hipose_bop.data.params import KNOWN_DATASETS, DatasetParams, get_dataset_params

__all__ = [
    "BopDataset",
    "BopFormatError",
    "Camera",
    "ContinuousSymmetry",
    "DatasetParams",
    "GtInfo",
    "GtInstance",
    "KNOWN_DATASETS",
    "Mesh",
    "ModelInfo",
    "Target",
    "atomic_write",
    "get_dataset_params",
    "load_json",
    "load_mesh",
    "parse_model_info",
    "save_json_atomic",
]
