"""Camera models of BOP scene cameras (``hipose_bop.cameras``) against the BOP toolkit / Hand Tracking Toolkit.

The oracle pixels in ``fixtures/htt_projection/cases.json`` come from the toolkit's own path
(``inout.load_scene_camera`` -> ``pose_error_htt.create_camera_model`` -> ``eye_to_window``), written by
``scripts/oracle/run_htt_projection.py`` (see PROVENANCE.md there).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hipose_bop.cameras import N_COEFFS, CameraModel, CameraModelError, camera_model_from_bop

FIXTURE = json.loads((Path(__file__).parent / "fixtures" / "htt_projection" / "cases.json").read_text())
CASES = {case["name"]: case for case in FIXTURE["cases"]}
ABS_TOL_PX = 1e-6
# Beyond this many pixels (a point far outside the polynomial's range, e.g. behind a fisheye whose
# high-order terms blow up to 1e24 px) float64 itself cannot resolve 1e-6 px unless every rounding is the
# toolkit's; there we compare relatively.
FAR_PX = 1e6
FAR_REL_TOL = 1e-12

HTT_CLASS_KIND = {
    "PinholePlaneCameraModel": "pinhole",
    "OpenCVCameraModel": "opencv",
    "OpenCVFullCameraModel": "rational",
    "OVR44CameraModel": "fisheye44",
    "OVR62CameraModel": "fisheye62",
    "OVR624CameraModel": "fisheye624",
}


def _theta_deg(points: np.ndarray) -> np.ndarray:
    return np.degrees(np.arctan2(np.hypot(points[:, 0], points[:, 1]), points[:, 2]))


def _region(points: np.ndarray) -> np.ndarray:
    """Label each point: on the optical axis, in front (< 80 deg), wide (80-100 deg), behind (> 100 deg)."""
    theta = _theta_deg(points)
    labels = np.where(theta < 80.0, "front", np.where(theta <= 100.0, "wide", "behind"))
    return np.where(np.hypot(points[:, 0], points[:, 1]) == 0.0, "axis", labels)


REGION_CASES = [
    (name, region)
    for name, case in CASES.items()
    for region in ("front", "wide", "behind", "axis")
    if (_region(np.asarray(case["points_mm"])) == region).any()
]


def test_fixture_covers_every_model_and_region() -> None:
    assert {case["htt_class"] for case in CASES.values()} == set(HTT_CLASS_KIND)
    names = {case["record"].get("cam_model", {}).get("projection_model_type", "cam_K") for case in CASES.values()}
    assert names == {"cam_K", "PinholePlane", "OpenCV", "Rational", "OculusVisionFishEye",
                     "OculusVisionFishEye62", "OculusVisionFishEye624", "CameraModelType.FISHEYE624"}
    counts = {len(c["record"]["cam_model"]["projection_params"]) for c in CASES.values()
              if c["record"].get("cam_model", {}).get("projection_model_type") == "CameraModelType.FISHEYE624"}
    assert counts == {15, 16}
    regions = {(name, region) for name, region in REGION_CASES}
    for name, case in CASES.items():
        if case["htt_class"].startswith("OVR"):
            assert {(name, r) for r in ("front", "wide", "behind", "axis")} <= regions


@pytest.mark.parametrize(("name", "region"), REGION_CASES, ids=[f"{n}-{r}" for n, r in REGION_CASES])
def test_project_matches_toolkit(name: str, region: str) -> None:
    case = CASES[name]
    points = np.asarray(case["points_mm"], dtype=np.float64)
    expected = np.asarray(case["expected_px"], dtype=np.float64)
    mask = _region(points) == region
    got = camera_model_from_bop(case["record"], name).project(points[mask])
    assert got.shape == (int(mask.sum()), 2) and got.dtype == np.float64
    exp = expected[mask]
    near = np.abs(exp).max(axis=1) <= FAR_PX
    if region in ("front", "axis"):
        assert near.all(), "only wide-angle points and points behind the camera may leave the +-1e6 px window"
    assert np.abs(got - exp)[near].max(initial=0.0) <= ABS_TOL_PX
    far = ~near
    assert (np.abs(got - exp)[far] <= FAR_REL_TOL * np.abs(exp)[far]).all()


@pytest.mark.parametrize("name", sorted(CASES))
def test_intrinsics_match_toolkit(name: str) -> None:
    case = CASES[name]
    cam = camera_model_from_bop(case["record"], name)
    assert cam.kind == HTT_CLASS_KIND[case["htt_class"]]
    assert (cam.fx, cam.fy) == tuple(case["htt_f"]) and (cam.cx, cam.cy) == tuple(case["htt_c"])
    assert len(cam.coeffs) == N_COEFFS[cam.kind]
    if "cam_model" in case["record"]:
        calib = case["record"]["cam_model"]
        assert (cam.width, cam.height) == (calib["image_width"], calib["image_height"])
        assert cam.name == calib["projection_model_type"]
    else:
        assert (cam.width, cam.height) == (None, None)


def test_aria_hack_single_focal() -> None:
    calib = CASES["fisheye624_aria_rgb_15"]["record"]["cam_model"]
    cam = camera_model_from_bop({"cam_model": calib}, "aria")
    f, cx, cy = calib["projection_params"][:3]
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (f, f, cx, cy)
    assert cam.coeffs == tuple(calib["projection_params"][3:])
    sixteen = {**calib, "projection_params": [f, *calib["projection_params"]]}
    same = camera_model_from_bop({"cam_model": sixteen}, "quest-style")
    points = np.asarray(CASES["fisheye624_aria_rgb_15"]["points_mm"])
    np.testing.assert_array_equal(same.project(points), cam.project(points))


@pytest.mark.parametrize("name", [n for n, c in CASES.items() if c["htt_class"].startswith("OVR")])
def test_fisheye_axis_points_land_on_the_principal_point(name: str) -> None:
    cam = camera_model_from_bop(CASES[name]["record"], name)
    axis = np.array([[0.0, 0.0, 700.0], [0.0, 0.0, -700.0], [0.0, 0.0, 0.0], [0.0, -0.0, 1e-300]])
    np.testing.assert_array_equal(cam.project(axis), np.tile([cam.cx, cam.cy], (4, 1)))


def test_pinhole_K_and_flags() -> None:
    cam = camera_model_from_bop(CASES["cam_K_pinhole"]["record"], "lm")
    K = np.asarray(CASES["cam_K_pinhole"]["record"]["cam_K"]).reshape(3, 3)
    assert cam.is_pinhole and not cam.is_fisheye
    assert cam.K is not None and cam.K.shape == (3, 3)
    np.testing.assert_array_equal(cam.K, K)
    plane = camera_model_from_bop(CASES["pinhole_plane"]["record"], "plane")
    assert plane.is_pinhole and plane.K is not None and (plane.width, plane.height) == (640, 480)
    pts = np.asarray(CASES["pinhole_plane"]["points_mm"])
    front = pts[pts[:, 2] > 0]
    h = front @ plane.K.T
    np.testing.assert_allclose(plane.project(front), h[:, :2] / h[:, 2:], rtol=0, atol=1e-9)
    for name in ("fisheye624_quest3_16", "opencv", "rational", "oculus_fisheye44"):
        other = camera_model_from_bop(CASES[name]["record"], name)
        assert not other.is_pinhole and other.K is None
        assert other.is_fisheye == name.startswith(("fisheye", "oculus"))


def test_record_forms_json_and_numpy_agree() -> None:
    K = CASES["cam_K_pinhole"]["record"]["cam_K"]
    flat = camera_model_from_bop({"cam_K": K}, "flat")
    assert camera_model_from_bop({"cam_K": np.reshape(K, (3, 3)).tolist()}, "nested") == flat
    assert camera_model_from_bop({"cam_K": np.reshape(K, (3, 3))}, "numpy") == flat
    calib = CASES["fisheye624_quest3_16"]["record"]["cam_model"]
    as_numpy = {**calib, "projection_params": np.asarray(calib["projection_params"]),
                "image_width": np.int64(calib["image_width"])}
    assert camera_model_from_bop({"cam_model": as_numpy}, "np") == camera_model_from_bop({"cam_model": calib}, "js")
    ints = camera_model_from_bop({"cam_K": [500, 0, 320, 0, 500, 240, 0, 0, 1]}, "ints")
    assert ints.fx == 500.0 and isinstance(ints.fx, float)


def test_project_batch_shapes_and_inputs() -> None:
    case = CASES["fisheye624_16_fx_ne_fy"]
    cam = camera_model_from_bop(case["record"], "q")
    pts = np.asarray(case["points_mm"])[:24]
    flat = cam.project(pts)
    np.testing.assert_array_equal(cam.project(pts.reshape(2, 3, 4, 3)), flat.reshape(2, 3, 4, 2))
    np.testing.assert_array_equal(cam.project(pts[5]), flat[5])
    np.testing.assert_array_equal(cam.project(pts.tolist()), flat)
    np.testing.assert_allclose(cam.project(pts.astype(np.float32)), cam.project(pts.astype(np.float32).astype(float)))
    assert cam.project(np.zeros((0, 3))).shape == (0, 2)
    for bad in (np.zeros((4, 2)), np.zeros(()), np.zeros((3, 4))):
        with pytest.raises(CameraModelError, match=r"points_mm must have shape \(\.\.\., 3\)"):
            cam.project(bad)


# name in the fixture -> (a fragment our message must contain, whether the toolkit also refuses the record)
FIXTURE_ERRORS: dict[str, tuple[str, bool]] = {
    "neither_cam_K_nor_cam_model": ("key 'cam_K' or 'cam_model' is missing", True),
    "both_cam_K_and_cam_model": ("keys 'cam_K' and 'cam_model' must not both be present", True),
    "unknown_model_PinholePlaneCameraModel": ("key 'cam_model/projection_model_type' must be one of", True),
    "unknown_model_KannalaBrandt": ("key 'cam_model/projection_model_type' must be one of", True),
    "fisheye624_14_params": ("key 'cam_model/projection_params' must be a list of 15 numbers (f, cx, cy", True),
    "fisheye624_17_params": ("or 16 numbers (fx, fy, cx, cy, then k1, ..., k6, p1, p2, s1, ..., s4)", True),
    "oculus624_15_params_no_hack": ("key 'cam_model/projection_params' must be a list of 16 numbers", True),
    "pinhole_plane_5_params": ("must be a list of 4 numbers (fx, fy, cx, cy, then no coefficients)", True),
    "pinhole_plane_3_params": ("must be a list of 4 numbers (fx, fy, cx, cy", True),
    "opencv_8_params": ("must be a list of 9 numbers (fx, fy, cx, cy, then k1, k2, k3, p1, p2)", True),
    "missing_image_width": ("key 'cam_model/image_width' is missing", True),
    "missing_projection_params": ("key 'cam_model/projection_params' is missing", True),
    "missing_projection_model_type": ("key 'cam_model/projection_model_type' is missing", True),
    "cam_K_8_numbers": ("key 'cam_K' must be 9 numbers (a row-major 3x3 pinhole matrix)", True),
    # numpy turns the string "608.6" into a number for the toolkit; we refuse it
    "projection_params_not_numbers": ("key 'cam_model/projection_params' must be a list of 15 numbers", False),
}


def test_error_table_covers_fixture() -> None:
    assert {e["name"] for e in FIXTURE["errors"]} == set(FIXTURE_ERRORS)


@pytest.mark.parametrize("error", FIXTURE["errors"], ids=[e["name"] for e in FIXTURE["errors"]])
def test_bad_records_from_fixture(error: dict[str, Any]) -> None:
    fragment, toolkit_refuses = FIXTURE_ERRORS[error["name"]]
    assert error["toolkit_error"].startswith("no error") != toolkit_refuses
    where = f"scene_camera.json: image {error['name']}"
    with pytest.raises(CameraModelError) as info:
        camera_model_from_bop(error["record"], where)
    message = str(info.value)
    assert isinstance(info.value, ValueError)
    assert message.startswith(where + ": ") and fragment in message, message
    assert "\n" not in message and len(message) < len(where) + 400


_GOOD = CASES["fisheye624_aria_rgb_15"]["record"]["cam_model"]
OWN_ERRORS: list[tuple[str, Any, str]] = [
    ("record_not_object", [1, 2, 3], "a scene camera record must be an object; got [1, 2, 3]"),
    ("cam_model_not_object", {"cam_model": "FISHEYE624"}, "key 'cam_model' must be an object with image_width"),
    ("cam_K_skew", {"cam_K": [500.0, 0.5, 320, 0, 500, 240, 0, 0, 1]}, "(no skew); got [500.0, 0.5"),
    ("cam_K_last_row", {"cam_K": [500.0, 0, 320, 0, 500, 240, 0, 0, 2]}, "[fx, 0, cx, 0, fy, cy, 0, 0, 1]"),
    ("cam_K_negative_focal", {"cam_K": [-500.0, 0, 320, 0, 500, 240, 0, 0, 1]}, "positive focal lengths"),
    ("cam_K_nan", {"cam_K": [math.nan, 0, 320, 0, 500, 240, 0, 0, 1]}, "key 'cam_K' must be 9 numbers"),
    ("cam_K_string", {"cam_K": "500 0 320 0 500 240 0 0 1"}, "key 'cam_K' must be 9 numbers"),
    ("cam_K_bools", {"cam_K": [True] * 9}, "key 'cam_K' must be 9 numbers"),
    ("params_inf", {"cam_model": {**_GOOD, "projection_params": [math.inf] * 15}},
     "key 'cam_model/projection_params' must be a list of 15"),
    ("params_nested", {"cam_model": {**_GOOD, "projection_params": [[1.0] * 15]}},
     "key 'cam_model/projection_params' must be a list of 15"),
    ("params_zero_focal", {"cam_model": {**_GOOD, "projection_params": [0.0] + [1.0] * 14}},
     "key 'cam_model/projection_params' must have positive focal lengths"),
    ("width_float", {"cam_model": {**_GOOD, "image_width": 1408.5}},
     "key 'cam_model/image_width' must be a positive integer; got 1408.5"),
    ("height_zero", {"cam_model": {**_GOOD, "image_height": 0}}, "key 'cam_model/image_height' must be a positive"),
    ("model_not_string", {"cam_model": {**_GOOD, "projection_model_type": 624}},
     "key 'cam_model/projection_model_type' must be one of ['CameraModelType.FISHEYE624', 'OculusVisionFishEye'"),
]


@pytest.mark.parametrize(("record", "fragment"), [e[1:] for e in OWN_ERRORS], ids=[e[0] for e in OWN_ERRORS])
def test_bad_records_own(record: Any, fragment: str) -> None:
    with pytest.raises(CameraModelError) as info:
        camera_model_from_bop(record, "f.json: image 3")
    assert str(info.value).startswith("f.json: image 3: ") and fragment in str(info.value), str(info.value)


def test_long_values_are_cut() -> None:
    record = {"cam_model": {**_GOOD, "projection_params": list(range(1000, 1100))}}
    with pytest.raises(CameraModelError) as info:
        camera_model_from_bop(record, "w")
    message = str(info.value)
    assert "got 100 numbers [1000, 1001," in message and message.endswith("...") and len(message) < 400


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"kind": "kannala", "coeffs": ()}, "camera kind must be one of"),
        ({"kind": "fisheye624", "coeffs": (0.0,) * 11}, "needs 12 coefficients (k1, ..., k6, p1, p2, s1, ..., s4)"),
        ({"kind": "pinhole", "coeffs": (), "fx": -1.0}, "focal lengths must be positive"),
        ({"kind": "pinhole", "coeffs": (), "cx": math.nan}, "finite numbers"),
        ({"kind": "pinhole", "coeffs": (), "width": 0}, "image size must be positive integers"),
    ],
)
def test_dataclass_validates(kwargs: dict[str, Any], fragment: str) -> None:
    base: dict[str, Any] = {"fx": 500.0, "fy": 500.0, "cx": 320.0, "cy": 240.0}
    with pytest.raises(CameraModelError, match=fragment.replace("(", r"\(").replace(")", r"\)").replace(".", r"\.")):
        CameraModel(**{**base, **kwargs})
