"""Our BOP19, BOP24 and COCO evaluations against the BOP toolkit's own scripts, on a miniature of every
registry dataset.

``tests/fixtures/oracle_datasets/<name>.json`` was written by ``scripts/oracle/run_bop_toolkit_datasets.py``
(see PROVENANCE.md there): the toolkit's unmodified ``eval_bop19_pose.py``, ``eval_bop24_pose.py``,
``calc_gt_coco.py`` and ``eval_bop22_coco.py`` scored a seeded miniature of the dataset
(``hipose_bop.synth.miniature``, in that dataset's exact layout) with a seeded perturbed results file and
with the GT results files of its ``create_*_results_file_from_gt.py`` (kept in ``results/<name>/``).

Here each miniature is regenerated from the same seed in a temporary folder (once per module), its files are
checked against the fixture's digests (a mismatch is a generator drift, not a scoring difference), and the
same results files are scored with our ``evaluate_bop19``, ``evaluate_bop24`` and ``evaluate_coco`` (GT COCO
files written by our ``write_gt_coco``): every score to 1e-6, the recall of every (error, tau, threshold),
the AP of every (error, threshold, object). Where the toolkit cannot score BOP'19 (the registry's
``bop19_refusal()``), ours must refuse with a message pointing to ``--task bop24``.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import warnings
from pathlib import Path
from typing import Any

import pytest

from hipose_bop.dataset_registry import dataset_entry, known_dataset_names
from hipose_bop.synth.miniature import (
    IMAGE_EXTS,
    image_content_digest,
    results_filenames,
    targets_folder,
    write_miniature,
    write_perturbed_results,
)

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "oracle_datasets"
NAMES = known_dataset_names()
TOL = 1e-6


# The generator's settings of the fixtures (each fixture repeats them; these serve before one exists).
GENERATOR = {"seed": 0, "n_scenes": 1, "images_per_scene": 2}


def _fixture(name: str) -> dict[str, Any]:
    path = FIXTURES / f"{name}.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def _quiet(fn: Any, *args: Any, **kwargs: Any) -> Any:  # the perturbed files hold unknown objects on purpose
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kwargs)


class _Miniature:
    """One regenerated miniature: its root, results folder, fixture and the digests of what was generated."""

    def __init__(self, name: str, root: Path) -> None:
        self.name, self.root = name, root
        self.fixture = _fixture(name)
        entry = dataset_entry(name)
        assert entry is not None
        self.entry = entry
        settings = {k: self.fixture.get(k, v) for k, v in GENERATOR.items()}
        self.dataset_dir = write_miniature(root, name, **settings)
        self.results = root / "results"
        csv, coco = write_perturbed_results(root, name, self.results, seed=settings["seed"])
        self.digests = {f"dataset/{p.relative_to(self.dataset_dir).as_posix()}": _sha256(p)
                        for p in sorted(self.dataset_dir.rglob("*")) if p.is_file()}
        base = targets_folder(root, name)
        if base != self.dataset_dir:  # hbs: the toolkit's targets folder, beside the data
            self.digests.update({f"base/{p.name}": _sha256(p) for p in sorted(base.iterdir())})
        self.digests.update({f"results/{p.name}": _sha256(p) for p in (csv, coco)})
        for path in sorted((FIXTURES / "results" / name).glob("*")):  # the toolkit-made GT results files
            shutil.copy2(path, self.results / path.name)
        self._gt_coco_written = False

    def drift(self) -> list[str]:
        """Generated files whose bytes differ from the fixture's (images: also whose decoded pixels differ)."""
        expected: dict[str, str] = self.fixture["inputs"]
        content: dict[str, str] = self.fixture.get("inputs_content", {})
        problems = [f"missing {k}" for k in sorted(set(expected) - set(self.digests))]
        problems += [f"extra {k}" for k in sorted(set(self.digests) - set(expected))]
        for key in sorted(set(expected) & set(self.digests)):
            if expected[key] == self.digests[key]:
                continue
            path = self.dataset_dir / key.split("/", 1)[1] if key.startswith("dataset/") else None
            if path is not None and path.suffix.lower() in IMAGE_EXTS and key in content \
                    and image_content_digest(path) == content[key]:
                continue  # another encoder build, the same pixels
            problems.append(f"differs {key}")
        return problems

    def write_gt_coco(self) -> None:
        if self._gt_coco_written:
            return
        from hipose_bop.data.gt_coco import GtCocoOptions, write_gt_coco

        for bbox_type in ("amodal", "modal"):
            write_gt_coco(self.root, self.name, self.entry.test_split, GtCocoOptions(bbox_type=bbox_type))
        self._gt_coco_written = True


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def miniatures(tmp_path_factory: pytest.TempPathFactory) -> Any:
    cache: dict[str, _Miniature] = {}

    def get(name: str) -> _Miniature:
        if name not in cache:
            cache[name] = _Miniature(name, tmp_path_factory.mktemp(f"mini_{name}"))
        return cache[name]

    return get


