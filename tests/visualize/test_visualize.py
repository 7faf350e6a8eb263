"""The pose gallery on a tiny generated demo dataset: HTML that parses, pictures in the right places.

The places are checked against the dataset's own GT masks (``mask/``, written by the demo generator),
not against the renderer the gallery uses.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pytest
from matplotlib import colormaps
from scipy import ndimage

from hipose_bop.cli import main
from hipose_bop.data import BopDataset
from hipose_bop.eval.bop19 import compute_error_tables
from hipose_bop.results import PoseEstimate, save_bop19_csv_atomic
from hipose_bop.visualize import COLORS, VisualizeConfig, visualize_results

SHIFT_MM = 100.0


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, dict[tuple[int, int], int]]:
    """A tiny demo dataset and a results CSV: GT poses, except the lowest target object id of each image
    moved 100 mm in x (returned per image)."""
    from hipose_bop.synth import DemoConfig, generate_demo_dataset

    root = tmp_path_factory.mktemp("vis") / "datasets"
    generate_demo_dataset(root, DemoConfig.preset("tiny", seed=5), progress=False)
    ds = BopDataset(root, "demo")
    rows = []
    moved: dict[tuple[int, int], int] = {}
    for target in ds.targets_bop19():
        moved.setdefault((target.scene_id, target.im_id), target.obj_id)
        moved[(target.scene_id, target.im_id)] = min(moved[(target.scene_id, target.im_id)], target.obj_id)
    for target in ds.targets_bop19():
        gt = next(g for g in ds.gt("test", target.scene_id, target.im_id) if g.obj_id == target.obj_id)
        is_moved = moved[(target.scene_id, target.im_id)] == target.obj_id
        t_mm = gt.t_mm + (np.array([SHIFT_MM, 0.0, 0.0]) if is_moved else 0.0)
        rows.append(PoseEstimate(target.scene_id, target.im_id, target.obj_id, 0.9, gt.R, t_mm, 0.5))
    results = save_bop19_csv_atomic(root.parent / "moved_demo-test.csv", rows)
    # The evaluation engine's error tables, computed once; the tests read them from its cache.
    compute_error_tables(results, root, n_workers=1, cache_dir=root.parent / "cache", progress=False)
    return root, results, moved


class _Page(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.rows: list[dict[str, str]] = []
        self.images: list[str] = []
        self.links: list[str] = []
        self.scripts: list[str] = []
        self._in_script = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = {k: v or "" for k, v in attrs}
        if tag == "tr" and a.get("id", "").startswith("im-"):
            self.rows.append(a)
        elif tag == "img":
            self.images.append(a["src"])
        elif tag == "a":
            self.links.append(a["href"])
        elif tag == "script":
            self._in_script = True
            self.scripts.append("")

    def handle_endtag(self, tag: str) -> None:
        if tag == "script":
            self._in_script = False

    def handle_data(self, data: str) -> None:
        if self._in_script:
            self.scripts[-1] += data


def _painted(panel: np.ndarray, color: tuple[int, int, int]) -> np.ndarray:
    return np.all(panel == np.asarray(color, dtype=np.uint8), axis=2)


@pytest.fixture(scope="module")
def gallery(demo: tuple[Path, Path, dict]) -> tuple[Path, list]:
    root, results, _ = demo
    return visualize_results(results, root, root.parent / "gallery", n_workers=1, cache_dir=root.parent / "cache")


def test_gallery_shows_the_right_objects_in_the_right_places(demo: tuple[Path, Path, dict],
                                                             gallery: tuple[Path, list]) -> None:
    root, results, moved = demo
    ds = BopDataset(root, "demo")
    index, rows = gallery

    page = _Page()
    page.feed(index.read_text())
    assert len(page.rows) == len(rows) == 2
    data = json.loads(page.scripts[0])
    assert [(im["scene_id"], im["im_id"]) for im in data["images"]] == [(r.scene_id, r.im_id) for r in rows]
    for src in page.images:
        assert (index.parent / src).is_file()
    json_links = [h for h in page.links if h.endswith(".json")]
    assert len(json_links) == 2 and all((index.parent / h).is_file() for h in json_links)

    for row in rows:
        numbers = json.loads((index.parent / row.errors_path).read_text())
        bad = moved[(row.scene_id, row.im_id)]
        status = {e["obj_id"]: e["status"] for e in numbers["estimates"]}
        assert status[bad] == "none" and {s for o, s in status.items() if o != bad} == {"both"}
        assert numbers["thresholds"] == {"mssd_rel": 0.25, "mspd_px_at_640": 25.0}

        picture = imageio.imread(index.parent / row.image_path)
        rgb = ds.rgb("test", row.scene_id, row.im_id)
        height, width = rgb.shape[:2]
        assert picture.shape == (height, 3 * width, 3)
        gt_panel, est_panel, heat = picture[:, :width], picture[:, width:2 * width], picture[:, 2 * width:]
        gts = ds.gt("test", row.scene_id, row.im_id)
        masks = {g.obj_id: ds.mask("test", row.scene_id, row.im_id, i) for i, g in enumerate(gts)}
        shown = set(status)
        union = np.any([m for o, m in masks.items() if o in shown], axis=0)
        ring = union & ~ndimage.binary_erosion(union, iterations=1)  # outer boundary of the GT silhouettes

        # GT panel: cyan contours lie on the GT silhouettes and cover their outline.
        cyan = _painted(gt_panel, COLORS["gt"])
        assert (cyan & union).sum() / cyan.sum() > 0.99
        assert (cyan & ring).sum() / ring.sum() > 0.9

        # Estimates at the GT pose: green on their own GT silhouettes, outline covered.
        green = _painted(est_panel, COLORS["both"])
        good = np.any([m for o, m in masks.items() if o in shown and o != bad], axis=0)
        assert (green & good).sum() / green.sum() > 0.99
        for obj_id in shown - {bad}:
            m = masks[obj_id]
            own_ring = m & ~ndimage.binary_erosion(m, iterations=1)
            drawn = np.any(est_panel != rgb, axis=2)
            assert (drawn & own_ring).sum() / own_ring.sum() > 0.9, obj_id

        # The moved estimate: red, shifted right by about fx * 100 mm / z pixels from its GT silhouette.
        red = _painted(est_panel, COLORS["none"])
        gt_bad = next(g for g in gts if g.obj_id == bad)
        K = ds.camera("test", row.scene_id, row.im_id).K
        expected_du = K[0, 0] * SHIFT_MM / gt_bad.t_mm[2]
        bad_band = masks[bad] & ~ndimage.binary_erosion(masks[bad], iterations=2)
        du = np.nonzero(red)[1].mean() - np.nonzero(bad_band)[1].mean()
        assert abs(du - expected_du) < 0.15 * expected_du + 3

        moved_box = np.zeros_like(red)
        ys, xs = np.nonzero(red)
        moved_box[ys.min():ys.max() + 1, xs.min():xs.max() + 1] = True
        # Depth difference: estimates at the GT pose sit on the sensor depth (the colour map's middle,
        # ~0 mm); far from every object the panel is the darkened grey image.
        grey = (0.5 * rgb.astype(np.float32).mean(axis=2)).astype(np.uint8)
        middle = np.asarray(colormaps["coolwarm"](0.5)[:3]) * 255
        near_zero = np.linalg.norm(heat.astype(float) - middle, axis=2) < 40
        visible = good & ~moved_box & (ds.depth_mm("test", row.scene_id, row.im_id) > 0)
        assert near_zero[visible].mean() > 0.8
        far = ~ndimage.binary_dilation(union | moved_box, iterations=20)
        assert np.all(heat[far] == grey[far][:, None])


def test_filters_and_cli(demo: tuple[Path, Path, dict], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root, results, _ = demo
    out = tmp_path / "one"
    assert main(["visualize", str(results), "--datasets-root", str(root), "--out", str(out), "--obj-id", "1,2,3",
                 "--worst", "1", "--quiet", "--cache-dir", str(root.parent / "cache")]) == 0
    assert "1 images" in capsys.readouterr().out
    page = _Page()
    page.feed((out / "index.html").read_text())
    data = json.loads(page.scripts[0])
    assert len(data["images"]) == 1 and {e["obj_id"] for e in data["images"][0]["estimates"]} <= {1, 2, 3}
    with pytest.raises(ValueError, match="worst"):
        VisualizeConfig(worst=0)
    assert main(["visualize", str(results), "--datasets-root", str(root), "--out", str(out), "--max-images", "0"]) == 2


_DOM_STUB = """
const data = JSON.parse(process.argv[2]);
const values = JSON.parse(process.argv[3]);
const els = {"gallery-data": {textContent: JSON.stringify(data)}, "f-count": {textContent: ""}};
for (const id of ["f-obj", "f-metric", "f-min", "f-max", "f-worst"]) {
  els[id] = {value: values[id] === undefined ? "" : values[id], addEventListener() {}};
}
if (els["f-metric"].value === "") els["f-metric"].value = "error";
const rows = data.images.map(() => ({style: {display: ""}}));
global.document = {getElementById: (id) => els[id], querySelectorAll: () => rows};
"""


@pytest.mark.skipif(shutil.which("node") is None, reason="needs node to run the gallery's inline JS")
def test_gallery_filters_run(gallery: tuple[Path, list], tmp_path: Path) -> None:
    index, rows = gallery
    page = _Page()
    page.feed(index.read_text())
    data_text, code = page.scripts[0], page.scripts[1]
    script = tmp_path / "filters.js"
    script.write_text(_DOM_STUB + code + "\nconsole.log(JSON.stringify(rows.map((r) => r.style.display)));\n")

    def shown(**values: str) -> list[bool]:
        out = subprocess.run(["node", str(script), data_text, json.dumps(values)], capture_output=True, text=True,
                             check=True).stdout
        return [d == "" for d in json.loads(out)]

    worst_first = max(range(len(rows)), key=lambda i: rows[i].worst_error)
    assert shown() == [True] * len(rows)
    assert shown(**{"f-worst": "1"}) == [i == worst_first for i in range(len(rows))]
    assert shown(**{"f-min": "1e9"}) == [False] * len(rows)
    bad = {e.obj_id for r in rows for e in r.estimates if e.status == "none"}
    # Only correct estimates of one object: below the threshold (error < 1) in every image that shows it.
    good_obj = min({e.obj_id for r in rows for e in r.estimates} - bad)
    assert shown(**{"f-obj": str(good_obj), "f-max": "1"}) == [any(e.obj_id == good_obj for e in r.estimates)
                                                               for r in rows]
    assert shown(**{"f-metric": "mssd_rel", "f-min": "0.25"}) == [any(e.mssd_rel >= 0.25 for e in r.estimates)
                                                                  for r in rows]
