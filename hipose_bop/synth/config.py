"""Configuration of the synthetic demo dataset: :class:`DemoConfig`, its sensor-noise section
:class:`DepthNoiseConfig` and the named size presets :data:`DEMO_PRESETS`.

A config is a frozen dataclass checked on construction; YAML files (``hipose_bop/configs/demo_dataset_*.yaml``)
are read through the package's one loader, :func:`hipose_bop.config_loading.load_dataclass`.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from hipose_bop.config_loading import load_dataclass
from hipose_bop.data.io import read_text
from hipose_bop.synth.objects import DEMO_OBJECTS

__all__ = ["DemoConfig", "DepthNoiseConfig", "DEMO_PRESETS", "LMO_K"]

# LM/LM-O Kinect intrinsics (docs/bop_rules.md §9 / tests/fixtures/lmo_real_frame scene_camera.json).
LMO_K: tuple[float, ...] = (572.4114, 0.0, 325.2611, 0.0, 573.57043, 242.04899, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class DepthNoiseConfig:
    """Simulated RGB-D sensor artefacts (structured-light-like).

    sigma_mm = ``sigma_base_mm`` + ``sigma_quad_mm`` × (z / 1 m)²; pixels on depth jumps larger than
    ``edge_jump_mm`` are dropped with probability ``edge_drop_prob``; ``blob_hole_fraction`` of the
    image is zeroed in random blobs, ``dropout_prob`` of pixels at random; depth beyond
    ``max_range_mm`` is invalid (0).
    """

    sigma_base_mm: float = 0.5
    sigma_quad_mm: float = 1.5
    edge_jump_mm: float = 20.0
    edge_drop_prob: float = 0.6
    blob_hole_fraction: float = 0.01
    dropout_prob: float = 0.002
    max_range_mm: float = 3000.0

    def __post_init__(self) -> None:
        for name in ("edge_drop_prob", "blob_hole_fraction", "dropout_prob"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"DepthNoiseConfig.{name} must be in [0, 1]; got {value}")
        if self.sigma_base_mm < 0 or self.sigma_quad_mm < 0 or self.max_range_mm <= 0:
            raise ValueError("DepthNoiseConfig: sigmas must be >= 0 and max_range_mm > 0")



@dataclass(frozen=True)
class DemoConfig:
    """Everything that defines a demo dataset (lengths in mm, angles in degrees).

    Ranges are (min, max) inclusive. ``obj_ids`` index :data:`DEMO_OBJECTS` from 1. Images are
    ``width`` × ``height`` with intrinsics ``K`` (row-major 9 numbers); depth PNGs store
    round(depth_mm / depth_scale).
    """

    name: str = "demo"
    seed: int = 0
    n_train_scenes: int = 3
    train_images_per_scene: int = 10
    n_test_scenes: int = 1
    test_images_per_scene: int = 12
    width: int = 640
    height: int = 480
    K: tuple[float, ...] = LMO_K
    obj_ids: tuple[int, ...] = tuple(range(1, len(DEMO_OBJECTS) + 1))
    instances_per_object: tuple[int, int] = (1, 1)
    n_distractors: tuple[int, int] = (3, 5)
    distractor_pool: int = 8
    distractor_extent_mm: tuple[float, float] = (50.0, 110.0)
    area_radius_mm: float = 170.0
    placement_margin_mm: float = 4.0
    camera_distance_mm: tuple[float, float] = (600.0, 1000.0)
    camera_elevation_deg: tuple[float, float] = (20.0, 75.0)
    camera_roll_deg: float = 10.0
    target_jitter_mm: float = 60.0
    plane_size_mm: float = 1600.0
    texture_px: int = 256
    depth_scale: float = 0.1
    depth_noise: DepthNoiseConfig = field(default_factory=DepthNoiseConfig)
    rgb_noise_sigma: float = 2.0
    jpg_quality: int = 95
    visib_delta_mm: float = 15.0
    min_visib_fract_target: float = 0.1
    # "procedural": targets subdivided to texture_edge_mm and painted with a smooth random colour
    # field (synth.objects.procedural_colors), so a network trained from scratch on 2 CPU cores can
    # tell surface regions apart; "original": the files' own colours (flat paint for most).
    target_texture: str = "procedural"
    texture_edge_mm: float = 5.0

    def __post_init__(self) -> None:
        def bad(field_name: str, expected: str) -> ValueError:
            return ValueError(f"DemoConfig.{field_name} = {getattr(self, field_name)!r}: expected {expected}")

        if not self.name or os.sep in self.name:
            raise bad("name", "a non-empty folder name")
        for name in ("n_train_scenes", "train_images_per_scene", "n_test_scenes", "test_images_per_scene"):
            if int(getattr(self, name)) < 0:
                raise bad(name, "an int >= 0")
        if self.n_train_scenes * self.train_images_per_scene + self.n_test_scenes * self.test_images_per_scene == 0:
            raise bad("n_train_scenes", "at least one image in some split")
        if self.width < 16 or self.height < 16:
            raise bad("width", "width and height >= 16")
        if len(self.K) != 9 or not np.all(np.isfinite(self.K)) or self.K[0] <= 0 or self.K[4] <= 0:
            raise bad("K", "9 finite numbers, row-major, fx and fy > 0")
        if not self.obj_ids or any(i < 1 or i > len(DEMO_OBJECTS) for i in self.obj_ids):
            raise bad("obj_ids", f"a non-empty tuple of ids in 1..{len(DEMO_OBJECTS)}")
        if len(set(self.obj_ids)) != len(self.obj_ids):
            raise bad("obj_ids", "distinct ids")
        for name in ("instances_per_object", "n_distractors", "distractor_extent_mm", "camera_distance_mm",
                     "camera_elevation_deg"):
            lo, hi = getattr(self, name)
            if lo > hi or lo < 0:
                raise bad(name, "(min, max) with 0 <= min <= max")
        if self.instances_per_object[1] < 1:
            raise bad("instances_per_object", "max >= 1")
        if self.camera_elevation_deg[1] >= 90:
            raise bad("camera_elevation_deg", "max < 90 (a camera straight above has no defined yaw)")
        if self.n_distractors[1] > 0 and not 1 <= self.distractor_pool <= 1000:
            raise bad("distractor_pool", "1..1000 pybullet random_urdfs meshes")
        if not 0 < self.depth_scale <= 10:
            raise bad("depth_scale", "0 < depth_scale <= 10 (mm per depth unit)")
        if self.depth_noise.max_range_mm / self.depth_scale > 65535:
            raise bad("depth_scale", "a scale that keeps depth_noise.max_range_mm inside uint16")
        if not 1 <= self.jpg_quality <= 100:
            raise bad("jpg_quality", "1..100")
        if not 0 <= self.min_visib_fract_target <= 1:
            raise bad("min_visib_fract_target", "a fraction in [0, 1]")
        if self.target_texture not in ("procedural", "original"):
            raise bad("target_texture", "'procedural' or 'original'")
        if not self.texture_edge_mm > 0:
            raise bad("texture_edge_mm", "a length > 0 (mm)")

    @property
    def K_matrix(self) -> NDArray[np.float64]:
        """Intrinsics (3, 3)."""
        return np.asarray(self.K, dtype=np.float64).reshape(3, 3)

    @property
    def n_test_images(self) -> int:
        return self.n_test_scenes * self.test_images_per_scene

    @classmethod
    def preset(cls, preset_name: str, /, **overrides: Any) -> DemoConfig:
        """A named size preset (see :data:`DEMO_PRESETS`) with fields overridden by keyword."""
        if preset_name not in DEMO_PRESETS:
            raise ValueError(f"unknown demo preset {preset_name!r}; expected one of {sorted(DEMO_PRESETS)}")
        return dataclasses.replace(DEMO_PRESETS[preset_name], **overrides)

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_mapping(cls, mapping: Any, source: str = "config") -> DemoConfig:
        """Build from a plain mapping (YAML/JSON): an optional ``preset`` key picks the base preset
        (default "default"), every other key overrides a field through
        :func:`hipose_bop.config_loading.load_dataclass` (lists become tuples, ``depth_noise`` may be
        a mapping of :class:`DepthNoiseConfig` fields, every value is type-checked)."""
        if not isinstance(mapping, dict):
            return load_dataclass(cls, mapping, source=source)  # raises the one-line "expected a mapping"
        values = dict(mapping)
        base_name = str(values.pop("preset", "default"))
        if base_name not in DEMO_PRESETS:
            raise ValueError(f"{source}: unknown demo preset {base_name!r}; expected one of {sorted(DEMO_PRESETS)}")
        return load_dataclass(cls, values, source=source, base=DEMO_PRESETS[base_name])

    @classmethod
    def from_yaml(cls, path: str | Path) -> DemoConfig:
        """Load a YAML file of DemoConfig fields (see ``hipose_bop/configs/demo_dataset_*.yaml``)."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"{path}: demo dataset config file not found")
        try:
            data = yaml.safe_load(read_text(path, "demo dataset config")) or {}
        except yaml.YAMLError as error:
            raise ValueError(f"{path}: not valid YAML ({' '.join(str(error).split())})") from None
        return cls.from_mapping(data, source=str(path))


DEMO_PRESETS: dict[str, DemoConfig] = {
    # A few images per split: unit tests.
    "tiny": DemoConfig(n_train_scenes=1, train_images_per_scene=2, n_test_scenes=1, test_images_per_scene=2,
                       n_distractors=(1, 2), distractor_pool=2),
    # `make demo` and the integration tests: builds in well under 2 minutes on 2 cores.
    "default": DemoConfig(),
    # The shipped demo network's training data (hipose_bop/assets/demo_network.card.json): the default
    # preset with 40 training scenes of 10 images (400 images); the same test split as "default".
    "demo_network": DemoConfig(n_train_scenes=40),
    # Small studies (training smoke runs, solver comparisons).
    "medium": DemoConfig(n_train_scenes=10, train_images_per_scene=50, n_test_scenes=2,
                         test_images_per_scene=50, instances_per_object=(1, 2), distractor_pool=50),
    # Larger studies: about 10k training images.
    "large": DemoConfig(n_train_scenes=50, train_images_per_scene=200, n_test_scenes=5,
                        test_images_per_scene=100, instances_per_object=(1, 2), distractor_pool=200),
}
