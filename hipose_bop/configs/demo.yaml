# Demo preset: trains on the generated demo dataset (datasets/demo, `hipose_bop.data.demo`) on
# 2 CPU cores in about 10 minutes. One reduced network (network preset `demo`: ConvNeXt-atto,
# narrow decoder and point branch) for all demo objects, smaller crops (128 px, 1024 points)
# a higher learning rate (2e-3), lighter colour augmentation (p 0.5) and no depth augmentation
# so that 500 steps learn something; the code loss is masked by the GT visible mask (the
# predicted mask is random early on). Otherwise as the paper preset (BCE code loss, alpha 3).
# Measured (2 shared CPU cores, load ~3.5): 500 steps in 9 min 11 s; held-out mask accuracy
# 0.968, bit accuracy 0.513 (bit 0: 0.534): the mask is learned, the codes barely (chance 0.5).
name: demo
device: auto
# One intra-op thread + one data worker fill 2 cores; 2 threads were 10x slower per step on a
# loaded 2-core machine (benchmarks/bench_train.py).
torch_threads: 1
dataset:
  root: datasets
  name: demo
  split: train_pbr
  obj_ids: null
  per_object: false
  visib_fract_min: 0.2
  val_fraction: 0.05
  val_max_samples: 32
  code_labels_dir: "{split}_GT"
  crop_size: 128
  padding: 1.5
  n_points: 1024
  color_order: bgr
  color_aug: true
  color_aug_prob: 0.5
  depth_aug: none
  depth_aug_prob: 0.3
  box_jitter: true
  jitter_scale: 0.25
  jitter_shift: 0.25
  num_workers: 1
model:
  preset: demo
  backbone_weights: null
  overrides: {}
loss:
  kind: bce
  alpha: 3.0
  code_mask: gt
optim:
  name: adam
  lr: 2.0e-3
  weight_decay: 0.0
  grad_clip_norm: null
  amp: true
schedule:
  batch_size: 8
  iterations: 500
  checkpoint_every: 50
  keep_last: 2
  val_every: 125
  val_batches: 4
  log_every: 10
  seed: 0
logging:
  out_dir: results/train
  run_name: null
  tensorboard: true
  csv: true
  progress: true
