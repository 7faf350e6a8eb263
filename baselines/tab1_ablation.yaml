# Facts only: numbers exactly as printed in the HiPose paper (Lin et al., CVPR 2024). Never our results.
id: tab1_ablation
title: Ablation study on LM-O
source: HiPose (CVPR 2024), Table 1
paper: lin2024hipose
dataset: lmo
metric: ADD(-S) recall (%)
row_header: Setting
latex: {label: "tab:ablation_study", kind: tabular, key_cell: 0, label_cell: 1, value_start: 2}
columns:
  - {key: add_s, label: "ADD(-S)"}
rows:
  - {key: A0, label: "Kabsch", citation: lin2024hipose, values: {add_s: "86.65"}}
  - {key: A1, label: "RANSAC+ Kabsch", citation: lin2024hipose, values: {add_s: "89.12"}}
  - {key: A2, label: "Our Hierarchical Pruning", citation: lin2024hipose, values: {add_s: "89.62"}, bold: [add_s]}
  - {key: B0, label: "Trust Bit Threshold 0.08", citation: lin2024hipose, values: {add_s: "89.55"}}
  - {key: B1, label: "Trust Bit Threshold 0.06", citation: lin2024hipose, values: {add_s: "89.61"}}
  - {key: B2, label: "Trust Bit Threshold 0.04", citation: lin2024hipose, values: {add_s: "89.59"}}
  - {key: C0, label: "Inlier Threshold: median → mean", citation: lin2024hipose, values: {add_s: "89.47"}}
  - {key: D0, label: "ConvNext-B → ResNet34", citation: lin2024hipose, values: {add_s: "88.64"}}
  - {key: E0, label: "ZebraPose(pbr)+RANSAC Kabsch", citation: su2022zebrapose, values: {add_s: "87.0"}}
  - {key: E1, label: "ConcatRGBD+RANSAC Kabsch", citation: lin2024hipose, values: {add_s: "84.5"}}
