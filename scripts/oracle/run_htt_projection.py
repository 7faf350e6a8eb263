"""Oracle: project seeded points with the BOP toolkit's OWN camera path for ``cam_model`` records (HOT3D) and
record the pixels as the fixture of ``tests/test_cameras.py``.

The toolkit (``scripts/eval_calc_errors.py``, MSPD) reads ``scene_camera.json`` with
``bop_toolkit_lib.inout.load_scene_camera``, builds the camera with
``bop_toolkit_lib.pose_error_htt.create_camera_model`` and projects with the Hand Tracking Toolkit's
``CameraModel.eye_to_window``; this script runs exactly that, in a virtual environment OUTSIDE the repo
(numpy < 2, scipy, typing_extensions, imageio, pypng; the Hand Tracking Toolkit installed from an extracted
snapshot with ``pip install --no-deps``, the toolkit's ``bop_toolkit_lib`` extracted next to it and put on
PYTHONPATH). Neither toolkit's code is copied into the repo.

Writes (under ``--out``, default ``tests/fixtures/htt_projection``):
- ``cases.json``: per camera the scene_camera record (as in the file), the points (camera frame, mm) and
  the toolkit's pixels; per malformed record the exception the toolkit raised;
- ``PROVENANCE.md``: both commits, the commands, the date, the environment and the sha256 of cases.json.

Usage: ``.venv/bin/python scripts/oracle/run_htt_projection.py [--venv /tmp/httvenv] [--work /tmp/htt_oracle]``
(creates the venv when it is missing; a few seconds once it exists).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import hashlib
import json
import math
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]

from hipose_bop.atomic import write_text_atomic  # noqa: E402

HTT_GIT = "/work/.mirror/facebookresearch+hand_tracking_toolkit/repo"
BOP_TOOLKIT_GIT = "/work/.mirror/thodan+bop_toolkit/repo"
VENV_REQUIREMENTS = ["numpy<2", "scipy", "typing_extensions", "imageio", "pypng"]
SEED = 20240611
FAR_PX = 1e6  # as tests/test_cameras.py: beyond this, float64 rounding alone exceeds 1e-6 px

# Plausible calibrations (not real devices): HOT3D Aria RGB / SLAM (FISHEYE624, 15 numbers: f, cx, cy),
# HOT3D Quest 3 (FISHEYE624, 16 numbers), and one camera of every other model the toolkit knows.
CAMERAS: list[dict[str, Any]] = [
    {"name": "cam_K_pinhole", "family": "perspective",
     "record": {"cam_K": [572.4114, 0.0, 325.2611, 0.0, 573.57043, 242.04899, 0.0, 0.0, 1.0],
                "cam_R_w2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_w2c": [0, 0, 0], "depth_scale": 0.1}},
    {"name": "pinhole_plane", "family": "perspective",
     "record": {"cam_model": {"image_width": 640, "image_height": 480, "projection_model_type": "PinholePlane",
                              "projection_params": [615.3, 614.9, 321.7, 238.2]}}},
    {"name": "fisheye624_aria_rgb_15", "family": "fisheye",
     "record": {"cam_model": {"image_width": 1408, "image_height": 1408,
                              "projection_model_type": "CameraModelType.FISHEYE624",
                              "projection_params": [608.6, 703.2, 706.9, 0.3985, -0.3592, -0.2317, 1.6312, -1.9786,
                                                    0.7504, 0.00046, 0.00023, -0.00021, 0.00025, -0.00031, -0.00006]},
                "cam_R_w2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_w2c": [0, 0, 0]}},
    {"name": "fisheye624_aria_slam_15", "family": "fisheye",
     "record": {"cam_model": {"image_width": 640, "image_height": 480,
                              "projection_model_type": "CameraModelType.FISHEYE624",
                              "projection_params": [241.2, 316.7, 237.5, -0.0255, 0.0988, -0.0681, 0.0114, 0.0031,
                                                    -0.0009, -0.0004, 0.0002, 0.0007, -0.0001, 0.0003, 0.00002]}}},
    {"name": "fisheye624_quest3_16", "family": "fisheye",
     "record": {"cam_model": {"image_width": 1280, "image_height": 1024,
                              "projection_model_type": "CameraModelType.FISHEYE624",
                              "projection_params": [451.2, 451.2, 638.4, 509.7, 0.1253, -0.0871, 0.0402, -0.0107,
                                                    0.0013, -0.00005, 0.0006, -0.0003, 0.0011, 0.00009, -0.0004,
                                                    0.00003]}}},
    {"name": "fisheye624_16_fx_ne_fy", "family": "fisheye",
     "record": {"cam_model": {"image_width": 1280, "image_height": 1024,
                              "projection_model_type": "CameraModelType.FISHEYE624",
                              "projection_params": [451.2, 447.9, 641.1, 507.3, 0.0912, -0.0543, 0.0211, -0.0042,
                                                    0.0006, -0.00002, -0.0008, 0.0005, -0.0009, 0.00012, 0.0006,
                                                    -0.00004]}}},
    {"name": "oculus_fisheye624_16", "family": "fisheye",
     "record": {"cam_model": {"image_width": 640, "image_height": 480,
                              "projection_model_type": "OculusVisionFishEye624",
                              "projection_params": [240.1, 240.3, 320.4, 240.8, 0.031, -0.012, 0.004, -0.0007,
                                                    0.00005, -0.000002, 0.0011, -0.0006, 0.0004, -0.00003, 0.0002,
                                                    0.00001]}}},
    {"name": "oculus_fisheye62", "family": "fisheye",
     "record": {"cam_model": {"image_width": 640, "image_height": 480, "projection_model_type": "OculusVisionFishEye62",
                              "projection_params": [238.7, 239.0, 318.9, 241.6, 0.044, -0.021, 0.0061, -0.0009,
                                                    0.0007, -0.0012, 0.00008, -0.000004]}}},
    {"name": "oculus_fisheye44", "family": "fisheye",
     "record": {"cam_model": {"image_width": 640, "image_height": 480, "projection_model_type": "OculusVisionFishEye",
                              "projection_params": [239.5, 239.2, 321.3, 239.9, 0.052, -0.018, 0.0037, -0.0003,
                                                    0.0009, -0.0005, 0.021, -0.004]}}},
    {"name": "opencv", "family": "perspective_distorted",
     "record": {"cam_model": {"image_width": 640, "image_height": 480, "projection_model_type": "OpenCV",
                              "projection_params": [600.2, 601.1, 320.5, 240.3, -0.281, 0.072, 0.0013, 0.0012,
                                                    -0.0008]}}},
    {"name": "rational", "family": "perspective_distorted",
     "record": {"cam_model": {"image_width": 640, "image_height": 480, "projection_model_type": "Rational",
                              "projection_params": [598.4, 598.9, 319.1, 241.2, 0.62, -0.11, 0.0042, 0.0007, -0.0011,
                                                    0.93, 0.087, 0.0051]}}},
]

_FISHEYE_RGB = {"image_width": 1408, "image_height": 1408, "projection_model_type": "CameraModelType.FISHEYE624"}
# Malformed records: the toolkit's exception is recorded; tests/test_cameras.py checks ours names the key.
ERRORS: list[dict[str, Any]] = [
    {"name": "neither_cam_K_nor_cam_model", "record": {"cam_R_w2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "depth_scale": 1.0}},
    {"name": "both_cam_K_and_cam_model",
     "record": {"cam_K": [500.0, 0, 320, 0, 500, 240, 0, 0, 1], "cam_model": CAMERAS[1]["record"]["cam_model"]}},
    {"name": "unknown_model_PinholePlaneCameraModel",
     "record": {"cam_model": {"image_width": 640, "image_height": 480,
                              "projection_model_type": "PinholePlaneCameraModel",
                              "projection_params": [615.3, 614.9, 321.7, 238.2]}}},
    {"name": "unknown_model_KannalaBrandt",
     "record": {"cam_model": {"image_width": 640, "image_height": 480, "projection_model_type": "KannalaBrandtK3",
                              "projection_params": [240.0, 240.0, 320.0, 240.0, 0.1, 0.01, 0.0, 0.0]}}},
    {"name": "fisheye624_14_params",
     "record": {"cam_model": {**_FISHEYE_RGB, "projection_params": [608.6] + [0.1] * 13}}},
    {"name": "fisheye624_17_params",
     "record": {"cam_model": {**_FISHEYE_RGB, "projection_params": [608.6] + [0.1] * 16}}},
    {"name": "oculus624_15_params_no_hack",
     "record": {"cam_model": {**_FISHEYE_RGB, "projection_model_type": "OculusVisionFishEye624",
                              "projection_params": [608.6, 703.2, 706.9] + [0.01] * 12}}},
    {"name": "pinhole_plane_5_params",
     "record": {"cam_model": {"image_width": 640, "image_height": 480, "projection_model_type": "PinholePlane",
                              "projection_params": [615.3, 614.9, 321.7, 238.2, 0.1]}}},
    {"name": "pinhole_plane_3_params",
     "record": {"cam_model": {"image_width": 640, "image_height": 480, "projection_model_type": "PinholePlane",
                              "projection_params": [615.3, 321.7, 238.2]}}},
    {"name": "opencv_8_params",
     "record": {"cam_model": {"image_width": 640, "image_height": 480, "projection_model_type": "OpenCV",
                              "projection_params": [600.2, 601.1, 320.5, 240.3, -0.281, 0.072, 0.0013, 0.0012]}}},
    {"name": "missing_image_width",
     "record": {"cam_model": {"image_height": 1408, "projection_model_type": "CameraModelType.FISHEYE624",
                              "projection_params": CAMERAS[2]["record"]["cam_model"]["projection_params"]}}},
    {"name": "missing_projection_params", "record": {"cam_model": {**_FISHEYE_RGB}}},
    {"name": "missing_projection_model_type",
     "record": {"cam_model": {"image_width": 1408, "image_height": 1408,
                              "projection_params": CAMERAS[2]["record"]["cam_model"]["projection_params"]}}},
    {"name": "cam_K_8_numbers", "record": {"cam_K": [572.4, 0.0, 325.3, 0.0, 573.6, 242.0, 0.0, 0.0]}},
    {"name": "projection_params_not_numbers",
     "record": {"cam_model": {**_FISHEYE_RGB, "projection_params": ["608.6"] + [0.1] * 14}}},
]

# Run in the oracle venv: the toolkit's own reader, camera factory and projection. Argument: the work folder.
DRIVER = r'''
import json, sys, traceback
from pathlib import Path
import numpy as np
from bop_toolkit_lib import inout, pose_error_htt

work = Path(sys.argv[1])
points = json.loads((work / "points.json").read_text())
cams = inout.load_scene_camera(work / "scene_camera.json")
out = {"cases": {}, "errors": {}}
for key, record in sorted(cams.items()):
    name = record["hipose_case"]
    cam = pose_error_htt.create_camera_model(record)
    px = cam.eye_to_window(np.asarray(points[name], dtype=np.float64))
    assert px.dtype == np.float64 and np.isfinite(px).all(), name
    out["cases"][name] = {"htt_class": type(cam).__name__, "f": [float(v) for v in cam.f],
                          "c": [float(v) for v in cam.c], "expected_px": px.tolist()}
for path in sorted((work / "errors").glob("*.json")):
    try:
        cam = pose_error_htt.create_camera_model(inout.load_scene_camera(path)[0])
        result = "no error: " + type(cam).__name__
    except Exception as exc:
        result = f"{type(exc).__name__}: {exc}"
    out["errors"][path.stem] = result
import hand_tracking_toolkit, scipy
out["versions"] = {"python": sys.version.split()[0], "numpy": np.__version__, "scipy": scipy.__version__,
                   "hand_tracking_toolkit_file": hand_tracking_toolkit.__file__}
(work / "expected.json").write_text(json.dumps(out))
'''


def _directions(rng: np.random.Generator, theta_deg: np.ndarray) -> np.ndarray:
    """Unit rays at angles ``theta_deg`` from +Z, random azimuth."""
    theta = np.deg2rad(theta_deg)
    phi = rng.uniform(0.0, 2.0 * math.pi, theta.shape)
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=-1)


def make_points(rng: np.random.Generator, family: str) -> np.ndarray:
    """Camera-frame points (mm) for one camera: in front, wide angles, on the axis, behind the camera."""
    n_front = 24
    if family == "fisheye":
        front = rng.uniform(0.0, 75.0, n_front)
        wide = np.concatenate([rng.uniform(80.0, 100.0, 8), [90.0]])  # around the 90-degree model limit
        behind = np.array([110.0, 120.0, 135.0, 150.0, 165.0, 179.0])
        thetas = np.concatenate([front, wide, behind])
    elif family == "perspective":
        thetas = np.concatenate([rng.uniform(0.0, 45.0, n_front), rng.uniform(60.0, 85.0, 4)])
    else:  # distorted perspective: keep inside the range where the polynomial is meaningful
        thetas = rng.uniform(0.0, 35.0, n_front)
    dist = rng.uniform(100.0, 3000.0, thetas.shape)
    pts = _directions(rng, thetas) * dist[:, None]
    axis = [[0.0, 0.0, 700.0], [0.0, 0.0, 1.5]]
    if family == "fisheye":
        # straight behind, the eye itself, just off the axis (in front and behind), exactly sideways
        axis += [[0.0, 0.0, -700.0], [0.0, 0.0, 0.0], [1e-9, -2e-9, 500.0], [3e-9, 1e-9, -500.0],
                 [250.0, 0.0, 0.0], [0.0, -250.0, 0.0]]
    else:
        # behind the camera (mirrored through the centre) and almost in the camera plane
        axis += [[120.0, -80.0, -900.0], [-40.0, 30.0, -250.0], [300.0, -200.0, 1.0]]
    return np.concatenate([pts, np.asarray(axis)], axis=0)


def _run(cmd: list[str], **kwargs: Any) -> str:
    print("+", " ".join(cmd), flush=True)
    return subprocess.run(cmd, check=True, text=True, capture_output=True, **kwargs).stdout


def _extract(git_dir: str, dest: Path, paths: list[str]) -> str:
    """``git archive HEAD -- paths | tar -x -C dest``; returns the commit."""
    commit = _run(["git", "-C", git_dir, "rev-parse", "HEAD"]).strip()
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    archive = subprocess.run(["git", "-C", git_dir, "archive", commit, "--", *paths], check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return commit


def _ensure_venv(venv: Path) -> Path:
    python = venv / "bin" / "python"
    if not python.exists():
        _run(["python3", "-m", "venv", str(venv)])
    probe = subprocess.run([str(python), "-c", "import numpy, scipy, typing_extensions, imageio, png; "
                            "assert int(numpy.__version__.split('.')[0]) < 2"], capture_output=True)
    if probe.returncode != 0:
        _run([str(python), "-m", "pip", "install", "-q", *VENV_REQUIREMENTS])
    return python


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--venv", default="/tmp/httvenv", help="oracle venv outside the repo (created if missing)")
    parser.add_argument("--htt-git", default=HTT_GIT, help="git dir of facebookresearch/hand_tracking_toolkit")
    parser.add_argument("--bop-toolkit-git", default=BOP_TOOLKIT_GIT, help="git dir of thodan/bop_toolkit")
    parser.add_argument("--work", default="/tmp/htt_oracle", help="scratch folder (replaced)")
    parser.add_argument("--out", default=str(REPO / "tests" / "fixtures" / "htt_projection"))
    args = parser.parse_args()

    work = Path(args.work).resolve()
    if work.exists():
        shutil.rmtree(work)
    (work / "errors").mkdir(parents=True)
    python = _ensure_venv(Path(args.venv).resolve())
    htt_commit = _extract(args.htt_git, work / "htt_src", ["."])
    _run([str(python), "-m", "pip", "install", "-q", "--no-deps", "--force-reinstall", str(work / "htt_src")])
    # bop_toolkit_lib only (its tests/ folder holds data files that are not needed)
    tk_commit = _extract(args.bop_toolkit_git, work / "bop_toolkit_src",
                         ["bop_toolkit_lib", ":(exclude)bop_toolkit_lib/tests"])

    rng = np.random.default_rng(SEED)
    points: dict[str, list[list[float]]] = {}
    scene_camera: dict[str, Any] = {}
    for i, cam in enumerate(CAMERAS):
        points[cam["name"]] = make_points(rng, cam["family"]).tolist()
        scene_camera[str(i)] = {**cam["record"], "hipose_case": cam["name"]}
    (work / "points.json").write_text(json.dumps(points, allow_nan=False))
    (work / "scene_camera.json").write_text(json.dumps(scene_camera, indent=1, allow_nan=False))
    for err in ERRORS:
        (work / "errors" / f"{err['name']}.json").write_text(json.dumps({"0": err["record"]}, allow_nan=False))
    (work / "driver.py").write_text(DRIVER)
    env = {"PYTHONPATH": str(work / "bop_toolkit_src"), "PATH": "/usr/bin:/bin"}
    _run([str(python), str(work / "driver.py"), str(work)], env=env, cwd=str(work))
    expected = json.loads((work / "expected.json").read_text())

    cases = []
    for cam in CAMERAS:
        got = expected["cases"][cam["name"]]
        cases.append({"name": cam["name"], "record": cam["record"], "htt_class": got["htt_class"],
                      "htt_f": got["f"], "htt_c": got["c"], "points_mm": points[cam["name"]],
                      "expected_px": got["expected_px"]})
    errors = [{"name": e["name"], "record": e["record"], "toolkit_error": expected["errors"][e["name"]][:300]}
              for e in ERRORS]
    fixture = {"htt_commit": htt_commit, "bop_toolkit_commit": tk_commit, "seed": SEED, "cases": cases,
               "errors": errors}
    text = json.dumps(fixture, indent=None, separators=(",", ":"), allow_nan=False) + "\n"
    out = Path(args.out)
    write_text_atomic(out / "cases.json", text)
    sha = hashlib.sha256(text.encode()).hexdigest()

    # Our implementation against the fixture, for the record.
    from hipose_bop.cameras import camera_model_from_bop

    worst, worst_rel, n_far = 0.0, 0.0, 0
    for case in cases:
        ours = camera_model_from_bop(case["record"], case["name"]).project(case["points_mm"])
        exp = np.asarray(case["expected_px"])
        diff = np.abs(ours - exp)
        near = np.abs(exp).max(axis=1) <= FAR_PX
        worst = max(worst, float(diff[near].max(initial=0.0)))
        worst_rel = max(worst_rel, float((diff[~near] / np.abs(exp[~near])).max(initial=0.0)))
        n_far += int((~near).sum())
    n_points = sum(len(c["points_mm"]) for c in cases)
    v = expected["versions"]
    cmd = " ".join(["--venv", args.venv, "--work", args.work])
    provenance = f"""# Provenance of cases.json

