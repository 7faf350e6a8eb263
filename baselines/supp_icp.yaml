# Facts only: numbers exactly as printed in the HiPose paper supplementary (Lin et al., CVPR 2024).
id: supp_icp
title: Impact of ICP on LM-O (ADD(-S) recall, %)
source: HiPose (CVPR 2024), supplementary Table (tab:influence_of_icp)
paper: lin2024hipose
dataset: lmo
metric: ADD(-S) recall (%)
row_header: Experiment Setup
latex: {label: "tab:influence_of_icp", kind: tabular, key_cell: 0, value_start: 1}
columns:
  - {key: add_s, label: "ADD(-S) in %"}
rows:
  - {key: zebrapose_pbr, latex_key: "ZebraPose (Trained only with pbr images)", label: "ZebraPose (Trained only with pbr images)", citation: su2022zebrapose, values: {add_s: "63.5"}}
  - {key: zebrapose_pbr_icp, latex_key: "ZebraPose (pbr) + ICP", label: "ZebraPose (pbr) + ICP", citation: su2022zebrapose, values: {add_s: "83.9"}}
  - {key: zebrapose_pbr_ransac, latex_key: "ZebraPose (pbr) + RANSAC Kabsch", label: "ZebraPose (pbr) + RANSAC Kabsch", citation: su2022zebrapose, values: {add_s: "87.0"}}
  - {key: zebrapose_pbr_ransac_icp, latex_key: "ZebraPose (pbr) + RANSAC Kabsch + ICP", label: "ZebraPose (pbr) + RANSAC Kabsch + ICP", citation: su2022zebrapose, values: {add_s: "87.0"}}
  - {key: hipose, latex_key: "HiPose (ours)", label: "HiPose", citation: lin2024hipose, values: {add_s: "89.6"}, bold: [add_s]}
  - {key: hipose_icp_gtmask, latex_key: "HiPose + ICP refinement (with ground truth object mask)", label: "HiPose + ICP refinement (with ground truth object mask)", citation: lin2024hipose, values: {add_s: "89.3"}}