def _with_fixture(mini: _Miniature) -> _Miniature:
    if not mini.fixture:
        pytest.fail(f"{FIXTURES / (mini.name + '.json')}: no oracle fixture; run "
                    f"scripts/oracle/run_bop_toolkit_datasets.py --datasets {mini.name}")
    return mini


def _scored(mini: _Miniature) -> _Miniature:
    _with_fixture(mini)
    drift = mini.drift()
    if drift:
        pytest.skip(f"{mini.name}: the miniature drifted from the fixture ({len(drift)} files, e.g. {drift[:3]}); "
                    "see test_miniature_matches_the_fixture")
    return mini


def test_fixtures_are_small_and_have_provenance() -> None:
    size = sum(p.stat().st_size for p in FIXTURES.rglob("*") if p.is_file())
    assert size < 5_000_000, size
    text = (FIXTURES / "PROVENANCE.md").read_text()
    assert "BOP toolkit: github.com/thodan/bop_toolkit @`" in text and "pycocotools" in text
    assert sorted(p.stem for p in FIXTURES.glob("*.json")) == sorted(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_miniature_matches_the_fixture(miniatures: Any, name: str) -> None:
    mini = _with_fixture(miniatures(name))
    drift = mini.drift()
    assert not drift, (f"{name}: the generator no longer writes the inputs the toolkit scored ({len(drift)} files): "
                       f"{drift[:8]}; rerun scripts/oracle/run_bop_toolkit_datasets.py --datasets {name}")
    fixture = mini.fixture
    assert fixture["bop19_refusal"] == mini.entry.bop19_refusal()
    for result, value in fixture["bop19"].items():  # the toolkit refuses BOP'19 exactly where the registry says
        assert ("error" in value) == (mini.entry.bop19_refusal() is not None), (result, value)


@pytest.mark.parametrize("name", NAMES)
def test_miniature_has_the_registry_layout(miniatures: Any, name: str) -> None:
    """The evaluation stream's files where the registry puts them, at the registry's size, readable by
    ``hipose_bop.data.io`` (PNG, JPEG and the hand-written TIF alike); multi-sensor datasets also hold another
    stream's annotations, which differ (reading the wrong one would change the scores)."""
    from hipose_bop.data.io import load_image, load_json

    mini = miniatures(name)
    entry, split_dir = mini.entry, mini.dataset_dir / mini.entry.test_split
    scenes = sorted(int(p.name) for p in split_dir.iterdir())
    assert set(scenes) <= set(entry.split_scene_ids("test", entry.test_split_type) or ())
    assert len(scenes) == (2 if entry.eval_streams else 1)
    camera = entry.camera_filename(entry.test_split_type)
    assert camera is None or (mini.dataset_dir / camera).is_file()
    for scene_id in scenes:
        scene = split_dir / f"{scene_id:06d}"
        suffix = entry.annotation_suffix("test", entry.test_split_type, scene_id)
        gt = load_json(scene / f"scene_gt{suffix}.json", keys_to_int=True)
        width, height = entry.eval_im_size("test", entry.test_split_type, scene_id)
        stream = entry.eval_stream("test", entry.test_split_type, scene_id)
        for modality in entry.eval_modalities("test", entry.test_split_type, scene_id):
            if stream is not None and entry.sensor(stream[0]).separate_annotations and modality != stream[1]:
                continue  # HOT3D: another modality is another stream
            ext = entry.image_ext(modality, entry.test_split_type, None if stream is None else stream[0])
            folder = entry.image_folder("test", entry.test_split_type, scene_id, modality)
            for im_id in gt:
                image = load_image(scene / folder / f"{im_id:06d}{ext}")
                assert image.shape[:2] == (height, width), (folder, im_id)
                assert image.dtype == ("uint16" if modality == "depth" else "uint8")
        for im_id, instances in gt.items():
            assert 3 <= len(instances) <= 5
            for gt_idx in range(len(instances)):
                mask = load_image(scene / f"mask_visib{suffix}" / f"{im_id:06d}_{gt_idx:06d}.png")
                assert mask.shape == (height, width)
        others = sorted({p.name for p in scene.glob("scene_gt_*.json")} - {f"scene_gt{suffix}.json"}
                        - {p.name for p in scene.glob("scene_gt_info*.json")})
        if entry.is_multi_sensor:
            assert len(others) == 1, others
            assert load_json(scene / others[0], keys_to_int=True) != gt
        else:
            assert others == []


@pytest.mark.parametrize("name", NAMES)
def test_bop19_matches_the_toolkit(miniatures: Any, name: str) -> None:
    from hipose_bop.data import BopFormatError
    from hipose_bop.eval import evaluate_bop19

    mini = _scored(miniatures(name))
    for result, expected in mini.fixture["bop19"].items():
        csv = mini.results / f"{result}.csv"
        if "error" in expected:
            with pytest.raises((BopFormatError, ValueError)) as info:
                _quiet(evaluate_bop19, csv, mini.root, n_workers=1, progress=False)
            assert "--task bop24" in str(info.value)
            continue
        scores = _quiet(evaluate_bop19, csv, mini.root, n_workers=1, progress=False)
        ours = scores.bop_json()
        assert set(ours) == set(expected["scores"])
        for key, value in expected["scores"].items():
            assert ours[key] == pytest.approx(value, abs=TOL), (result, key)
        recalls = {}
        for kind, table in scores.recalls.items():
            for key, recall in table.items():
                parts = dict(kv.split("=") for kv in key.split("_"))
                label = (f"tau={float(parts['tau']):.3f}_" if "tau" in parts else "") + f"th={float(parts['th']):.3f}"
                recalls[f"{kind}/{label}"] = recall
        assert set(recalls) == set(expected["recalls"]) and len(expected["recalls"]) == 120
        for key, value in expected["recalls"].items():
            assert recalls[key] == pytest.approx(value, abs=TOL), (result, key)


@pytest.mark.parametrize("name", NAMES)
def test_bop24_matches_the_toolkit(miniatures: Any, name: str) -> None:
    from hipose_bop.eval.bop24 import evaluate_bop24

    mini = _scored(miniatures(name))
    assert mini.fixture["bop24"], "the toolkit scored no BOP24 file"
    for result, expected in mini.fixture["bop24"].items():
        assert "error" not in expected, (result, expected)
        scores = _quiet(evaluate_bop24, mini.results / f"{result}.csv", mini.root, n_workers=1, progress=False)
        ours = scores.bop_json()
        assert set(ours) == set(expected["scores"])
        for key, value in expected["scores"].items():
            assert ours[key] == pytest.approx(value, abs=TOL), (result, key)
        ap = expected["ap"]
        for kind in ("mssd", "mssd_mm", "mspd"):
            assert len(ap[kind]) == 10
            labels = [f"{t:.3f}" for t in scores.thresholds[kind]]
            for th_text, per_obj in ap[kind].items():
                k = labels.index(th_text)
                for obj, value in per_obj.items():
                    assert scores.ap[kind][int(obj)][k] == pytest.approx(value, abs=TOL), (result, kind, th_text, obj)
        targets = {int(o): n for o, n in ap["num_targets_per_object"].items()}
        assert {o: n for o, n in scores.num_targets_per_object.items() if o in targets} == targets


def _coco_digest(path: Path) -> dict[str, Any]:
    data = json.loads(path.read_text())
    images = [{k: img[k] for k in ("id", "file_name", "width", "height")} for img in data["images"]]
    return {"images_sha256": hashlib.sha256(json.dumps(images, sort_keys=True).encode()).hexdigest(),
            "annotations_sha256": hashlib.sha256(json.dumps(data["annotations"], sort_keys=True).encode()).hexdigest(),
            "n_images": len(images), "n_annotations": len(data["annotations"]),
            "n_ignore": sum(1 for a in data["annotations"] if a.get("ignore")),
            "categories": [c["id"] for c in data["categories"]]}


@pytest.mark.parametrize("name", NAMES)
def test_gt_coco_matches_the_toolkit(miniatures: Any, name: str) -> None:
    mini = _scored(miniatures(name))
    mini.write_gt_coco()
    expected = {k: v for k, v in mini.fixture["gt_coco"].items() if "/" in k}
    assert expected, mini.fixture["gt_coco"]
    split_dir = mini.dataset_dir / mini.entry.test_split
    for key, digest in expected.items():
        path = split_dir / key
        assert path.is_file(), f"we wrote no {key} (toolkit: {digest['n_annotations']} annotations)"
        assert _coco_digest(path) == digest, key


@pytest.mark.parametrize("name", NAMES)
def test_coco_matches_the_toolkit(miniatures: Any, name: str) -> None:
    from hipose_bop.eval.coco import CocoConfig, evaluate_coco

    mini = _scored(miniatures(name))
    mini.write_gt_coco()
    assert results_filenames(name)[1].split(".")[0] in mini.fixture["coco"]
    for result, runs in mini.fixture["coco"].items():
        for key, expected in runs.items():
            assert "error" not in expected, (result, key, expected)
            ann_type, _, bbox_type = key.partition("_")
            config = CocoConfig(ann_type=ann_type, bbox_type=bbox_type or "amodal")
            scores = evaluate_coco(mini.results / f"{result}.json", mini.root, config=config, gt_source="file")
            assert set(scores.scores) == set(expected["scores"])
            for metric, value in expected["scores"].items():
                assert scores.scores[metric] == pytest.approx(value, abs=TOL), (result, key, metric)
