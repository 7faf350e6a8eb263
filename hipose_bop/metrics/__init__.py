"""BOP pose errors, symmetry transformations and literature metrics (layer 4)."""

from hipose_bop.metrics.pose_error import (
    DepthRenderer,
    PointModel,
    add,
    adi,
    as_point_model,
    cus,
    depth_im_to_dist_im,
    estimate_visib_mask_est,
    estimate_visib_mask_gt,
    mspd,
    mssd,
    overlapping_sphere_projections,
    proj,
    re,
    te,
    vsd,
    vsd_from_depths,
)
from hipose_bop.metrics.symmetry import get_symmetry_transformations, symmetries_to_arrays

__all__ = [
    "DepthRenderer",
    "PointModel",
    "add",
    "adi",
    "as_point_model",
    "cus",
    "depth_im_to_dist_im",
    "estimate_visib_mask_est",
    "estimate_visib_mask_gt",
    "get_symmetry_transformations",
    "mspd",
    "mssd",
    "overlapping_sphere_projections",
    "proj",
    "re",
    "te",
    "symmetries_to_arrays",
    "vsd",
    "vsd_from_depths",
]
