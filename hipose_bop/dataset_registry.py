"""The one home of every BOP dataset fact: the registry (name -> :class:`DatasetEntry`).

Every value is the BOP toolkit's (``bop_toolkit_lib/dataset_params.py``, ``scripts/eval_bop19_pose.py``,
``scripts/eval_bop24_pose.py`` and ``scripts/eval_calc_errors.py`` at commit
``cea62d651c7e395b2e1962b9749e4e89693c6ac4``; ``docs/datasets.md`` lists them per dataset). Nothing else in
the package writes a dataset's object ids, symmetric ids, image sizes, camera files, sensors, extensions,
VSD delta or estimate cap: it asks this table (``tests/test_architecture.py`` checks that).

Adding a dataset is one entry in ``_ENTRIES`` plus its oracle fixture (``docs/datasets.md``, "Adding a dataset").

Terms, as the toolkit's:
- *split* is ``train`` / ``val`` / ``test``, *split type* an optional suffix of the split folder
  (``test_primesense``, ``train_pbr``); :meth:`DatasetEntry.split_folder` and :func:`parse_split_folder`
  go between the two;
- a *sensor* (BOP-Industrial, HOT3D) has modalities (``rgb``, ``gray``, ``depth``, ``gray1`` ...); its
  annotation files carry a suffix (``scene_gt_photoneo.json``; per modality for HOT3D,
  ``scene_gt_gray1.json``), and the evaluation reads one (sensor, modality) per scene.

This module is pure data (standard library only, floor 1), so every floor may read it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

__all__ = [
    "ALL_ERROR_TYPES",
    "BOP24_MAX_ESTIMATES_DEFAULT",
    "DatasetEntry",
    "SensorSpec",
    "SceneStream",
    "REGISTRY",
    "dataset_entry",
    "known_dataset_names",
    "parse_split_folder",
]

# bop_toolkit dataset_params.get_split_params: the error types of a classic dataset.
ALL_ERROR_TYPES: tuple[str, ...] = ("ad", "add", "adi", "vsd", "mssd", "mspd", "cus", "proj")
_NO_DEPTH_ERROR_TYPES: tuple[str, ...] = ("ad", "add", "adi", "mssd", "mspd")
# eval_bop24_pose.py / eval_calc_errors.py: estimates kept per image in 6D detection.
BOP24_MAX_ESTIMATES_DEFAULT = 100

Size = tuple[int, int]  # (W, H) in pixels


@dataclass(frozen=True)
class SensorSpec:
    """One sensor of a multi-sensor dataset: its modalities with their file extension and image size.

    ``separate_annotations``: annotation files per modality (HOT3D: ``scene_gt_gray1.json``, images in
    ``gray1/``) instead of per sensor (``scene_gt_photoneo.json``, images in ``rgb_photoneo/``)."""

    name: str
    exts: Mapping[str, str]  # modality -> extension (".png")
    im_size: Mapping[str, Size]  # modality -> (W, H)
    separate_annotations: bool = False

    @property
    def modalities(self) -> tuple[str, ...]:
        return tuple(self.exts)

    def annotation_suffix(self, modality: str) -> str:
        """The suffix of the annotation files (``scene_gt{suffix}.json``, ``mask_visib{suffix}/``)."""
        return f"_{modality}" if self.separate_annotations else f"_{self.name}"

    def image_folder(self, modality: str, flat_folders: bool) -> str:
        """The scene sub-folder of ``modality``'s images (``rgb_photoneo``; HOT3D: ``rgb``)."""
        return modality if flat_folders else f"{modality}_{self.name}"


@dataclass(frozen=True)
class SceneStream:
    """The evaluation (sensor, modality) of a range of scene ids, per split (HOT3D: Quest3 vs Aria)."""

    sensor: str
    modality: str
    scene_ids: Mapping[str, tuple[int, ...]]  # split -> scene ids


