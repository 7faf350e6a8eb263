# The runs behind every measured cell of `make reproduce-tables` (hipose_bop.pipeline.reproduce, read as
# RunSpec records: an unknown key is an error). The default of `hipose-bop reproduce-tables --runs`.
#
# Each run is re-executed only when its inputs change (the run's spec, the dataset's
# dataset_info.json / models_info.json, the encodings, the checkpoint files); its measured records
# are cached in results/measured/<id>.json with the hash of those inputs.
#
# Real data: set HIPOSE_BOP_DATASETS (a BOP datasets root holding lmo/ ...) and, per dataset,
# HIPOSE_BOP_CHECKPOINTS_<DATASET> (a folder of model_final.pt files or one checkpoint).
# Detections are those of each table (hipose_bop/pipeline/sources.py): FCOS for Tab. 1, 3, 4 and
# the BOP'23 default (GDRNPP) for Tab. 5, as files of the HiPose release's hipose/detection_results/
# copied to <HIPOSE_BOP_DATASETS>/detection_results (or HIPOSE_BOP_DETECTIONS_DIR); a run may name
# `detections:` (a source, a file, or gt = GT-oracle boxes, marked "oracle") and `image_set:`
# (bop19, test_all, keyframe). HIPOSE_BOP_DETECTIONS_<DATASET> overrides the detections of a dataset.
# Runs of kind `network` on a real dataset are skipped (and said so) while those are not set;
# `hipose-bop reproduce-tables --check-real` lists what each needs, without running anything.
demo_dataset_preset: default
runs:
  - id: sim_table1
    kind: simulated            # simulated network outputs (solvers.simulate) on the demo test split
    dataset: demo
    simulation: paper_lmo      # calibrated to the paper's 66.1 % first-iteration precision
    variants: [A0, A1, A2, B0, B1, B2, C0]
    tables: [tab1_ablation, tab2_outlier_precision]
  - id: sim_initial_bit
    kind: simulated
    dataset: demo
    simulation: paper_lmo
    variants: [bit5, bit6, bit7, bit8, bit9, bit10, bit11, bit12, bit13, bit14, bit15, bit16]
    tables: [fig4_initial_bit]
  - id: sim_ransac_grid
    kind: simulated
    dataset: demo
    simulation: paper_lmo
    max_instances: 12          # 18 settings x up to 2.5 s per instance on a CPU
    variants: [ransac_grid]
    tables: [supp_ransac_grid]
  - id: sim_icp
    kind: simulated
    dataset: demo
    simulation: paper_lmo
    variants: [A2, A2+icp, A1, A1+icp]
    tables: [supp_icp]
  - id: sim_noisy_depth
    kind: simulated
    dataset: demo
    simulation: paper_lmo
    variants: [A2]
    depth_variants:            # the supplementary's noisy-depth study
      hipose: {}
      gaussian_noise_0p01: {depth_noise_mm: 10.0}     # sigma 0.01 m
      drop_20pct: {dropout_rate: 0.2}
    tables: [supp_noisy_depth]
  - id: demo_network
    kind: network              # the shipped demo network (hipose_bop/assets/demo_network.pt) as run by `make demo`
    dataset: demo
    results: demo              # read results/demo/run (written by make demo); runs it when missing
    # Tab. 2 and Fig. 4 from the solver study on the run's per-point outputs (records matched to GT).
    tables: [tab1_ablation, tab2_outlier_precision, fig4_initial_bit, tab5_bop]
  - id: lmo_network
    kind: network
    dataset: lmo               # real LM-O: needs HIPOSE_BOP_DATASETS and HIPOSE_BOP_CHECKPOINTS_LMO
    solvers: [A0, A1, A2, B0, B1, B2, C0]
    tables: [tab1_ablation, tab3_lmo_add]
    detections: fcos           # CDPN FCOS, PBR only (paper Tab. 3)
    image_set: test_all        # all 1,214 LM-O test images
  - id: lmo_bop
    kind: network
    dataset: lmo
    solvers: [A2]
    tables: [tab5_bop]
    detections: bop23          # BOP'23 default detections (GDRNPP), as the original's test configs
    image_set: bop19
  - id: ycbv_network
    kind: network
    dataset: ycbv
    solvers: [A2]
    tables: [tab4_ycbv_auc]
    detections: fcos           # CDPN FCOS, real + PBR (paper Tab. 4)
    image_set: keyframe        # the 2,949 PoseCNN keyframes, <datasets>/ycbv/keyframe.txt
  - id: ycbv_bop
    kind: network
    dataset: ycbv
    solvers: [A2]
    tables: [tab5_bop]
    detections: bop23
    image_set: bop19
  - id: tless_network
    kind: network
    dataset: tless
    solvers: [A2]
    tables: [tab5_bop]
    detections: bop23
    image_set: bop19
