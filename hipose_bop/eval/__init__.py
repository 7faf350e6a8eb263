"""Evaluation engines (layer 5): BOP19 localization (error tables, matching, recalls, average recalls),
BOP24 detection (AP, mAP), test targets, literature metrics. Shared by both BOP engines: the table of
error types (``error_types``), the error tables and their cache (``error_tables``), the per-image
workers and their pool (``workers``) and the checks of the inputs (``inputs``).

Names resolve lazily (PEP 562): importing ``hipose_bop.eval.bop19`` in a spawned worker does not pull
in pandas through the literature module (start-up time of every worker)."""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "Bop19Config": "bop19", "Scores": "bop19", "compute_error_tables": "bop19",
    "evaluate_bop19": "bop19", "score_error_tables": "bop19", "write_scores": "bop19",
    "ErrorTables": "error_tables", "ERROR_TYPES": "error_types", "ErrorType": "error_types",
    "default_renderer_factory": "workers",
    "Bop24Config": "bop24", "DetectionScores": "bop24", "evaluate_bop24": "bop24", "write_scores_bop24": "bop24",
    "enumerate_targets_bop19": "targets", "enumerate_targets_bop24": "targets", "write_targets": "targets",
    "LiteratureResult": "literature", "evaluate_literature": "literature",
    "LocalizationScores": "matching", "calc_localization_scores": "matching",
    "match_group_multi_threshold": "matching", "match_poses": "matching", "valid_gt_mask": "matching",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'hipose_bop.eval' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"hipose_bop.eval.{_EXPORTS[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
