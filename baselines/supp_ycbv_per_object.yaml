# Facts only: numbers exactly as printed in the HiPose paper supplementary (Lin et al., CVPR 2024). Never our results.
# The printed HiPose mean (97.5 / 95.3) differs from Table 4 (97.6 / 95.5); both kept as printed (docs/method.md §14.9).
id: supp_ycbv_per_object
title: YCB-V per-object AUC (supplementary)
source: HiPose (CVPR 2024), supplementary Table (tab:ycbv_full_results_AUC)
paper: lin2024hipose
dataset: ycbv
metric: AUC of ADD-S / ADD(-S) (%)
row_header: Object
notes: "* symmetric object."
latex: {label: "tab:ycbv_full_results_AUC", kind: tabular, key_cell: 0, value_start: 1, ignore_keys: ["Metric"]}
columns:
  - {key: pvn3d_adds, label: "PVN3D AUC of ADD-S", citation: he2020pvn3d, group: PVN3D}
  - {key: pvn3d_add, label: "PVN3D AUC of ADD(-S)", citation: he2020pvn3d, group: PVN3D}
  - {key: ffb6d_adds, label: "FFB6D AUC of ADD-S", citation: he2021ffb6d, group: FFB6D}
  - {key: ffb6d_add, label: "FFB6D AUC of ADD(-S)", citation: he2021ffb6d, group: FFB6D}
  - {key: dftr_adds, label: "DFTr AUC of ADD-S", citation: zhou2023deep, group: DFTr}
  - {key: dftr_add, label: "DFTr AUC of ADD(-S)", citation: zhou2023deep, group: DFTr}
  - {key: hipose_adds, label: "HiPose AUC of ADD-S", citation: lin2024hipose, group: HiPose}
  - {key: hipose_add, label: "HiPose AUC of ADD(-S)", citation: lin2024hipose, group: HiPose}