Pixels of the BOP toolkit's own camera path for `scene_camera` records: `bop_toolkit_lib.inout.load_scene_camera`
-> `bop_toolkit_lib.pose_error_htt.create_camera_model` -> Hand Tracking Toolkit `CameraModel.eye_to_window`
(as `scripts/eval_calc_errors.py` does for MSPD). {len(cases)} cameras, {n_points} points (seed {SEED}),
{len(errors)} malformed records with the toolkit's exception.

- Hand Tracking Toolkit: github.com/facebookresearch/hand_tracking_toolkit commit `{htt_commit}`
  (installed with `pip install --no-deps` from `git archive`)
- BOP toolkit: github.com/thodan/bop_toolkit commit `{tk_commit}` (`bop_toolkit_lib/`, on PYTHONPATH)
- Environment: Python {v["python"]}, numpy {v["numpy"]}, scipy {v["scipy"]} (venv `{args.venv}`)
- Date: {_dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")}
- sha256 of cases.json: `{sha}`
- hipose_bop.cameras vs this fixture when it was written: max abs difference {worst:.3g} px over the points
  whose pixels lie within {FAR_PX:.0e} px; max relative difference {worst_rel:.3g} over the other {n_far}
  (wide-angle / behind-camera points where the distortion polynomials blow up, up to ~1e24 px)

Commands:

```
.venv/bin/python scripts/oracle/run_htt_projection.py {cmd}
# which runs:
python3 -m venv {args.venv}   # if missing
{args.venv}/bin/python -m pip install {" ".join(repr(r) if "<" in r else r for r in VENV_REQUIREMENTS)}   # if missing
git -C <hand_tracking_toolkit> archive HEAD | tar -x -C {args.work}/htt_src
{args.venv}/bin/python -m pip install --no-deps --force-reinstall {args.work}/htt_src
git -C <bop_toolkit> archive HEAD -- bop_toolkit_lib ':(exclude)bop_toolkit_lib/tests' \\
    | tar -x -C {args.work}/bop_toolkit_src
PYTHONPATH={args.work}/bop_toolkit_src {args.venv}/bin/python {args.work}/driver.py {args.work}
```
"""
    write_text_atomic(out / "PROVENANCE.md", provenance)
    print(f"wrote {out / 'cases.json'} ({len(text) / 1024:.1f} KiB, sha256 {sha[:12]}); "
          f"ours vs toolkit: max {worst:.3g} px (|px| <= {FAR_PX:.0e}), max relative {worst_rel:.3g} ({n_far} far)")


if __name__ == "__main__":
    main()