@dataclass(frozen=True)
class DatasetEntry:
    """Every static fact of one BOP dataset (the toolkit's ``dataset_params``).

    Splits are keyed by ``split`` or ``split/split_type`` (the more specific key wins). Image sizes are
    (W, H). ``vsd_delta_mm`` is None where the toolkit has no VSD delta for the dataset, so BOP'19 (which
    always scores VSD) cannot score it."""

    name: str
    display_name: str
    obj_ids: tuple[int, ...]
    symmetric_obj_ids: tuple[int, ...]
    scene_ids: Mapping[str, tuple[int, ...] | None]  # None: the scenes present on disk
    im_size: Mapping[str, Size]  # classic datasets; multi-sensor ones read their sensors' sizes
    folder: str = ""  # the dataset folder under the datasets root (hbs reads hb/); "" = name
    test_split_type: str | None = None
    default_split_types: Mapping[str, str] = field(default_factory=dict)  # split -> split type
    camera_file: str | None = "camera.json"  # {split_type} is replaced by the sensor type; None: no file
    modalities: tuple[str, ...] = ("rgb", "depth")
    exts: Mapping[str, str] = field(default_factory=dict)  # modality or "modality/split_type" -> ext
    sensors: tuple[SensorSpec, ...] = ()
    eval_sensor: str | None = None
    eval_modality: str | None = None
    eval_streams: tuple[SceneStream, ...] = ()  # per-scene evaluation streams (HOT3D)
    flat_image_folders: bool = False  # HOT3D: images in {modality}/, not {modality}_{sensor}/
    supported_error_types: tuple[str, ...] = ALL_ERROR_TYPES
    vsd_delta_mm: float | None = 15.0
    bop24_max_estimates_per_image: int = BOP24_MAX_ESTIMATES_DEFAULT
    depth_range_mm: tuple[float, float] | None = None  # camera-object distances of the test split
    full_model_type: str | None = None  # tless: models_cad/ for the full models
    literature_symmetric_obj_ids: tuple[int, ...] | None = None  # HiPose/PoseCNN ADD(-S) set, where it differs
    in_hipose_paper: bool = False  # HiPose (CVPR 2024) reports on it: its literature tables and configs
    obj_names: Mapping[int, str] = field(default_factory=dict)
    guessed: tuple[str, ...] = ()  # facts of a generic entry that were guessed, not read (``inspect``)

    # ------------------------------------------------------------------ splits
    @property
    def dataset_folder(self) -> str:
        return self.folder or self.name

    @property
    def is_multi_sensor(self) -> bool:
        return bool(self.sensors)

    @property
    def test_split(self) -> str:
        """The folder of the test split the BOP challenge evaluates (``test_primesense`` for T-LESS)."""
        return self.split_folder("test", self.test_split_type)

    def default_split_type(self, split: str) -> str | None:
        return self.default_split_types.get(split)

    def split_folder(self, split: str, split_type: str | None = None) -> str:
        return f"{split}_{split_type}" if split_type else split

    def _lookup(self, table: Mapping[str, object], split: str, split_type: str | None) -> object:
        split_type = split_type or self.default_split_type(split)
        if split_type is not None and f"{split}/{split_type}" in table:
            return table[f"{split}/{split_type}"]
        if split_type is not None and f"*/{split_type}" in table:
            return table[f"*/{split_type}"]
        if split in table:
            return table[split]
        if "*" in table:
            return table["*"]
        raise KeyError(f"dataset {self.name!r} has no split {self.split_folder(split, split_type)!r}")

    def split_scene_ids(self, split: str, split_type: str | None = None) -> tuple[int, ...] | None:
        """Scene ids of a split (None: whatever is present); the toolkit forces 0..49 for PBR, once the
        split itself is known (KeyError for a split the dataset does not have)."""
        value = self._lookup(self.scene_ids, split, split_type)
        if split_type == "pbr" and self.name not in _PBR_KEEPS_SCENE_IDS:
            return tuple(range(50))
        return None if value is None else tuple(value)  # type: ignore[arg-type]

    def classic_im_size(self, split: str, split_type: str | None = None) -> Size:
        return self._lookup(self.im_size, split, split_type)  # type: ignore[return-value]

    # ------------------------------------------------------------------ sensors and streams
    def sensor(self, name: str) -> SensorSpec:
        for spec in self.sensors:
            if spec.name == name:
                return spec
        raise KeyError(f"dataset {self.name!r} has no sensor {name!r} (known: {[s.name for s in self.sensors]})")

    def uses_sensors(self, split_type: str | None) -> bool:
        """Whether a split is in the multi-sensor layout (PBR splits of xyzibd/itoddmv are classic)."""
        return self.is_multi_sensor and not (split_type == "pbr" and self.name in _CLASSIC_PBR)

    def eval_stream(self, split: str, split_type: str | None, scene_id: int) -> tuple[str, str] | None:
        """The (sensor, modality) the evaluation reads in a scene; None for the classic layout."""
        if not self.uses_sensors(split_type):
            return None
        if self.eval_streams:
            for stream in self.eval_streams:  # a scene id names its stream whatever the split, as the toolkit
                if any(scene_id in ids for ids in stream.scene_ids.values()):
                    return stream.sensor, stream.modality
            raise KeyError(f"scene {scene_id} of {self.name}/{self.split_folder(split, split_type)} belongs to no "
                           f"evaluation stream ({', '.join(s.sensor for s in self.eval_streams)})")
        assert self.eval_sensor is not None and self.eval_modality is not None
        return self.eval_sensor, self.eval_modality

    def eval_im_size(self, split: str, split_type: str | None, scene_id: int) -> Size:
        """(W, H) of the images the evaluation reads in a scene (MSPD's 640/W factor uses W)."""
        stream = self.eval_stream(split, split_type, scene_id)
        if stream is None:
            return self.classic_im_size(split, split_type)
        sensor, modality = stream
        return self.sensor(sensor).im_size[modality]

    def annotation_suffix(self, split: str, split_type: str | None, scene_id: int) -> str:
        """``""`` (classic) or the suffix of the evaluation stream's files (``_photoneo``, ``_gray1``)."""
        stream = self.eval_stream(split, split_type, scene_id)
        return "" if stream is None else self.sensor(stream[0]).annotation_suffix(stream[1])

    def image_folder(self, split: str, split_type: str | None, scene_id: int, modality: str) -> str:
        """The scene sub-folder of one modality of the evaluation stream (``depth``, ``depth_xyz``)."""
        stream = self.eval_stream(split, split_type, scene_id)
        if stream is None:
            return modality
        return self.sensor(stream[0]).image_folder(modality, self.flat_image_folders)

    def image_ext(self, modality: str, split_type: str | None, sensor: str | None = None) -> str:
        """The file extension of a modality (``.tif`` for ITODD gray/depth, ``.jpg`` for PBR/HANDAL rgb)."""
        if sensor is not None:
            return self.sensor(sensor).exts[modality]
        if split_type is not None:
            for key in (f"{modality}/{split_type}", f"*/{split_type}" if modality == "rgb" else ""):
                if key and key in self.exts:
                    return self.exts[key]
            if split_type == "pbr" and modality == "rgb":
                return ".jpg"  # dataset_params: the PBR images are JPG for every dataset
        return self.exts.get(modality, ".png")

    def eval_modalities(self, split: str, split_type: str | None, scene_id: int) -> tuple[str, ...]:
        stream = self.eval_stream(split, split_type, scene_id)
        if stream is None:
            return self.modalities
        return self.sensor(stream[0]).modalities

    def has_depth(self, split: str, split_type: str | None, scene_id: int) -> bool:
        return "depth" in self.eval_modalities(split, split_type, scene_id)

    # ------------------------------------------------------------------ cameras and tasks
    def camera_filename(self, split_type: str | None = None) -> str | None:
        """The dataset-level camera file (``camera_primesense.json``), None where the dataset has none."""
        if self.camera_file is None:
            return None
        if "{split_type}" in self.camera_file:
            cam_type = split_type if split_type not in (None, "pbr") else self.test_split_type
            return self.camera_file.format(split_type=cam_type)
        return self.camera_file

    def supports(self, error_type: str) -> bool:
        return error_type in self.supported_error_types

    def bop19_refusal(self) -> str | None:
        """Why BOP'19 (VSD + MSSD + MSPD) cannot score this dataset as the toolkit does; None if it can."""
        if not self.supports("vsd"):
            return (f"dataset {self.name} has no VSD in the BOP toolkit (error types: "
                    f"{', '.join(self.supported_error_types)}): score it with --task bop24")
        if self.vsd_delta_mm is None:
            return (f"dataset {self.name} has no VSD delta in the BOP toolkit's eval_bop19_pose.py, which "
                    "stops on it: score it with --task bop24")
        return None

    @property
    def literature_symmetric(self) -> tuple[int, ...]:
        """Symmetric objects for the literature's ADD(-S) (HiPose's ``*_symmetry_obj``)."""
        if self.literature_symmetric_obj_ids is not None:
            return self.literature_symmetric_obj_ids
        return self.symmetric_obj_ids