rows:
  - {key: 002_master_chef_can, label: "002_master_chef_can", values: {pvn3d_adds: "96.0", pvn3d_add: "80.5", ffb6d_adds: "96.3", ffb6d_add: "80.6", dftr_adds: "97.0", dftr_add: "92.3", hipose_adds: "96.4", hipose_add: "86.2"}, bold: [dftr_adds, dftr_add]}
  - {key: 003_cracker_box, label: "003_cracker_box", values: {pvn3d_adds: "96.1", pvn3d_add: "94.8", ffb6d_adds: "96.3", ffb6d_add: "94.6", dftr_adds: "95.9", dftr_add: "93.9", hipose_adds: "97.7", hipose_add: "96.7"}, bold: [hipose_adds, hipose_add]}
  - {key: 004_sugar_box, label: "004_sugar_box", values: {pvn3d_adds: "97.4", pvn3d_add: "96.3", ffb6d_adds: "97.6", ffb6d_add: "96.6", dftr_adds: "97.1", dftr_add: "95.5", hipose_adds: "98.2", hipose_add: "97.1"}, bold: [hipose_adds, hipose_add]}
  - {key: 005_tomato_soup_can, label: "005_tomato_soup_can", values: {pvn3d_adds: "96.2", pvn3d_add: "88.5", ffb6d_adds: "95.6", ffb6d_add: "89.6", dftr_adds: "95.6", dftr_add: "92.6", hipose_adds: "97.0", hipose_add: "95.1"}, bold: [hipose_adds, hipose_add]}
  - {key: 006_mustard_bottle, label: "006_mustard_bottle", values: {pvn3d_adds: "97.5", pvn3d_add: "96.2", ffb6d_adds: "97.8", ffb6d_add: "97.0", dftr_adds: "97.6", dftr_add: "96.3", hipose_adds: "98.4", hipose_add: "96.9"}, bold: [ffb6d_add, hipose_adds]}
  - {key: 007_tuna_fish_can, label: "007_tuna_fish_can", values: {pvn3d_adds: "96.0", pvn3d_add: "89.3", ffb6d_adds: "96.8", ffb6d_add: "88.9", dftr_adds: "97.3", dftr_add: "94.5", hipose_adds: "97.8", hipose_add: "96.2"}, bold: [hipose_adds, hipose_add]}
  - {key: 008_pudding_box, label: "008_pudding_box", values: {pvn3d_adds: "97.1", pvn3d_add: "95.7", ffb6d_adds: "97.1", ffb6d_add: "94.6", dftr_adds: "97.4", dftr_add: "95.7", hipose_adds: "98.8", hipose_add: "98.1"}, bold: [hipose_adds, hipose_add]}
  - {key: 009_gelatin_box, label: "009_gelatin_box", values: {pvn3d_adds: "97.7", pvn3d_add: "96.1", ffb6d_adds: "98.1", ffb6d_add: "96.9", dftr_adds: "97.6", dftr_add: "96.3", hipose_adds: "98.9", hipose_add: "97.8"}, bold: [hipose_adds, hipose_add]}
  - {key: 010_potted_meat_can, label: "010_potted_meat_can", values: {pvn3d_adds: "93.3", pvn3d_add: "88.6", ffb6d_adds: "94.7", ffb6d_add: "88.1", dftr_adds: "95.9", dftr_add: "92.1", hipose_adds: "93.5", hipose_add: "83.4"}, bold: [dftr_adds, dftr_add]}
  - {key: 011_banana, label: "011_banana", values: {pvn3d_adds: "96.6", pvn3d_add: "93.7", ffb6d_adds: "97.2", ffb6d_add: "94.9", dftr_adds: "97.1", dftr_add: "95.0", hipose_adds: "98.6", hipose_add: "96.3"}, bold: [hipose_adds, hipose_add]}
  - {key: 019_pitcher_base, label: "019_pitcher_base", values: {pvn3d_adds: "97.4", pvn3d_add: "96.5", ffb6d_adds: "97.6", ffb6d_add: "96.9", dftr_adds: "96.0", dftr_add: "93.1", hipose_adds: "96.8", hipose_add: "93.2"}, bold: [ffb6d_adds, ffb6d_add]}
  - {key: 021_bleach_cleanser, label: "021_bleach_cleanser", values: {pvn3d_adds: "96.0", pvn3d_add: "93.2", ffb6d_adds: "96.8", ffb6d_add: "94.8", dftr_adds: "96.8", dftr_add: "94.9", hipose_adds: "97.1", hipose_add: "94.0"}, bold: [dftr_add, hipose_adds]}
  - {key: 024_bowl, latex_key: "024_bowl*", label: "024_bowl*", values: {pvn3d_adds: "90.2", pvn3d_add: "90.2", ffb6d_adds: "96.3", ffb6d_add: "96.3", dftr_adds: "96.9", dftr_add: "96.9", hipose_adds: "98.0", hipose_add: "98.0"}, bold: [hipose_adds, hipose_add]}
  - {key: 025_mug, label: "025_mug", values: {pvn3d_adds: "97.6", pvn3d_add: "95.4", ffb6d_adds: "97.3", ffb6d_add: "94.2", dftr_adds: "97.6", dftr_add: "94.9", hipose_adds: "98.2", hipose_add: "95.7"}, bold: [hipose_adds, hipose_add]}
  - {key: 035_power_drill, label: "035_power_drill", values: {pvn3d_adds: "96.7", pvn3d_add: "95.1", ffb6d_adds: "97.2", ffb6d_add: "95.9", dftr_adds: "96.9", dftr_add: "95.2", hipose_adds: "98.3", hipose_add: "97.4"}, bold: [hipose_adds, hipose_add]}
  - {key: 036_wood_block, latex_key: "036_wood_block*", label: "036_wood_block*", values: {pvn3d_adds: "90.4", pvn3d_add: "90.4", ffb6d_adds: "92.6", ffb6d_add: "92.6", dftr_adds: "96.2", dftr_add: "96.2", hipose_adds: "97.0", hipose_add: "97.0"}, bold: [hipose_adds, hipose_add]}
  - {key: 037_scissors, label: "037_scissors", values: {pvn3d_adds: "96.7", pvn3d_add: "92.7", ffb6d_adds: "97.7", ffb6d_add: "95.7", dftr_adds: "97.2", dftr_add: "93.3", hipose_adds: "98.3", hipose_add: "96.8"}, bold: [hipose_adds, hipose_add]}
  - {key: 040_large_marker, label: "040_large_marker", values: {pvn3d_adds: "96.7", pvn3d_add: "91.8", ffb6d_adds: "96.6", ffb6d_add: "89.1", dftr_adds: "96.9", dftr_add: "92.7", hipose_adds: "98.6", hipose_add: "94.3"}, bold: [hipose_adds, hipose_add]}
  - {key: 051_large_clamp, latex_key: "051_large_clamp*", label: "051_large_clamp*", values: {pvn3d_adds: "93.6", pvn3d_add: "93.6", ffb6d_adds: "96.8", ffb6d_add: "96.8", dftr_adds: "96.3", dftr_add: "96.3", hipose_adds: "95.9", hipose_add: "95.9"}, bold: [ffb6d_adds, ffb6d_add]}
  - {key: 052_extra_large_clamp, latex_key: "052_extra_large_clamp*", label: "052_extra_large_clamp*", values: {pvn3d_adds: "88.4", pvn3d_add: "88.4", ffb6d_adds: "96.0", ffb6d_add: "96.0", dftr_adds: "96.4", dftr_add: "96.4", hipose_adds: "95.6", hipose_add: "95.6"}, bold: [dftr_adds, dftr_add]}
  - {key: 061_foam_brick, latex_key: "061_foam_brick*", label: "061_foam_brick*", values: {pvn3d_adds: "96.8", pvn3d_add: "96.8", ffb6d_adds: "97.3", ffb6d_add: "97.3", dftr_adds: "97.3", dftr_add: "97.3", hipose_adds: "98.6", hipose_add: "98.6"}, bold: [hipose_adds, hipose_add]}
  - {key: mean, label: "mean", values: {pvn3d_adds: "95.5", pvn3d_add: "91.8", ffb6d_adds: "96.6", ffb6d_add: "92.7", dftr_adds: "96.7", dftr_add: "94.4", hipose_adds: "97.5", hipose_add: "95.3"}, bold: [hipose_adds, hipose_add]}
