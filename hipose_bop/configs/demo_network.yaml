# The shipped demo network (hipose_bop/assets/demo_network.pt; its model card records the run):
# the `demo` preset, unchanged in every setting that moves a number, trained for 8000 steps instead
# of 500 on the `demo_network` demo dataset (the default test split, 40 training scenes = 400
# images). Checkpoint, validation and log intervals are those of the shipped run (validation runs
# in the training loop; the intervals are kept so that `hipose-bop demo --retrain` replays it
# exactly). The learning rate is constant, so the shipped run, scheduled for 30000 steps and
# stopped at step 8000, equals a run of 8000 steps
# (tests/train/test_stopped_run_equals_shorter_run.py). On 2 shared CPU cores its steps took about
# 3.3 hours (11777 s, from train.csv); the card has the learning curve and held-out metrics.
name: demo_network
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
  iterations: 8000
  checkpoint_every: 250
  keep_last: 3
  val_every: 500
  val_batches: 4
  log_every: 50
  seed: 0
logging:
  out_dir: results/train
  run_name: null
  tensorboard: true
  csv: true
  progress: true
