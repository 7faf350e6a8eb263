"""Paper tables with provenance (layer 5): quoted numbers from baselines/, measured rows from results/.

Main entry: `build_tables(results_dir, baselines_dir, reports_dir, measured=None)`.
"""

from hipose_bop.atomic import write_text_atomic
from hipose_bop.tables.baselines import BaselineFormatError, default_baselines_dir, load_baseline, load_baselines
from hipose_bop.tables.build import TABLE_ORDER, BuildResult, build_tables, markdown_to_html
from hipose_bop.tables.cells import MISSING, Cell, Column, Provenance, Row, Table
from hipose_bop.tables.measured import (
    MeasuredRecord,
    load_measured,
    load_measured_file,
    measured_record_to_dict,
    measured_to_records,
    merge_measured,
    save_measured_atomic,
)
from hipose_bop.tables.render import (
    mode_sentence,
    table_to_cells_csv,
    table_to_csv,
    table_to_latex,
    table_to_markdown,
)

__all__ = [
    "MISSING",
    "TABLE_ORDER",
    "BaselineFormatError",
    "BuildResult",
    "Cell",
    "Column",
    "MeasuredRecord",
    "Provenance",
    "Row",
    "Table",
    "default_baselines_dir",
    "build_tables",
    "load_baseline",
    "load_baselines",
    "load_measured",
    "load_measured_file",
    "markdown_to_html",
    "measured_record_to_dict",
    "measured_to_records",
    "merge_measured",
    "mode_sentence",
    "save_measured_atomic",
    "table_to_cells_csv",
    "table_to_csv",
    "table_to_latex",
    "table_to_markdown",
    "write_text_atomic",
]
