# Demo dataset for a small study (hipose_bop.synth.DemoConfig.from_yaml).
# `preset` picks the base (tiny | default | medium | large); every other key overrides a
# DemoConfig field (lengths in mm, angles in degrees). Ranges are [min, max].
preset: medium
name: demo_study
seed: 1
n_train_scenes: 20
train_images_per_scene: 50
n_test_scenes: 2
test_images_per_scene: 50
instances_per_object: [1, 2]
n_distractors: [3, 6]
camera_distance_mm: [550.0, 1100.0]
depth_noise:
  sigma_quad_mm: 2.0
  blob_hole_fraction: 0.02
