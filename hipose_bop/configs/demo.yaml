# Demo preset: trains on the generated demo dataset (datasets/demo, `hipose_bop.synth`) on
# 2 CPU cores in about 10 minutes. One reduced network (network preset `demo`: ConvNeXt-atto,
# narrow decoder and point branch) for all demo objects, from scratch (no pretrained weights can
# be downloaded), smaller crops (128 px, 1024 points), lighter colour augmentation (p 0.5), no
# depth augmentation, the code loss on the GT visible mask (the predicted mask is random early on),
# a higher learning rate (5e-3) and coarse-first bit weights (bit j weighted 0.6^j, mean 1): with
# uniform weights and lr 2e-3 the codes stayed at chance within 500 steps. Otherwise as the paper
# preset (BCE code loss, alpha 3). Measured on the default demo dataset (procedural textures),
# 2 CPU cores: 500 steps in 5-8.5 min; held-out mask accuracy 0.938, bit 0 0.749, bits 0-3 0.675
# (chance 0.5) (lr 2e-3 / uniform bits / L1 mask: bit 0 0.624, bits 0-3 0.597). Demo test split:
# hipose_reference AR 0.122, ADD(-S) 13.3 %; hipose+icp AR 0.218, ADD(-S) 18.3 %.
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
  bit_weight_decay: 0.6
  # BCE, not the original's L1 on the sigmoid: at lr 5e-3 the L1 mask of one object (the jenga
  # block) saturated (max logit -5, no gradient left) and its 12 test detections all failed.
  mask_kind: bce
optim:
  name: adam
  lr: 5.0e-3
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