_CLASSIC_PBR = frozenset({"xyzibd", "itoddmv"})  # dataset_params: "PBR data is in classical BOP format"
_PBR_KEEPS_SCENE_IDS = frozenset({"xyzibd"})  # dataset_params: the only exception to PBR scenes 0..49


def _r(first: int, last: int) -> tuple[int, ...]:
    """Ids first..last, both included (the toolkit writes range(first, last + 1))."""
    return tuple(range(first, last + 1))


_VGA: Size = (640, 480)
_ITODD_SYMMETRIC = (2, 3, 4, 5, 7, 8, 9, 11, 12, 14, 17, 18, 19, 23, 24, 25, 27, 28)
_HB_SIZES: Mapping[str, Size] = {"*/pbr": (640, 480), "*/primesense": (640, 480), "*/kinect": (1920, 1080)}
_XYZIBD_VAL = (0, 5, 10, 15, 20, 25, 30, 35, 40, 45, 50, 55, 60, 65, 70)
_XYZIBD_PBR_MISSING = (6, 7, 8, 18, 19, 20)
_HOT3D_SCENES = {"test_quest3": _r(1288, 1848), "test_aria": _r(3365, 3831),
                 "train_quest3": _r(0, 1287), "train_aria": _r(1849, 3364)}


def _sensor(name: str, exts: Mapping[str, str], size: Size) -> SensorSpec:
    """A sensor whose modalities share one image size (every BOP-Industrial sensor)."""
    return SensorSpec(name, exts, {modality: size for modality in exts})


