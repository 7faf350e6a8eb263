# Facts only: numbers exactly as printed in the HiPose paper supplementary (Lin et al., CVPR 2024).
# Open3D registration_ransac_based_on_correspondence, maximum correspondence distance 2 cm.
id: supp_ransac_grid
title: Open3D RANSAC+Kabsch parameters on LM-O (ADD(-S) recall, %)
source: HiPose (CVPR 2024), supplementary Table (tab:ablation_study_RANSAC_parameters)
paper: lin2024hipose
dataset: lmo
metric: ADD(-S) recall (%)
row_header: "RANSAC iterations \\ # points"
latex: {label: "tab:ablation_study_RANSAC_parameters", kind: tabular, key_cell: 0, value_start: 1, ignore_keys: ["# points"]}
columns:
  - {key: "4", label: "4 points"}
  - {key: "6", label: "6 points"}
  - {key: "8", label: "8 points"}
  - {key: "10", label: "10 points"}
  - {key: "20", label: "20 points"}
  - {key: "30", label: "30 points"}
rows:
  - {key: "500", latex_key: "500 iterations", label: "500 iterations", citation: lin2024hipose, values: {"4": "88.7", "6": "89.0", "8": "89.0", "10": "89.1", "20": "89", "30": "88.7"}, bold: ["10"]}
  - {key: "1000", latex_key: "1000 iterations", label: "1000 iterations", citation: lin2024hipose, values: {"4": "89.0", "6": "89.1", "8": "88.9", "10": "89.1", "20": "89.1", "30": "88.8"}, bold: ["6", "10", "20"]}
  - {key: "1500", latex_key: "1500 iterations", label: "1500 iterations", citation: lin2024hipose, values: {"4": "89.0", "6": "89.1", "8": "89.1", "10": "89.1", "20": "88.9", "30": "88.8"}, bold: ["6", "8", "10"]}
