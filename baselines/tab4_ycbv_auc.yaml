# Facts only: numbers exactly as printed in the HiPose paper (Lin et al., CVPR 2024). Never our results.
id: tab4_ycbv_auc
title: Comparison with the state of the art on YCB-V (AUC, %)
source: HiPose (CVPR 2024), Table 4
paper: lin2024hipose
dataset: ycbv
metric: AUC of ADD-S / ADD(-S) (%), PoseCNN-style, 10 cm maximum threshold
row_header: Method
latex: {label: "tab:ycbv_results_table", kind: tabular, key_cell: 1, value_start: 2}
columns:
  - {key: auc_adds, label: "AUC of ADD-S"}
  - {key: auc_add, label: "AUC of ADD(-S)"}
rows:
  - {key: sopose, latex_key: "SO-Pose", label: "SO-Pose", citation: di2021so, group: RGB, values: {auc_adds: "90.9", auc_add: "83.9"}}
  - {key: gdrnet, latex_key: "GDR-Net", label: "GDR-Net", citation: wang2021gdr, group: RGB, values: {auc_adds: "91.6", auc_add: "84.4"}}
  - {key: zebrapose, latex_key: "ZebraPose", label: "ZebraPose", citation: su2022zebrapose, group: RGB, values: {auc_adds: "90.1", auc_add: "85.3"}}
  - {key: pvn3d, latex_key: "PVN3D", label: "PVN3D", citation: he2020pvn3d, group: RGB-D, values: {auc_adds: "95.5", auc_add: "91.8"}}
  - {key: rcvpose, latex_key: "RCVPose", label: "RCVPose", citation: wu2022vote, group: RGB-D, values: {auc_adds: "96.6", auc_add: "95.2"}}
  - {key: ffb6d, latex_key: "FFB6D", label: "FFB6D", citation: he2021ffb6d, group: RGB-D, values: {auc_adds: "96.6", auc_add: "92.7"}}
  - {key: dftr, latex_key: "DFTr", label: "DFTr", citation: zhou2023deep, group: RGB-D, values: {auc_adds: "96.7", auc_add: "94.4"}}
  - {key: hipose, latex_key: "Ours", label: "HiPose", citation: lin2024hipose, group: RGB-D, values: {auc_adds: "97.6", auc_add: "95.5"}, bold: [auc_adds, auc_add]}
