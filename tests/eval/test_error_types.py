"""The one table of error types (hipose_bop.eval.error_types) that drives BOP'19 and BOP'24: the table
against the engines' configs, the measurements' shortcuts, the normalisations, the deprecated names."""

from __future__ import annotations

import warnings
from types import SimpleNamespace
from typing import Any

import numpy as np
import pandas as pd
import pytest

from hipose_bop.eval import Bop19Config, bop19, bop24, error_tables, error_types, inputs, workers
from hipose_bop.eval.bop24 import Bop24Config
from hipose_bop.eval.error_types import (
    ERROR_TYPES,
    MEASUREMENTS,
    measurements_of,
    mspd_scale,
    normalised_errors,
    threshold_grid,
)
from hipose_bop.metrics import PointModel


def test_threshold_grid_keeps_the_toolkit_raw_floats() -> None:
    assert threshold_grid(0.05, 0.51, 0.05)[2] == 0.15000000000000002
    assert threshold_grid(5, 51, 5) == tuple(float(v) for v in range(5, 51, 5))


@pytest.mark.parametrize(("names", "config"), [(bop19.ERROR_TYPE_NAMES, Bop19Config()),
                                               (bop24.ERROR_TYPE_NAMES, Bop24Config())])
def test_every_scored_type_has_its_thresholds_in_the_config(names: tuple[str, ...], config: Any) -> None:
    for name in names:
        error_type = ERROR_TYPES[name]
        assert error_type.thresholds(config) == error_type.default_thresholds, name


def test_types_share_measurements() -> None:
    assert measurements_of(bop24.ERROR_TYPE_NAMES) == ("mssd", "mspd")  # mssd and mssd_mm: one measurement
    assert measurements_of(bop19.ERROR_TYPE_NAMES) == tuple(MEASUREMENTS)
    assert ERROR_TYPES["vsd"].columns((0.05, 0.1)) == (("vsd_0", "tau=0.05_"), ("vsd_1", "tau=0.1_"))
    assert ERROR_TYPES["mssd_mm"].columns() == (("mssd_mm", ""),)


class _NoRenders(SimpleNamespace):
    """A pair whose depth maps must not be asked for (the shortcuts answer without rendering)."""

    def image_depth_mm(self) -> np.ndarray:
        raise AssertionError("rendered")

    est_depth_mm = gt_depth_mm = image_depth_mm


def _pair(t_est_mm: list[float], diameter_mm: float = 100.0) -> _NoRenders:
    points = PointModel.from_points(np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0]]))
    return _NoRenders(R_est=np.eye(3), t_est_mm=np.array(t_est_mm), R_gt=np.eye(3), t_gt_mm=np.array([0.0, 0, 1000]),
                      K=np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]), camera_model=None,
                      diameter_mm=diameter_mm, points=points, syms=(np.eye(3)[None], np.zeros((1, 3))), device=None,
                      config=Bop19Config(), vsd_delta_mm=15.0)


def test_shortcuts() -> None:
    far = _pair([500.0, 0, 1000])  # centres 5 diameters apart: no overlap of the projected spheres
    assert error_types.vsd_errors(far) == [1.0] * 10
    assert error_types.mssd_error(far) == [float("inf")]
    assert error_types.mspd_error(far)[0] == pytest.approx(250.0)  # no shortcut: 500 mm at 1 m, f = 500 px
    near = _pair([3.0, 4.0, 1000.0])
    assert error_types.mssd_error(near) == [pytest.approx(5.0)]


def test_normalisations() -> None:
    errors = pd.DataFrame({"scene_id": [0, 1, 2], "obj_id": [1, 2, 1], "mssd_mm": [10.0, 30.0, np.inf],
                           "mspd_px": [6.4, 6.4, 6.4]})
    meta = {"diameters": {1: 100.0, 2: 300.0}, "im_width": 640, "im_widths": {"0": 640, "1": 1280}}
    np.testing.assert_array_equal(normalised_errors(ERROR_TYPES["mssd"], "mssd_mm", errors, meta),
                                  [10.0 / 100.0, 30.0 / 300.0, np.inf])  # divided, as eval_calc_scores
    np.testing.assert_array_equal(normalised_errors(ERROR_TYPES["mssd_mm"], "mssd_mm", errors, meta),
                                  [10.0, 30.0, np.inf])
    np.testing.assert_array_equal(normalised_errors(ERROR_TYPES["mspd"], "mspd_px", errors, meta),
                                  [6.4, 3.2, 6.4])  # scene 2 has no width of its own: the dataset's
    assert normalised_errors(ERROR_TYPES["mspd"], "mspd_px", errors.iloc[:0], meta).shape == (0,)
    np.testing.assert_array_equal(mspd_scale({"im_width": 1280}, [0, 5]), [0.5, 0.5])


def test_moved_names_stay_importable_from_bop19_for_one_release() -> None:
    moved = (("mspd_scale", error_types), ("scene_image_widths", error_tables), ("digest_inputs", error_tables),
             ("dataset_and_split", inputs), ("require_estimates_on_targets", inputs), ("iter_image_errors", workers))
    for name, module in moved:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")  # the project's pytest config ignores DeprecationWarning
            assert getattr(bop19, name) is getattr(module, name)
        assert [w.category for w in caught] == [DeprecationWarning]
        assert f"use {module.__name__}.{name}" in str(caught[0].message)
    assert bop19.ErrorTables is error_tables.ErrorTables
    with pytest.raises(AttributeError):
        bop19.no_such_name  # noqa: B018
