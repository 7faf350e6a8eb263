# Facts only: numbers exactly as printed in the HiPose paper (Lin et al., CVPR 2024). Never our results.
# Columns are methods (citation = the method's paper, bibliography key of the HiPose paper).
id: tab3_lmo_add
title: Comparison with the state of the art on LM-O (ADD(-S) recall, %)
source: HiPose (CVPR 2024), Table 3
paper: lin2024hipose
dataset: lmo
metric: ADD(-S) recall (%)
row_header: Object
notes: "* symmetric object. Detections: CDPN FCOS, PBR only."
latex: {label: "tab:lmo_results_table_", kind: tabular, key_cell: 0, value_start: 1}
columns:
  - {key: gdrnet, label: "GDR-Net", citation: wang2021gdr, group: "RGB Input"}
  - {key: zebrapose, label: "ZebraPose", citation: su2022zebrapose, group: "RGB Input"}
  - {key: prgcn, label: "PR-GCN", citation: Zhou2021PRGCNAD, group: "RGB-D Input"}
  - {key: ffb6d, label: "FFB6D", citation: he2021ffb6d, group: "RGB-D Input"}
  - {key: rcvpose, label: "RCVPose", citation: wu2022vote, group: "RGB-D Input"}
  - {key: dftr, label: "DFTr", citation: zhou2023deep, group: "RGB-D Input"}
  - {key: hipose, label: "HiPose", citation: lin2024hipose, group: "RGB-D Input"}
rows:
  - {key: ape, label: ape, values: {gdrnet: "46.8", zebrapose: "57.9", prgcn: "40.2", ffb6d: "47.2", rcvpose: "60.3", dftr: "64.1", hipose: "78.0"}, bold: [hipose]}
  - {key: can, label: can, values: {gdrnet: "90.8", zebrapose: "95.0", prgcn: "76.2", ffb6d: "85.2", rcvpose: "92.5", dftr: "96.1", hipose: "98.9"}, bold: [hipose]}
  - {key: cat, label: cat, values: {gdrnet: "40.5", zebrapose: "60.6", prgcn: "57.0", ffb6d: "45.7", rcvpose: "50.2", dftr: "52.2", hipose: "87.5"}, bold: [hipose]}
  - {key: driller, label: driller, values: {gdrnet: "82.6", zebrapose: "94.8", prgcn: "83.2", ffb6d: "81.4", rcvpose: "78.2", dftr: "95.8", hipose: "97.8"}, bold: [hipose]}
  - {key: duck, label: duck, values: {gdrnet: "46.9", zebrapose: "64.5", prgcn: "30.0", ffb6d: "53.9", rcvpose: "52.1", dftr: "72.3", hipose: "85.3"}, bold: [hipose]}
  - {key: eggbox, latex_key: "eggbox*", label: "eggbox*", values: {gdrnet: "54.2", zebrapose: "70.9", prgcn: "68.2", ffb6d: "70.2", rcvpose: "81.2", dftr: "75.3", hipose: "80.3"}, bold: [rcvpose]}
  - {key: glue, latex_key: "glue*", label: "glue*", values: {gdrnet: "75.8", zebrapose: "88.7", prgcn: "67.0", ffb6d: "60.1", rcvpose: "72.1", dftr: "79.3", hipose: "94.1"}, bold: [hipose]}
  - {key: holepuncher, label: holepuncher, values: {gdrnet: "60.1", zebrapose: "83.0", prgcn: "97.2", ffb6d: "85.9", rcvpose: "75.2", dftr: "86.8", hipose: "95.2"}, bold: [prgcn]}
  - {key: mean, label: mean, values: {gdrnet: "62.2", zebrapose: "76.9", prgcn: "65.0", ffb6d: "66.2", rcvpose: "70.2", dftr: "77.7", hipose: "89.6"}, bold: [hipose]}
