# Facts only: numbers exactly as printed in the HiPose paper (Lin et al., CVPR 2024). Never our results.
# "-" = not given in the paper. Mark "*" = averaged over LM-O and YCB-V only (T-LESS not provided).
id: tab5_bop
title: BOP score (AR, %) of methods trained on synthetic PBR data only, with run time
source: HiPose (CVPR 2024), Table 5
paper: lin2024hipose
dataset: lmo, ycbv, tless
metric: BOP AR (%); time in seconds per image
row_header: Method
notes: "~ denotes similar to CIR. * averaged over LM-O and YCB-V only."
latex: {label: "tab:bop_score_table", kind: tabular, key_cell: 0, value_start: 1}
columns:
  - {key: refinement, label: Refinement, kind: text}
  - {key: lmo, label: LM-O}
  - {key: ycbv, label: YCB-V}
  - {key: tless, label: T-LESS}
  - {key: mean, label: mean}
  - {key: time_s, label: "time (s)"}
rows:
  - {key: ffb6d, latex_key: "FFB6D-CVPR21-PBR-NoRefinement", label: "FFB6D-CVPR21-PBR-NoRefinement", citation: he2021ffb6d, values: {refinement: "-", lmo: "68.7", ycbv: "75.8", tless: "-", mean: "72.3", time_s: "0.19"}, marks: {mean: "*", time_s: "*"}}
  - {key: rcvpose, latex_key: "RCVPose 3D_SingleModel_VIVO_PBR", label: "RCVPose 3D_SingleModel_VIVO_PBR", citation: wu2022vote, values: {refinement: "ICP", lmo: "72.9", ycbv: "84.3", tless: "70.8", mean: "76.0", time_s: "1.33"}}
  - {key: surfemb, latex_key: "SurfEmb-PBR-RGBD", label: "SurfEmb-PBR-RGBD", citation: Haugaard2021SurfEmbDA, values: {refinement: "custom", lmo: "76.0", ycbv: "79.9", tless: "82.8", mean: "79.6", time_s: "9.04"}}
  - {key: radet_pfa, latex_key: "RADet+PFA-PBR-RGBD", label: "RADet+PFA-PBR-RGBD", citation: Hai2023RigidityAwareDF, values: {refinement: "PFA", lmo: "79.7", ycbv: "82.6", tless: "80.2", mean: "80.8", time_s: "2.63"}}
  - {key: gdrnpp, latex_key: "GDRNPP-PBR-RGBD-MModel", label: "GDRNPP-PBR-RGBD-MModel", citation: liu2022gdrnpp_bop, values: {refinement: "~CIR", lmo: "77.5", ycbv: "90.6", tless: "85.2", mean: "84.4", time_s: "6.37"}, bold: [tless]}
  - {key: hipose, latex_key: "HiPose (ours)", label: "HiPose", citation: lin2024hipose, values: {refinement: "-", lmo: "79.9", ycbv: "90.7", tless: "83.3", mean: "84.6", time_s: "0.16"}, bold: [lmo, ycbv, mean, time_s]}
