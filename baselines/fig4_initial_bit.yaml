# Facts only: numbers exactly as printed in the HiPose paper (Lin et al., CVPR 2024), Fig. 4 (pgfplots
# coordinates). Never our results. Known paper typo kept as printed: holepuncher at bit 15 is 95.96
# although the printed mean 89.22 matches 94.96 (docs/method.md §14.9).
id: fig4_initial_bit
title: Default initial bit m_default on LM-O (ADD(-S) per object)
source: HiPose (CVPR 2024), Figure 4
paper: lin2024hipose
dataset: lmo
metric: ADD(-S) recall (%)
row_header: Initial bit
latex: {label: "fig:ablation_initial_bit", kind: pgfplots}
columns:
  - {key: ape, label: ape}
  - {key: can, label: can}
  - {key: cat, label: cat}
  - {key: driller, label: driller}
  - {key: duck, label: duck}
  - {key: eggbox, label: eggbox}
  - {key: glue, label: glue}
  - {key: holepuncher, label: holepuncher}
  - {key: mean, label: mean}
rows:
  - {key: "5", label: "5", citation: lin2024hipose, values: {ape: "78.41", can: "98.92", cat: "87.58", driller: "97.98", duck: "84.62", eggbox: "80.21", glue: "93.82", holepuncher: "95.12", mean: "89.59"}}
  - {key: "6", label: "6", citation: lin2024hipose, values: {ape: "78.41", can: "98.92", cat: "87.58", driller: "97.78", duck: "84.43", eggbox: "80.3", glue: "93.82", holepuncher: "95.12", mean: "89.55"}}
  - {key: "7", label: "7", citation: lin2024hipose, values: {ape: "78.59", can: "98.92", cat: "87.66", driller: "97.78", duck: "84.62", eggbox: "80.3", glue: "93.82", holepuncher: "95.12", mean: "89.60"}}
  - {key: "8", label: "8", citation: lin2024hipose, values: {ape: "78.15", can: "98.92", cat: "87.57", driller: "97.78", duck: "84.89", eggbox: "80.21", glue: "94.05", holepuncher: "95.12", mean: "89.59"}}
  - {key: "9", label: "9", citation: lin2024hipose, values: {ape: "78.15", can: "98.92", cat: "87.75", driller: "97.78", duck: "85.07", eggbox: "80.39", glue: "94.05", holepuncher: "95.12", mean: "89.65"}}
  - {key: "10", label: "10", citation: lin2024hipose, values: {ape: "77.98", can: "98.92", cat: "87.49", driller: "97.78", duck: "85.25", eggbox: "80.3", glue: "94.05", holepuncher: "95.21", mean: "89.62"}}
  - {key: "11", label: "11", citation: lin2024hipose, values: {ape: "77.72", can: "98.92", cat: "87.75", driller: "97.78", duck: "85.16", eggbox: "80.39", glue: "94.05", holepuncher: "95.21", mean: "89.62"}}
  - {key: "12", label: "12", citation: lin2024hipose, values: {ape: "77.55", can: "98.92", cat: "87.75", driller: "97.78", duck: "85.34", eggbox: "80.39", glue: "93.93", holepuncher: "95.21", mean: "89.61"}}
  - {key: "13", label: "13", citation: lin2024hipose, values: {ape: "77.11", can: "98.92", cat: "87.31", driller: "97.78", duck: "85.07", eggbox: "80.3", glue: "94.05", holepuncher: "95.12", mean: "89.46"}}
  - {key: "14", label: "14", citation: lin2024hipose, values: {ape: "76.68", can: "98.92", cat: "86.79", driller: "97.78", duck: "84.98", eggbox: "80.21", glue: "94.05", holepuncher: "95.04", mean: "89.31"}}
  - {key: "15", label: "15", citation: lin2024hipose, values: {ape: "76.24", can: "98.92", cat: "86.7", driller: "97.78", duck: "84.8", eggbox: "80.39", glue: "93.93", holepuncher: "95.96", mean: "89.22"}}
  - {key: "16", label: "16", citation: lin2024hipose, values: {ape: "74.06", can: "97.51", cat: "78.39", driller: "97.61", duck: "81.27", eggbox: "78.08", glue: "91.37", holepuncher: "94.21", mean: "86.56"}}
