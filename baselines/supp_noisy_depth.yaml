# Facts only: numbers exactly as printed in the HiPose paper supplementary (Lin et al., CVPR 2024).
# The unit of sigma is not stated in the paper (the code's DepthGaussianNoise uses 0.01 m).
id: supp_noisy_depth
title: Impact of noisy depth on LM-O (ADD(-S) recall, %)
source: HiPose (CVPR 2024), supplementary Table (tab:influence_of_noisy_depth)
paper: lin2024hipose
dataset: lmo
metric: ADD(-S) recall (%)
row_header: Experiment Setup
latex: {label: "tab:influence_of_noisy_depth", kind: tabular, key_cell: 0, value_start: 1}
columns:
  - {key: add_s, label: "ADD(-S) in %"}
rows:
  - {key: hipose, latex_key: "HiPose (ours)", label: "HiPose", citation: lin2024hipose, values: {add_s: "89.6"}, bold: [add_s]}
  - {key: gaussian_noise_0p01, latex_key: "Depth with Zero Mean Gaussian Noise with Sigma 0.01", label: "Depth with Zero Mean Gaussian Noise with Sigma 0.01", citation: lin2024hipose, values: {add_s: "89.0"}}
  - {key: drop_20pct, latex_key: "Random drop 20% points in Depth Map", label: "Random drop 20% points in Depth Map", citation: lin2024hipose, values: {add_s: "89.5"}}
