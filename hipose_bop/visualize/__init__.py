"""Pictures of pose estimates (floor 5, beside ``eval``): contours over the RGB image coloured by
correctness under MSSD and MSPD, a depth-difference heat map, and a self-contained HTML gallery.

Like the BOP toolkit's ``scripts/vis_poses.py``, but it reuses the evaluation's error tables
(``hipose_bop.eval.bop19.compute_error_tables``) so no error is computed twice, and renders with
``hipose_bop.render.Renderer`` (headless EGL).
"""

from hipose_bop.visualize.gallery import (
    COLORS,
    EstimateView,
    ImageView,
    VisualizeConfig,
    contour_mask,
    estimate_views,
    render_image_panels,
    visualize_results,
)

__all__ = [
    "COLORS",
    "EstimateView",
    "ImageView",
    "VisualizeConfig",
    "contour_mask",
    "estimate_views",
    "render_image_panels",
    "visualize_results",
]
