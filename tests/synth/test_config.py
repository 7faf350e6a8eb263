"""Demo dataset config: presets, construction checks, YAML and mappings through the one loader."""

from __future__ import annotations

from pathlib import Path

import pytest

from hipose_bop.synth import DEMO_PRESETS, DemoConfig, DepthNoiseConfig, generate_demo_dataset


def test_config_presets_and_bad_input():
    assert set(DEMO_PRESETS) >= {"tiny", "default", "medium", "large"}
    default = DemoConfig.preset("default")
    assert (default.width, default.height) == (640, 480) and default.K_matrix.shape == (3, 3)
    assert DEMO_PRESETS["large"].n_train_scenes * DEMO_PRESETS["large"].train_images_per_scene >= 10_000
    assert DemoConfig.preset("default", seed=3).seed == 3
    with pytest.raises(ValueError, match="unknown demo preset"):
        DemoConfig.preset("huge")
    with pytest.raises(ValueError, match=r"DemoConfig.obj_ids"):
        DemoConfig(obj_ids=(0, 1))
    with pytest.raises(ValueError, match=r"DemoConfig.K"):
        DemoConfig(K=(1.0, 2.0))
    with pytest.raises(ValueError, match=r"DemoConfig.camera_elevation_deg"):
        DemoConfig(camera_elevation_deg=(30.0, 90.0))
    with pytest.raises(ValueError, match=r"DemoConfig.depth_scale"):
        DemoConfig(depth_scale=0.01)  # 3 m would overflow uint16
    with pytest.raises(ValueError, match="must be a DemoConfig"):
        generate_demo_dataset(Path("/tmp"), {"seed": 0}, progress=False)  # type: ignore[arg-type]


def test_config_from_yaml_and_mapping(tmp_path):
    from importlib import resources

    study = Path(str(resources.files("hipose_bop") / "configs" / "demo_dataset_study.yaml"))
    cfg = DemoConfig.from_yaml(study)
    assert cfg.name == "demo_study" and cfg.instances_per_object == (1, 2)
    assert cfg.depth_noise.blob_hole_fraction == pytest.approx(0.02)
    assert cfg.distractor_pool == DEMO_PRESETS["medium"].distractor_pool  # unspecified fields from the preset
    assert DemoConfig.from_mapping({"preset": "tiny", "seed": 5}) == DemoConfig.preset("tiny", seed=5)
    with pytest.raises(ValueError, match=r"unknown key 'n_scenes'"):
        DemoConfig.from_mapping({"n_scenes": 3})
    with pytest.raises(ValueError, match=r"unknown key 'depth_noise\.sigma'"):
        DemoConfig.from_mapping({"depth_noise": {"sigma": 1.0}})
    bad = tmp_path / "bad.yaml"
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(ValueError, match="expected a mapping"):
        DemoConfig.from_yaml(bad)
    with pytest.raises(ValueError, match="not found"):
        DemoConfig.from_yaml(tmp_path / "missing.yaml")


def test_mapping_values_are_type_checked_with_the_file_named(tmp_path):
    with pytest.raises(ValueError, match=r"^cfg: seed: expected an integer, got '1'$"):
        DemoConfig.from_mapping({"seed": "1"}, source="cfg")
    with pytest.raises(ValueError, match=r"^cfg: instances_per_object: expected a list of 2 items, got \[1, 2, 3\]$"):
        DemoConfig.from_mapping({"instances_per_object": [1, 2, 3]}, source="cfg")
    with pytest.raises(ValueError, match=r"^cfg: DemoConfig.obj_ids = \(0,\): expected"):
        DemoConfig.from_mapping({"obj_ids": [0]}, source="cfg")  # the dataclass's own check, file named
    with pytest.raises(ValueError, match=r"^cfg: unknown demo preset 'huge'"):
        DemoConfig.from_mapping({"preset": "huge"}, source="cfg")
    cfg = DemoConfig.from_mapping({"camera_distance_mm": [550, 1100], "depth_noise": {"sigma_base_mm": 1}})
    assert cfg.camera_distance_mm == (550.0, 1100.0) and isinstance(cfg.camera_distance_mm[0], float)
    assert cfg.depth_noise == DepthNoiseConfig(sigma_base_mm=1.0)
