"""End-to-end pipeline (floor 5): predict (crop -> network -> prediction records), solve, run, demo."""

from hipose_bop.pipeline.predict import ImagePredictions, load_image_predictions, load_networks, predict_split
from hipose_bop.pipeline.run import RunConfig, RunSummary, load_run_detections, predict, run, run_label
from hipose_bop.pipeline.solve import SolvedImage, result_csv_name, solve_images, write_results

__all__ = [
    "ImagePredictions",
    "RunConfig",
    "RunSummary",
    "SolvedImage",
    "load_image_predictions",
    "load_networks",
    "load_run_detections",
    "predict",
    "predict_split",
    "result_csv_name",
    "run",
    "run_label",
    "solve_images",
    "write_results",
]
