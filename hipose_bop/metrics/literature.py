"""Deprecated alias (one release) of :mod:`hipose_bop.metrics.add_s_auc`, the ADD(-S) recall and AUC
tables; the name said "literature" next to ``eval.literature``, which evaluates a results CSV."""

import warnings

from hipose_bop.metrics.add_s_auc import (  # noqa: F401
    SYMMETRIC_PRESETS,
    ObjectTable,
    add_recall_table,
    auc_posecnn,
    auc_table,
    symmetric_obj_ids,
)

__all__ = ["SYMMETRIC_PRESETS", "symmetric_obj_ids", "auc_posecnn", "ObjectTable", "add_recall_table", "auc_table"]

warnings.warn("hipose_bop.metrics.literature is deprecated; import hipose_bop.metrics.add_s_auc",
              DeprecationWarning, stacklevel=2)
