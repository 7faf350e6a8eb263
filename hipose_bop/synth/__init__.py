"""Synthetic dataset generator (floor 4, above the BOP reader): the embedded demo dataset in exact BOP layout.

- :mod:`~hipose_bop.synth.config`: :class:`DemoConfig` (+ :class:`DepthNoiseConfig`) and the size presets;
- :mod:`~hipose_bop.synth.objects`: the object meshes (LM-O can, pybullet_data meshes), models_info, PLY;
- :mod:`~hipose_bop.synth.scene`: seeded scene sampling (table, placement, cameras, lights, sensor noise);
- :mod:`~hipose_bop.synth.writer`: :func:`generate_demo_dataset` (renders and writes the dataset);
- :mod:`~hipose_bop.synth.validate`: :func:`validate_demo_dataset` (the general BOP checks of
  :mod:`hipose_bop.data.validate` plus the generator's own).

The writer and the validator render, so ``hipose_bop.render`` is imported only when they run.
"""

from hipose_bop.synth.config import DEMO_PRESETS, LMO_K, DemoConfig, DepthNoiseConfig
from hipose_bop.synth.validate import validate_demo_dataset
from hipose_bop.synth.writer import generate_demo_dataset, visib_to_targets

__all__ = [
    "DemoConfig",
    "DepthNoiseConfig",
    "LMO_K",
    "DEMO_PRESETS",
    "generate_demo_dataset",
    "validate_demo_dataset",
    "visib_to_targets",
]