_PNG_GRAY_DEPTH = {"gray": ".png", "depth": ".png"}


def _classic(name: str, display: str, obj_ids: tuple[int, ...], symmetric: tuple[int, ...],
             scene_ids: Mapping[str, tuple[int, ...] | None], **kwargs: object) -> DatasetEntry:
    kwargs.setdefault("im_size", {"*": _VGA})
    return DatasetEntry(name=name, display_name=display, obj_ids=obj_ids, symmetric_obj_ids=symmetric,
                        scene_ids=scene_ids, **kwargs)  # type: ignore[arg-type]


_ENTRIES: tuple[DatasetEntry, ...] = (
    _classic("lm", "LM (Linemod)", _r(1, 15), (3, 7, 10, 11), {"*": _r(1, 15)},
             depth_range_mm=(600.90, 1102.35)),
    _classic("lmo", "LM-O (Linemod-Occluded)", (1, 5, 6, 8, 9, 10, 11, 12), (10, 11),
             {"train": (1, 5, 6, 8, 9, 10, 11, 12), "test": (2,)}, depth_range_mm=(346.31, 1499.84),
             in_hipose_paper=True,
             obj_names={1: "ape", 5: "can", 6: "cat", 8: "driller", 9: "duck", 10: "eggbox", 11: "glue",
                        12: "holepuncher"}),
    _classic("tless", "T-LESS", _r(1, 30), _r(1, 30),
             {"train": _r(1, 30), "train/synthetless": (1,), "test": _r(1, 20)},
             im_size={"train/primesense": (400, 400), "train/kinect": (400, 400), "train/canon": (1900, 1900),
                      "train/render_reconst": (1280, 1024), "train/pbr": (720, 540),
                      "train/synthetless": (400, 400), "test/primesense": (720, 540),
                      "test/kinect": (720, 540), "test/canon": (2560, 1920)},
             test_split_type="primesense",
             default_split_types={"train": "primesense", "val": "primesense", "test": "primesense"},
             camera_file="camera_{split_type}.json", full_model_type="cad", depth_range_mm=(649.89, 940.04),
             in_hipose_paper=True),
    _classic("tudl", "TUD-L (TU Dresden Light)", _r(1, 3), (), {"*": _r(1, 3)},
             default_split_types={"train": "render"}, depth_range_mm=(569.88, 1995.27)),
    _classic("tyol", "TYO-L (Toyota Light)", _r(1, 21),
             (3, 4, 5, 6, 7, 8, 10, 11, 12, 13, 15, 16, 17, 18, 19, 21), {"*": _r(1, 21)},
             depth_range_mm=(499.57, 1246.07)),
    _classic("ruapc", "RU-APC (Rutgers APC)", _r(1, 14), (8, 9, 12, 13), {"*": _r(1, 14)},
             depth_range_mm=(594.41, 739.12)),
    _classic("icmi", "IC-MI (Tejani et al.)", _r(1, 6), (1, 2, 6), {"*": _r(1, 6)},
             depth_range_mm=(509.12, 1120.41)),
    _classic("icbin", "IC-BIN (Doumanoglou et al.)", (1, 2), (1,), {"train": _r(1, 2), "test": _r(1, 3)},
             depth_range_mm=(454.56, 1076.29)),
    _classic("itodd", "ITODD (MVTec)", _r(1, 28), _ITODD_SYMMETRIC, {"train": (), "val": (1,), "test": (1,)},
             im_size={"*": (1280, 960)}, modalities=("gray", "depth"),
             exts={"gray": ".tif", "depth": ".tif", "gray/pbr": ".png", "depth/pbr": ".png"},
             vsd_delta_mm=5.0, depth_range_mm=(638.38, 775.97)),
    DatasetEntry(
        name="itoddmv", display_name="ITODD-MV (MVTec, multi-view)", obj_ids=_r(1, 28),
        symmetric_obj_ids=_ITODD_SYMMETRIC, scene_ids={"test": (1,), "val": (1,), "train": tuple(range(50))},
        im_size={"*": (1280, 960)}, modalities=("gray", "depth"),
        sensors=(_sensor("3dlong", {"gray": ".tif", "depth": ".tif"}, (1280, 960)),
                 *(_sensor(f"cam{i}", {"gray": ".tif"}, (4224, 2838)) for i in range(3))),
        eval_sensor="3dlong", eval_modality="gray", supported_error_types=_NO_DEPTH_ERROR_TYPES,
        vsd_delta_mm=None, depth_range_mm=(638.38, 775.97)),
    _classic("hb", "HB (HomebrewedDB)", _r(1, 33), (6, 10, 11, 12, 13, 14, 18, 24, 29),
             {"train": (), "val": _r(1, 13), "test": _r(1, 13)}, im_size=_HB_SIZES,
             test_split_type="primesense",
             default_split_types={"train": "primesense", "val": "primesense", "test": "primesense"},
             camera_file="camera_{split_type}.json", depth_range_mm=(438.24, 1416.97)),
    _classic("hbs", "HB-S (HomebrewedDB, BOP'19 subset)",
             (1, 3, 4, 8, 9, 10, 12, 15, 17, 18, 19, 22, 23, 29, 32, 33), (10, 12, 18, 29),
             {"train": (), "val": (3, 5, 13), "test": (3, 5, 13)}, im_size=_HB_SIZES, folder="hb",
             test_split_type="primesense",
             default_split_types={"train": "primesense", "val": "primesense", "test": "primesense"},
             camera_file="camera_{split_type}.json", vsd_delta_mm=None, depth_range_mm=(438.24, 1416.97)),
    _classic("ycbv", "YCB-V (YCB-Video)", _r(1, 21), (1, 13, 14, 16, 18, 19, 20, 21),
             {"train/real": (*range(48), *range(60, 92)), "*/pbr": None, "train/synt": tuple(range(80)),
              "test": _r(48, 59)},
             default_split_types={"train": "real"}, camera_file="camera_uw.json",
             depth_range_mm=(612.92, 1243.59), literature_symmetric_obj_ids=(13, 16, 19, 20, 21),
             in_hipose_paper=True),
    _classic("hope", "HOPE", _r(1, 28), (), {"train": (), "val": _r(1, 10), "test": _r(1, 40)},
             im_size={"*": (1920, 1080)}),
    _classic("hopev2", "HOPEv2", _r(1, 28), (), {"train": (), "val": _r(1, 10), "test": _r(1, 47)},
             im_size={"*": (1920, 1080)}, vsd_delta_mm=None),
    _classic("handal", "HANDAL", _r(1, 40), (26, 35, 36, 37, 38, 39, 40),
             {"train": (), "val": _r(1, 10), "test": _r(11, 71)}, im_size={"*": (1920, 1440)},
             exts={"rgb": ".jpg"}, vsd_delta_mm=None),
    DatasetEntry(
        name="hot3d", display_name="HOT3D", obj_ids=_r(1, 33), symmetric_obj_ids=(1, 2, 3, 5, 22, 24, 25, 29, 30, 32),
        scene_ids={"test": _HOT3D_SCENES["test_quest3"] + _HOT3D_SCENES["test_aria"],
                   "train": _HOT3D_SCENES["train_quest3"] + _HOT3D_SCENES["train_aria"]},
        im_size={}, camera_file=None, modalities=("rgb", "gray1", "gray2"),
        sensors=(SensorSpec("aria", {"rgb": ".jpg", "gray1": ".jpg", "gray2": ".jpg"},
                            {"rgb": (1408, 1408), "gray1": (640, 480), "gray2": (640, 480)}, separate_annotations=True),
                 SensorSpec("quest3", {"gray1": ".jpg", "gray2": ".jpg"},
                            {"gray1": (1280, 1024), "gray2": (1280, 1024)}, separate_annotations=True)),
        eval_streams=(SceneStream("quest3", "gray1", {"test": _HOT3D_SCENES["test_quest3"],
                                                      "train": _HOT3D_SCENES["train_quest3"]}),
                      SceneStream("aria", "rgb", {"test": _HOT3D_SCENES["test_aria"],
                                                  "train": _HOT3D_SCENES["train_aria"]})),
        flat_image_folders=True, supported_error_types=_NO_DEPTH_ERROR_TYPES, vsd_delta_mm=None),
    DatasetEntry(
        name="ipd", display_name="IPD (Intel Industrial Plenoptic Dataset)",
        obj_ids=(0, 1, 4, 8, 10, 11, 14, 18, 19, 20),
        symmetric_obj_ids=(8, 14, 18, 19, 20),
        scene_ids={"test": tuple(range(15)), "train": tuple(range(10)), "val": tuple(range(15))},
        im_size={"*": (2400, 2400)},
        sensors=(_sensor("photoneo", {"rgb": ".png", "depth": ".png"}, (2064, 1544)),
                 *(_sensor(f"cam{i}", {"rgb": ".png", "aolp": ".png", "dolp": ".png", "depth": ".png"}, (3840, 2160))
                   for i in (1, 2, 3))),
        eval_sensor="photoneo", eval_modality="rgb", supported_error_types=_NO_DEPTH_ERROR_TYPES, vsd_delta_mm=None),
    DatasetEntry(
        name="xyzibd", display_name="XYZ-IBD", obj_ids=(1, 2, 4, 5, 6, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17),
        symmetric_obj_ids=(1, 2, 5, 8, 9, 11, 12, 16, 17),
        scene_ids={"test": tuple(i for i in range(1, 75) if i not in _XYZIBD_VAL), "val": _XYZIBD_VAL,
                   "train": tuple(i for i in range(51) if i not in _XYZIBD_PBR_MISSING)},
        im_size={"*": (1440, 1080)}, modalities=("gray", "depth"),
        sensors=(_sensor("photoneo", _PNG_GRAY_DEPTH, (2064, 1544)), _sensor("xyz", _PNG_GRAY_DEPTH, (1440, 1080)),
                 _sensor("realsense", {"rgb": ".png", "depth": ".png"}, (1280, 720))),
        eval_sensor="xyz", eval_modality="gray", supported_error_types=_NO_DEPTH_ERROR_TYPES, vsd_delta_mm=None,
        bop24_max_estimates_per_image=200),
)

REGISTRY: Mapping[str, DatasetEntry] = {entry.name: entry for entry in _ENTRIES}


def known_dataset_names() -> tuple[str, ...]:
    return tuple(REGISTRY)


def dataset_entry(name: str) -> DatasetEntry | None:
    """The registry entry of a BOP dataset, None for a dataset the registry does not know."""
    return REGISTRY.get(name)


def parse_split_folder(folder: str, known_splits: tuple[str, ...] = ("train", "val", "test")) -> tuple[str, str | None]:
    """``test_primesense`` -> ("test", "primesense"), ``train_pbr`` -> ("train", "pbr"), ``test`` ->
    ("test", None); a folder that does not start with a known split is its own split."""
    for split in known_splits:
        if folder == split:
            return split, None
        if folder.startswith(split + "_"):
            return split, folder[len(split) + 1:]
    return folder, None
