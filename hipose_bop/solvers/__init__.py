"""Pose solvers on per-point network outputs: HiPose hierarchical pruning (exact reference and
variants), the classic Kabsch and RANSAC solvers (``solvers.classic``), ICP post-step, a correspondence
simulator and a comparison table. Layer 4: imports geometry, encoding (regions) and, for dataset studies, data."""

from hipose_bop.solvers.classic import (
    IcpConfig,
    RansacConfig,
    ransac_grid,
    refine_icp,
    solve_kabsch,
    solve_ransac,
)
from hipose_bop.solvers.compare import (
    SolverComparison,
    compare_solvers,
    objects_from_dataset,
    simulate_dataset_predictions,
    write_comparison,
)
from hipose_bop.solvers.hierarchical import (
    HierarchicalConfig,
    kabsch_reference,
    solve_hierarchical_arrays,
    solve_reference,
)
from hipose_bop.solvers.prediction import Prediction, PredictionFileError, load_predictions, save_predictions
from hipose_bop.solvers.result import LevelStats, SolverResult
from hipose_bop.solvers.simulate import (
    SIMULATION_PRESETS,
    SimulationConfig,
    SimulationObject,
    calibrate_error_scale,
    get_preset,
    simulate_prediction,
    simulation_object_from_arrays,
)
from hipose_bop.solvers.variants import (
    VARIANT_PRESETS,
    SolverObject,
    SolverVariant,
    expand_variant_names,
    get_variant,
    solve,
    solve_hierarchical,
)

__all__ = [
    "SIMULATION_PRESETS",
    "SimulationConfig",
    "SimulationObject",
    "SolverComparison",
    "calibrate_error_scale",
    "compare_solvers",
    "get_preset",
    "objects_from_dataset",
    "simulate_dataset_predictions",
    "simulate_prediction",
    "simulation_object_from_arrays",
    "write_comparison",
    "HierarchicalConfig",
    "IcpConfig",
    "LevelStats",
    "Prediction",
    "PredictionFileError",
    "RansacConfig",
    "SolverObject",
    "SolverResult",
    "SolverVariant",
    "VARIANT_PRESETS",
    "expand_variant_names",
    "get_variant",
    "kabsch_reference",
    "load_predictions",
    "ransac_grid",
    "refine_icp",
    "save_predictions",
    "solve",
    "solve_hierarchical",
    "solve_hierarchical_arrays",
    "solve_kabsch",
    "solve_ransac",
    "solve_reference",
]
