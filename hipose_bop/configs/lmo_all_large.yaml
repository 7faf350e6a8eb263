# HiPose paper preset: LM-O, one network for all 8 objects (option; head with 17 channels per object) — ConvNeXt-L backbone, as the original's train configs (the released checkpoints are ConvNeXt-B: preset lmo_all)
# Paper (CVPR 2024 §4.1): Adam, constant lr 1e-4, batch 32, 380k iterations, PBR images only,
# ConvNeXt-B backbone (the original's test configs / released checkpoints; its train configs say
# convnext_large: preset lmo_all_large), loss = L_mask + 3 L_code with the original's BCE code loss
# (loss.kind: l1 = paper text). Named parity choices (default first):
#   model.backbone_weights: timm = ImageNet weights through timm as the original (downloads: needs
#     `train --allow-download`), or a local timm/torchvision file; none = random init (warns: far
#     below the paper);
#   dataset.depth_aug: megapose = paper text; none = the released configs (aug_depth* False);
#   optim.amp: true = bf16 (fp16 without bf16) on CUDA, this toolkit's choice for speed; false =
#     fp32 as the released code (the paper says nothing);
#   schedule.select: last = the last checkpoint; best_val = best on a validation split of the
#     training images; best_on_test_original = the original's best-on-test rule (optimistic).
name: lmo_all_large
device: auto
dataset:
  root: datasets
  name: lmo
  split: train_pbr
  obj_ids: [1, 5, 6, 8, 9, 10, 11, 12]
  per_object: false
  visib_fract_min: 0.2
  val_fraction: 0.02
  val_max_samples: 256
  code_labels_dir: "{split}_GT"
  crop_size: 256
  padding: 1.5
  n_points: 2730
  color_order: bgr
  color_aug: true
  color_aug_prob: 0.8
  depth_aug: megapose
  depth_aug_prob: 0.3
  box_jitter: true
  jitter_scale: 0.25
  jitter_shift: 0.25
  num_workers: 8
model:
  preset: convnext_large
  backbone_weights: timm   # convnext_large.fb_in22k_ft_in1k via timm (needs --allow-download), a local file, or none
loss:
  kind: bce
  alpha: 3.0
  code_mask: predicted
optim:
  name: adam
  lr: 1.0e-4
  weight_decay: 0.0
  grad_clip_norm: null
  amp: true
schedule:
  batch_size: 32
  iterations: 380000
  checkpoint_every: 1000
  keep_last: 3
  val_every: 1000
  val_batches: 8
  log_every: 20
  seed: 0
  select: last
logging:
  out_dir: results/train
  run_name: null
  tensorboard: true
  csv: true
  progress: true
