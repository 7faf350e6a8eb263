"""BOP19 evaluation engine (layer 5): error tables, matching, recalls, average recalls."""

from hipose_bop.eval.bop19 import (
    Bop19Config,
    ErrorTables,
    Scores,
    compute_error_tables,
    default_renderer_factory,
    evaluate_bop19,
    score_error_tables,
    write_scores,
)
from hipose_bop.eval.literature import LiteratureResult, evaluate_literature
from hipose_bop.eval.matching import (
    LocalizationScores,
    calc_localization_scores,
    match_group_multi_threshold,
    match_poses,
    valid_gt_mask,
)

__all__ = [
    "Bop19Config",
    "ErrorTables",
    "LiteratureResult",
    "LocalizationScores",
    "Scores",
    "calc_localization_scores",
    "compute_error_tables",
    "default_renderer_factory",
    "evaluate_bop19",
    "evaluate_literature",
    "match_group_multi_threshold",
    "match_poses",
    "score_error_tables",
    "valid_gt_mask",
    "write_scores",
]
