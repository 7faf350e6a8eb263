# Facts only: numbers exactly as printed in the HiPose paper (Lin et al., CVPR 2024). Never our results.
# A correspondence counts as a true sample when its estimated 3D coordinate is within 10 mm of the GT.
id: tab2_outlier_precision
title: Outlier-removal precision per iteration (LM-O)
source: HiPose (CVPR 2024), Table 2
paper: lin2024hipose
dataset: lmo
metric: precision (%)
row_header: Iteration Step
latex: {label: "tab:ourlier_removal_metrics", kind: tabular, key_cell: 0, value_start: 1, ignore_keys: ["Iteration Step"]}
columns:
  - {key: "1", label: "1"}
  - {key: "2", label: "2"}
  - {key: "3", label: "3"}
  - {key: "4", label: "4"}
  - {key: "5", label: "5"}
  - {key: "6", label: "6"}
  - {key: "7", label: "7"}
  - {key: final, label: final}
rows:
  - key: precision
    latex_key: "precision(%)"
    label: "precision (%)"
    citation: lin2024hipose
    values: {"1": "66.1", "2": "67.4", "3": "70.3", "4": "73.3", "5": "73.8", "6": "75.9", "7": "75.9", final: "76.1"}
