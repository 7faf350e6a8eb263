"""The paper's solver studies on saved network outputs, with bootstrap intervals over instances.

Input: the prediction records ``hipose-bop predict`` writes (``<dir>/predictions/*.npz``); their GT
poses are attached here from the dataset (``attach_gt``). Every solver variant runs through
``compare.compare_solvers`` (ADD(-S) at 0.1 d, rotation / translation error, the hierarchical
solver's per-level precision, paper Tab. 2); this module adds

- percentile bootstrap 95 % intervals over instances (seeded, ``n_boot`` resamples of the
  instances with replacement) of every variant's ADD(-S) recall and of each Tab. 2 level;
- paired differences between variants on the same resamples: a difference whose interval holds 0
  is reported as a tie, otherwise as a win of the better variant;
- Table 1 / Table 2 / Figure 4 as Markdown with the network's column next to the quoted paper numbers
  (read from ``baselines/*.yaml``, the transcribed paper tables), and the whole study as JSON.

The A1 variant is RANSAC with 10 points x 1000 iterations and a 20 mm threshold, a best setting of
the paper's RANSAC grid (supplementary; 89.1 % at 1000 iterations with 6, 10 and 20 points).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import yaml
from numpy.typing import NDArray

from hipose_bop.data.io import load_json
from hipose_bop.solvers.compare import SolverComparison, compare_solvers
from hipose_bop.solvers.prediction import Prediction, load_predictions
from hipose_bop.solvers.variants import TABLE1_IDS, SolverObject, expand_variant_names

__all__ = [
    "STUDY_VARIANTS",
    "Interval",
    "PairwiseDifference",
    "SolverStudy",
    "load_prediction_dir",
    "attach_gt",
    "load_study_predictions",
    "bootstrap_mean_ci",
    "paired_difference_ci",
    "run_solver_study",
    "paper_numbers",
    "study_to_dict",
    "study_to_markdown",
    "simulator_gaps",
]

# Table 1, the exact reference, ICP on top of the default, and the Fig. 4 bit sweep: the variants of a
# study unless asked otherwise (``hipose-bop solver-study --variants`` defaults to them).
STUDY_VARIANTS: tuple[str, ...] = ("table1", "hipose_reference", "hipose+icp", "bit_sweep")


@dataclass(frozen=True)
class Interval:
    """A point estimate and its percentile bootstrap interval (same unit as the estimate)."""

    value: float
    lo: float
    hi: float


@dataclass(frozen=True)
class PairwiseDifference:
    """ADD(-S) recall of ``a`` minus that of ``b`` (percentage points) on the same instances;
    verdict 'tie' when the interval holds 0, else 'a' or 'b' (the better one)."""

    a: str
    b: str
    diff: Interval
    verdict: str


@dataclass(frozen=True)
class SolverStudy:
    comparison: SolverComparison
    add_s: dict[str, Interval]  # variant -> ADD(-S) recall (%)
    precision: dict[str, list[Interval]]  # hierarchical variant -> per-level precision (%)
    pairwise: list[PairwiseDifference]
    n_instances: int
    n_boot: int
    seed: int


def load_prediction_dir(path: str | Path) -> list[Prediction]:
    """Every record under ``path/predictions/*.npz`` (or ``path/*.npz``, or one ``.npz`` file), sorted by name."""
    path = Path(path)
    if path.is_file():
        return load_predictions(path)
    folder = path / "predictions" if (path / "predictions").is_dir() else path
    files = sorted(folder.glob("*.npz"))
    if not files:
        raise ValueError(f"{path}: no prediction files (expected predictions/*.npz written by `hipose-bop predict`)")
    return [p for f in files for p in load_predictions(f)]


def _iou_xywh(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    x0, y0 = max(a[0], b[0]), max(a[1], b[1])
    x1, y1 = min(a[0] + a[2], b[0] + b[2]), min(a[1] + a[3], b[1] + b[3])
    inter = max(x1 - x0, 0.0) * max(y1 - y0, 0.0)
    union = a[2] * a[3] + b[2] * b[3] - inter
    return inter / union if union > 0 else 0.0


def attach_gt(predictions: Sequence[Prediction], dataset, split: str, min_iou: float = 0.3) -> list[Prediction]:
    """Copies of the predictions with the GT pose of their instance: among the image's GT instances of
    the same object, the one whose visible or full box (``scene_gt_info``) overlaps the detection box
    most (IoU >= ``min_iou``); without ``scene_gt_info``, the one whose projected centre lies in the box,
    nearest to its centre. Records that already carry GT are kept; unmatched ones are dropped.

    ``dataset`` is a ``hipose_bop.data.BopDataset``."""
    out, cache = [], {}
    for p in predictions:
        if p.has_gt:
            out.append(p)
            continue
        key = (p.scene_id, p.im_id)
        if key not in cache:
            gts = dataset.gt(split, *key)
            infos = dataset.gt_info(split, *key) if dataset.has_gt_info(split, p.scene_id) else [None] * len(gts)
            cache[key] = (list(zip(gts, infos)), dataset.camera(split, *key).K)
        if p.box_xywh is None:
            raise ValueError(f"attach_gt: prediction obj {p.obj_id} scene {p.scene_id} im {p.im_id} has no box")
        box = np.asarray(p.box_xywh, dtype=np.float64)
        candidates, K = cache[key]
        best, best_score = None, min_iou
        for gt, info in candidates:
            if gt.obj_id != p.obj_id:
                continue
            if info is not None:
                score = max(_iou_xywh(box, np.asarray(info.bbox_visib, float)),
                            _iou_xywh(box, np.asarray(info.bbox_obj, float)))
            else:
                uvw = K @ np.asarray(gt.t_mm, dtype=np.float64)
                uv = uvw[:2] / uvw[2]
                inside = np.all(uv >= box[:2]) and np.all(uv <= box[:2] + box[2:])
                # In (min_iou, 1]: 1 at the box centre, min_iou at its corner.
                offset = np.linalg.norm((uv - box[:2] - box[2:] / 2) / np.maximum(box[2:], 1e-9))
                score = 1.0 - (1.0 - min_iou) * offset / np.sqrt(0.5) if inside else -1.0
            if score >= best_score:
                best, best_score = gt, score
        if best is not None:
            out.append(replace(p, R_gt=np.asarray(best.R, dtype=np.float64), t_gt_mm=np.asarray(best.t_mm, np.float64)))
    return out


def _recorded_inputs(path: Path) -> Path | None:
    """The ``inputs.json`` that ``hipose-bop predict`` writes beside its records, if any."""
    folder = path.parent if path.is_file() else (path / "predictions" if (path / "predictions").is_dir() else path)
    stamp = folder / "inputs.json"
    return stamp if stamp.is_file() else None


def _split_folder(dataset, split: str) -> str:
    """The folder a split name reads (``test`` is ``test_primesense`` for T-LESS), to compare two names."""
    return str(dataset.resolve_split(*dataset.split_and_type(split)))


def load_study_predictions(path: str | Path, dataset, split: str, min_iou: float = 0.3) -> list[Prediction]:
    """The records of a prediction folder or file with their GT attached from ``split`` of ``dataset``
    (:func:`attach_gt`), refusing what would make the study silently wrong: records that ``predict``
    made on another split (its ``inputs.json`` names the split; another split has other GT under the
    same ids), and records none of which matches a GT instance of the split. Records that match none
    while others do are left out with a warning giving their count.

    ``dataset`` is a ``hipose_bop.data.BopDataset``."""
    path = Path(path)
    predictions = load_prediction_dir(path)
    stamp = _recorded_inputs(path)
    if stamp is not None:
        recorded = load_json(stamp)
        made_on = recorded.get("split") if isinstance(recorded, dict) else None
        if isinstance(made_on, str) and _split_folder(dataset, made_on) != _split_folder(dataset, split):
            raise ValueError(f"{stamp}: the predictions were made on split '{made_on}' but split '{split}' was "
                             f"asked for (--split / --fit-split); their GT would come from other images")
    matched = attach_gt(predictions, dataset, split, min_iou)
    images = {(p.scene_id, p.im_id) for p in predictions}
    if not matched:
        raise ValueError(f"{path}: none of the {len(predictions)} predictions (on {len(images)} image(s)) matches "
                         f"a GT instance of {dataset.path} split '{split}' (a GT box of its object with IoU >= "
                         f"{min_iou}); check --dataset and --split")
    if len(matched) < len(predictions):
        warnings.warn(f"{path}: {len(predictions) - len(matched)} of {len(predictions)} predictions match no GT "
                      f"instance of split '{split}' (a GT box of their object with IoU >= {min_iou}) and are left "
                      "out of the study", stacklevel=2)
    return matched


def _resample_indices(n: int, n_boot: int, seed: int) -> NDArray[np.int64]:
    return np.random.default_rng(np.random.SeedSequence([seed, 4242])).integers(0, n, size=(n_boot, n))


def _interval(value: float, samples: NDArray[np.float64], level: float) -> Interval:
    finite = samples[np.isfinite(samples)]
    if finite.size == 0:
        return Interval(value, float("nan"), float("nan"))
    lo, hi = np.percentile(finite, [50 * (1 - level), 50 * (1 + level)])
    return Interval(float(value), float(lo), float(hi))


def bootstrap_mean_ci(values: Sequence[float] | NDArray, n_boot: int = 2000, seed: int = 0,
                      level: float = 0.95) -> Interval:
    """Mean of ``values`` (n,) and its percentile bootstrap interval over the n instances (NaN-aware)."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return Interval(float("nan"), float("nan"), float("nan"))
    idx = _resample_indices(v.size, n_boot, seed)
    with np.errstate(invalid="ignore"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN resamples give NaN, dropped below
            return _interval(float(np.nanmean(v)), np.nanmean(v[idx], axis=1), level)


def paired_difference_ci(a: Sequence[float] | NDArray, b: Sequence[float] | NDArray, n_boot: int = 2000,
                         seed: int = 0, level: float = 0.95) -> Interval:
    """mean(a) - mean(b) over paired instances (a[i], b[i]) with a bootstrap interval on shared resamples."""
    va, vb = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if va.shape != vb.shape:
        raise ValueError(f"paired_difference_ci: shapes {va.shape} and {vb.shape} differ")
    return bootstrap_mean_ci(va - vb, n_boot, seed, level)


def run_solver_study(
    predictions: Sequence[Prediction],
    objects: Mapping[int, SolverObject],
    variants: Iterable[str] = STUDY_VARIANTS,
    pairs: Sequence[tuple[str, str]] | None = None,
    n_boot: int = 2000,
    seed: int = 0,
    progress: bool = True,
) -> SolverStudy:
    """Run the variants on predictions with GT and add bootstrap intervals (module docstring).

    ``pairs`` defaults to every pair of the Table-1 variants present plus (A2, hipose_reference),
    (A2, hipose+icp) and (bit<k>, A2) for the bit sweep."""
    names = expand_variant_names(list(variants))
    comparison = compare_solvers(predictions, names, dict(objects), seed=seed, progress=progress)
    n = len(predictions)
    add_s = {name: bootstrap_mean_ci(100.0 * comparison.instances[name].hit, n_boot, seed)
             for name in comparison.instances}
    precision = {}
    for name, outcome in comparison.instances.items():
        if outcome.precision_fit.shape[1]:
            precision[name] = [bootstrap_mean_ci(100.0 * outcome.precision_fit[:, j], n_boot, seed)
                               for j in range(outcome.precision_fit.shape[1])]
    if pairs is None:
        t1 = [v for v in TABLE1_IDS if v in comparison.instances]
        pairs = [(t1[i], t1[j]) for i in range(len(t1)) for j in range(i + 1, len(t1))]
        pairs += [("A2", v) for v in ("hipose_reference", "hipose+icp") if v in comparison.instances]
        pairs += [(v, "A2") for v in comparison.instances if v.startswith("bit") and "A2" in comparison.instances]
    pairwise = []
    for a, b in pairs:
        if a not in comparison.instances or b not in comparison.instances:
            raise ValueError(f"run_solver_study: pair ({a}, {b}) names a variant that was not run")
        diff = paired_difference_ci(100.0 * comparison.instances[a].hit, 100.0 * comparison.instances[b].hit,
                                    n_boot, seed)
        verdict = "tie" if not (diff.lo > 0 or diff.hi < 0) else (a if diff.lo > 0 else b)
        pairwise.append(PairwiseDifference(a, b, diff, verdict))
    return SolverStudy(comparison, add_s, precision, pairwise, n, n_boot, seed)


def paper_numbers(baselines_dir: str | Path) -> dict[str, dict[str, float]]:
    """Quoted paper numbers of Tab. 1 (ADD(-S) per id), Tab. 2 (precision per iteration, 'final') and
    Fig. 4 (mean ADD(-S) per initial bit) from the transcribed ``baselines/*.yaml``; {} when absent."""
    folder = Path(baselines_dir)
    out: dict[str, dict[str, float]] = {}
    specs = {"table1": ("tab1_ablation.yaml", "add_s"), "fig4": ("fig4_initial_bit.yaml", "mean")}
    for key, (file, column) in specs.items():
        path = folder / file
        if path.is_file():
            rows = yaml.safe_load(path.read_text())["rows"]
            out[key] = {str(r["key"]): float(r["values"][column]) for r in rows if column in r["values"]}
    path = folder / "tab2_outlier_precision.yaml"
    if path.is_file():
        out["table2"] = {str(k): float(v) for k, v in yaml.safe_load(path.read_text())["rows"][0]["values"].items()}
    return out


def _fmt(iv: Interval | None, digits: int = 1) -> str:
    if iv is None or not math.isfinite(iv.value):
        return "–"
    return f"{iv.value:.{digits}f} [{iv.lo:.{digits}f}, {iv.hi:.{digits}f}]"


def study_to_dict(study: SolverStudy) -> dict[str, object]:
    """JSON-ready: per-variant rows (+ interval), per-level precision intervals, pairwise verdicts."""
    rows = []
    for r in study.comparison.rows:
        iv = study.add_s[r.variant]
        rows.append({**r.__dict__, "add_s_ci95": [iv.lo, iv.hi]})
    return {
        "n_instances": study.n_instances,
        "bootstrap": {"n_boot": study.n_boot, "seed": study.seed, "level": 0.95, "kind": "percentile, over instances"},
        "variants": rows,
        "precision_per_level_pct": {k: [[iv.value, iv.lo, iv.hi] for iv in v] for k, v in study.precision.items()},
        "pairwise": [{"a": d.a, "b": d.b, "diff_pct": d.diff.value, "ci95": [d.diff.lo, d.diff.hi],
                      "verdict": d.verdict} for d in study.pairwise],
    }


def study_to_markdown(
    study: SolverStudy,
    paper: Mapping[str, Mapping[str, float]] | None = None,
    column: str = "demo network",
    extra: Mapping[str, SolverStudy] | None = None,
    notes: Sequence[str] = (),
) -> str:
    """Table 1, Table 2 and Figure 4 with the ``column`` (this study) next to the paper's numbers;
    ``extra`` adds one column per other study on the same instances (e.g. a fitted simulator);
    ``notes`` are printed under the header (say there which error model a simulated column used)."""
    paper = paper or {}
    extra = extra or {}
    rows = {r.variant: r for r in study.comparison.rows}
    heads = [column, *extra]
    lines = [f"Bootstrap 95 % intervals over {study.n_instances} instances ({study.n_boot} resamples, seed "
             f"{study.seed}); ADD(-S) at 0.1 d in %.", *[f"- {n}" for n in notes], "",
             "### Table 1 (ADD(-S) %)", "",
             "| id | paper | " + " | ".join(heads) + " | med. rot (deg) | med. trans (mm) |",
             "|" + "---|" * (len(heads) + 4)]
    for name in [*TABLE1_IDS, "hipose_reference", "hipose+icp"]:
        if name not in rows:
            continue
        quoted = paper.get("table1", {}).get(name)
        cells = [_fmt(study.add_s[name])] + [_fmt(extra[h].add_s.get(name)) for h in extra]
        lines.append(f"| {name} | {'' if quoted is None else f'{quoted:.2f}'} | " + " | ".join(cells)
                     + f" | {rows[name].median_rot_err_deg:.2f} | {rows[name].median_trans_err_mm:.2f} |")
    if "A2" in study.precision:
        levels = study.precision["A2"]
        quoted2 = paper.get("table2", {})
        lines += ["", "### Table 2 (A2: precision of the fitted correspondences per pruning iteration, %)", "",
                  "| iteration | paper | " + " | ".join(heads) + " |", "|" + "---|" * (len(heads) + 2)]
        for j, iv in enumerate(levels):
            q = quoted2.get(str(j + 1))
            others = [_fmt(extra[h].precision.get("A2", [None] * (j + 1))[j]) for h in extra]
            lines.append(f"| {j + 1} | {'' if q is None else q} | " + " | ".join([_fmt(iv), *others]) + " |")
        if "final" in quoted2:
            lines.append(f"| final (paper) | {quoted2['final']} | |")
    bits = [v for v in rows if v.startswith("bit")]
    if bits:
        lines += ["", "### Figure 4 (initial bit; mean ADD(-S) %)", "", "| initial bit | paper | "
                  + " | ".join(heads) + " |", "|" + "---|" * (len(heads) + 2)]
        for name in bits:
            q = paper.get("fig4", {}).get(name[3:])
            cells = [_fmt(study.add_s[name])] + [_fmt(extra[h].add_s.get(name)) for h in extra]
            lines.append(f"| {name[3:]} | {'' if q is None else f'{q:.2f}'} | " + " | ".join(cells) + " |")
    if study.pairwise:
        lines += ["", "### Paired differences (ADD(-S) points, a - b)", "", "| a | b | a - b | verdict |",
                  "|---|---|---|---|"]
        lines += [f"| {d.a} | {d.b} | {_fmt(d.diff)} | {d.verdict} |" for d in study.pairwise]
    return "\n".join(lines) + "\n"


def simulator_gaps(network: SolverStudy, simulated: SolverStudy, tolerance_pts: float = 3.0) -> dict[str, object]:
    """Simulated minus network, per variant (ADD(-S) points) and per A2 pruning iteration (precision
    points), with ``within`` = |gap| <= tolerance (the issue's 3-point criterion) and the worst gap."""
    per_variant = {v: simulated.add_s[v].value - iv.value for v, iv in network.add_s.items() if v in simulated.add_s}
    per_level: list[float] = []
    if "A2" in network.precision and "A2" in simulated.precision:
        per_level = [s.value - n.value for n, s in zip(network.precision["A2"], simulated.precision["A2"])]
    values = [abs(v) for v in [*per_variant.values(), *per_level] if math.isfinite(v)]
    worst = max(values, default=float("nan"))
    return {"tolerance_pts": tolerance_pts, "add_s_gap_pts": per_variant, "precision_gap_pts": per_level,
            "max_abs_gap_pts": worst, "within": bool(values) and worst <= tolerance_pts}
