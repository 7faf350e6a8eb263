"""Side-by-side comparison of solver variants on the same predictions (paper Tab. 1 / Tab. 2 style).

Metrics per variant: ADD(-S) recall at 0.1 d (ADD for non-symmetric objects, ADI for symmetric
ones, over the object's model points, computed by ``hipose_bop.metrics``), median rotation error
(against the GT rotation projected onto SO(3)) and translation error, median and p95 time per
instance (wall time of the whole solve call). A failed solve counts as a miss with infinite error.
The per-iteration table averages the hierarchical solver's ``precision_fit`` per level over
instances with GT.
"""

from __future__ import annotations

import csv
import io
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from tqdm.auto import tqdm

from hipose_bop import metrics
from hipose_bop.data.io import atomic_write
from hipose_bop.encoding.regions import build_region_tables
from hipose_bop.encoding.surface import (
    EncodingFileError,
    encoding_path,
    load_dataset_encoding,
    mesh_to_encoding,
    resolve_model_kind,
)
from hipose_bop.geometry import rotation_angle_deg
from hipose_bop.solvers.prediction import Prediction
from hipose_bop.solvers.simulate import (
    SimulationConfig,
    SimulationObject,
    depth_to_box_points,
    model_to_box_xywh,
    points_to_object_mask,
    simulate_prediction,
    simulation_object_from_arrays,
)
from hipose_bop.solvers.variants import SolverObject, expand_variant_names, get_variant, solve

__all__ = [
    "ComparisonRow",
    "InstanceOutcomes",
    "PrecisionRow",
    "SolverComparison",
    "add_error_mm",
    "adi_error_mm",
    "compare_solvers",
    "simulate_dataset_predictions",
    "write_comparison",
    "objects_from_dataset",
]


def add_error_mm(R_e: NDArray, t_e: NDArray, R_g: NDArray, t_g: NDArray, pts_mm) -> float:
    """ADD (mm) of ``hipose_bop.metrics`` (bop_toolkit ``pose_error.add``); pts (M, 3) or a PointModel."""
    return metrics.add(R_e, t_e, R_g, t_g, pts_mm)


def adi_error_mm(R_e: NDArray, t_e: NDArray, R_g: NDArray, t_g: NDArray, pts_mm) -> float:
    """ADI / ADD-S (mm) of ``hipose_bop.metrics`` (bop_toolkit ``pose_error.adi``)."""
    return metrics.adi(R_e, t_e, R_g, t_g, pts_mm)


# The columns of a ComparisonRow that depend on the machine and its load, not on the seed.
TIMING_FIELDS = ("median_time_ms", "p95_time_ms")


@dataclass(frozen=True)
class ComparisonRow:
    """One variant's summary; errors in degrees / mm, times in ms, recall in %."""

    variant: str
    n_instances: int
    n_success: int
    add_s_recall_pct: float
    median_rot_err_deg: float
    median_trans_err_mm: float
    median_time_ms: float
    p95_time_ms: float


@dataclass(frozen=True)
class PrecisionRow:
    """Mean per-level precision (fraction) of a hierarchical variant; ``final`` = final fit set."""

    variant: str
    n_instances: int
    per_level: tuple[float, ...]
    final: float


@dataclass(frozen=True)
class InstanceOutcomes:
    """One variant's per-instance outcomes, in prediction order (for bootstrap intervals).

    hit (n,) bool ADD(-S) < 0.1 d; rot_err_deg, trans_err_mm (n,) (inf for a failed solve);
    time_ms (n,); precision_fit (n, L) per-level precision of a hierarchical variant (NaN rows for
    failed solves; L = 0 for the other solvers).
    """

    hit: NDArray[np.bool_]
    rot_err_deg: NDArray[np.float64]
    trans_err_mm: NDArray[np.float64]
    time_ms: NDArray[np.float64]
    precision_fit: NDArray[np.float64]


@dataclass(frozen=True)
class SolverComparison:
    rows: list[ComparisonRow]
    precision: list[PrecisionRow]
    instances: dict[str, InstanceOutcomes] = field(default_factory=dict)

    def to_markdown(self, timings: bool = True) -> str:
        """Both tables as Markdown; ``timings=False`` leaves the time columns out (they differ on every run,
        the rest is fixed by the seed)."""
        head = "| variant | n | success | ADD(-S) 0.1d (%) | med. rot (deg) | med. trans (mm) |"
        head += " med. time (ms) | p95 time (ms) |" if timings else ""
        lines = [head, "|" + "---|" * (8 if timings else 6)]
        for r in self.rows:
            line = (
                f"| {r.variant} | {r.n_instances} | {r.n_success} | {r.add_s_recall_pct:.2f} | "
                f"{r.median_rot_err_deg:.3f} | {r.median_trans_err_mm:.3f} |"
            )
            lines.append(line + (f" {r.median_time_ms:.2f} | {r.p95_time_ms:.2f} |" if timings else ""))
        if self.precision:
            width = max(len(p.per_level) for p in self.precision)
            lines += ["", "Per-iteration precision (% of fitted correspondences within 10 mm of GT)", ""]
            lines.append("| variant | n | " + " | ".join(f"it {i + 1}" for i in range(width)) + " | final |")
            lines.append("|" + "---|" * (width + 3))
            for p in self.precision:
                cells = [f"{100 * v:.1f}" for v in p.per_level] + [""] * (width - len(p.per_level))
                lines.append(f"| {p.variant} | {p.n_instances} | " + " | ".join(cells) + f" | {100 * p.final:.1f} |")
        return "\n".join(lines) + "\n"

    def rows_csv(self, timings: bool = True) -> str:
        """One CSV row per variant; ``timings=False`` leaves the time columns out (see ``to_markdown``)."""
        fields = [k for k in ComparisonRow.__dataclass_fields__ if timings or k not in TIMING_FIELDS]
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(fields)
        for r in self.rows:
            writer.writerow([getattr(r, k) for k in fields])
        return buf.getvalue()

    def precision_csv(self) -> str:
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        width = max((len(p.per_level) for p in self.precision), default=0)
        writer.writerow(["variant", "n_instances"] + [f"it{i + 1}" for i in range(width)] + ["final"])
        for p in self.precision:
            writer.writerow([p.variant, p.n_instances, *p.per_level, *[""] * (width - len(p.per_level)), p.final])
        return buf.getvalue()


def _nearest_rotation(R: NDArray) -> NDArray:
    """Closest rotation (SVD) to a GT matrix: real BOP GT is slightly non-orthonormal (det up to
    1.003), which pushes trace(R_e R_g^T) above 3 and hides rotation errors below about 1 deg."""
    U, _, Vt = np.linalg.svd(np.asarray(R, dtype=np.float64))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def _percentile_or_inf(values: list[float], q: float) -> float:
    """Percentile that keeps failures (inf) as inf instead of the NaN of inf - inf interpolation."""
    if not values:
        return float("nan")
    big = 1e300
    value = float(np.percentile(np.minimum(np.asarray(values, dtype=np.float64), big), q))
    return float("inf") if value >= big else value


def compare_solvers(
    predictions: Sequence[Prediction],
    variants: Iterable[str],
    objects: dict[int, SolverObject],
    seed: int = 0,
    progress: bool = True,
) -> SolverComparison:
    """Run every variant on every prediction (which must carry a GT pose) and summarise.

    ``objects`` maps obj_id to a SolverObject whose ``model_points_mm`` and ``diameter_mm`` are set
    (the ADD(-S) points and threshold); ``symmetric`` selects ADI.
    """
    names = expand_variant_names(list(variants))
    parsed = [get_variant(name, seed=seed) for name in names]
    for i, p in enumerate(predictions):
        if not p.has_gt:
            raise ValueError(f"compare_solvers: prediction {i} (obj {p.obj_id}) has no GT pose")
        obj = objects.get(p.obj_id)
        if obj is None:
            raise ValueError(f"compare_solvers: no SolverObject for obj_id {p.obj_id} (prediction {i})")
        if obj.model_points_mm is None or not np.isfinite(obj.diameter_mm):
            raise ValueError(f"compare_solvers: SolverObject {p.obj_id} needs model_points_mm and diameter_mm")
    # One PointModel per object: its hull and KD-tree are reused by every ADI evaluation.
    point_models = {obj_id: metrics.as_point_model(obj.model_points_mm) for obj_id, obj in objects.items()
                    if obj.model_points_mm is not None and obj_id in {p.obj_id for p in predictions}}
    rows, precision_rows = [], []
    instances: dict[str, InstanceOutcomes] = {}
    for variant in tqdm(parsed, desc="solver variants", disable=not progress):
        ok_count, hits, rot, trans, times, level_prec, final_prec = 0, 0, [], [], [], [], []
        hit_list: list[bool] = []
        prec_by_instance: list[NDArray[np.float64] | None] = []
        for p in predictions:
            obj = objects[p.obj_id]
            start = time.perf_counter()  # timed here so failures and every solver are timed alike
            result = solve(variant, p, obj, seed=seed)
            times.append(1000.0 * (time.perf_counter() - start))
            if not result.success:
                rot.append(np.inf)
                trans.append(np.inf)
                hit_list.append(False)
                prec_by_instance.append(None)
                continue
            ok_count += 1
            R_gt, t_gt_mm = p.R_gt, p.t_gt_mm
            assert R_gt is not None and t_gt_mm is not None  # every prediction's GT was checked above
            error_fn = adi_error_mm if obj.symmetric else add_error_mm
            err = error_fn(result.R, result.t_mm, R_gt, t_gt_mm, point_models[p.obj_id])
            hits += err < 0.1 * obj.diameter_mm
            hit_list.append(bool(err < 0.1 * obj.diameter_mm))
            prec_by_instance.append(None)
            rot.append(float(rotation_angle_deg(result.R, _nearest_rotation(R_gt))))
            trans.append(float(np.linalg.norm(result.t_mm - t_gt_mm)))
            if result.levels is not None and len(result.levels.precision_fit):
                level_prec.append(result.levels.precision_fit)
                final_prec.append(float(result.diagnostics["precision_final"]))
                prec_by_instance[-1] = np.asarray(result.levels.precision_fit, dtype=np.float64)
        n = len(predictions)
        instances[variant.name] = _instance_outcomes(hit_list, rot, trans, times, prec_by_instance)
        rows.append(
            ComparisonRow(
                variant=variant.name,
                n_instances=n,
                n_success=ok_count,
                add_s_recall_pct=100.0 * hits / n if n else float("nan"),
                median_rot_err_deg=_percentile_or_inf(rot, 50),
                median_trans_err_mm=_percentile_or_inf(trans, 50),
                median_time_ms=_percentile_or_inf(times, 50),
                p95_time_ms=_percentile_or_inf(times, 95),
            )
        )
        if level_prec:
            precision_rows.append(
                PrecisionRow(
                    variant=variant.name,
                    n_instances=len(level_prec),
                    per_level=tuple(float(v) for v in np.mean(np.stack(level_prec), axis=0)),
                    final=float(np.mean(final_prec)),
                )
            )
    return SolverComparison(rows=rows, precision=precision_rows, instances=instances)


def _instance_outcomes(
    hit: list[bool], rot: list[float], trans: list[float], times: list[float],
    precision: list[NDArray[np.float64] | None],
) -> InstanceOutcomes:
    # Hierarchical levels all have the same length for one variant; a failed solve gets a NaN row.
    width = max((len(p) for p in precision if p is not None), default=0)
    table = np.full((len(precision), width), np.nan)
    for i, row in enumerate(precision):
        if row is not None:
            table[i, : len(row)] = row
    return InstanceOutcomes(np.asarray(hit, dtype=bool), np.asarray(rot, dtype=np.float64),
                            np.asarray(trans, dtype=np.float64), np.asarray(times, dtype=np.float64), table)


def write_comparison(comparison: SolverComparison, out_dir: str, stem: str = "compare_solvers",
                     timings: bool = True) -> list[str]:
    """Write ``<stem>.csv``, ``<stem>_precision.csv`` and ``<stem>.md`` atomically; returns the paths.
    ``timings=False``: without the time columns, so a rerun with the same seed writes the same bytes."""
    out = Path(out_dir)
    paths = [out / f"{stem}.csv", out / f"{stem}_precision.csv", out / f"{stem}.md"]
    texts = (comparison.rows_csv(timings), comparison.precision_csv(), comparison.to_markdown(timings))
    for path, text in zip(paths, texts):
        with atomic_write(path) as handle:
            handle.write(text)
    return [str(p) for p in paths]


def simulate_dataset_predictions(
    dataset,  # hipose_bop.data.BopDataset (not imported at module level to keep the import light)
    split: str,
    sim_objects: dict[int, SimulationObject],
    config: SimulationConfig,
    seed: int = 0,
    use_targets: bool = True,
    max_instances: int | None = None,
    box_margin: float = 0.1,
    visible_tol_mm: float = 15.0,
    progress: bool = True,
) -> list[Prediction]:
    """Simulate one prediction per GT instance of the split (restricted to the BOP'19 targets when
    ``use_targets`` and the file exists), from the real/rendered depth inside the GT model box.

    Each instance's randomness comes from SeedSequence([seed, scene, im, gt index]) so adding or
    removing instances does not change the others. Objects missing from ``sim_objects`` are skipped.
    """
    wanted: dict[tuple[int, int], set[int]] | None = None
    target_file = dataset.targets_path("test_targets_bop19.json")
    if use_targets and target_file.is_file():
        wanted = {}
        for target in dataset.targets_bop19():
            wanted.setdefault((target.scene_id, target.im_id), set()).add(target.obj_id)
    images = (
        sorted(wanted)
        if wanted is not None
        else [(s, i) for s in dataset.scene_ids(split) for i in dataset.image_ids(split, s)]
    )
    predictions: list[Prediction] = []
    for scene_id, im_id in tqdm(images, desc="simulating predictions", disable=not progress):
        gts = dataset.gt(split, scene_id, im_id)
        if not any(g.obj_id in sim_objects for g in gts):
            continue
        camera = dataset.camera(split, scene_id, im_id)
        depth = dataset.depth_mm(split, scene_id, im_id)
        for gt_idx, gt in enumerate(gts):
            if gt.obj_id not in sim_objects or (wanted is not None and gt.obj_id not in wanted[(scene_id, im_id)]):
                continue
            obj = sim_objects[gt.obj_id]
            box = model_to_box_xywh(obj.vertices_mm, gt.R, gt.t_mm, camera.K, depth.shape[1], depth.shape[0])
            grow = box_margin * box[2:]
            box = np.concatenate([box[:2] - grow / 2, box[2:] + grow])
            points, _ = depth_to_box_points(depth, camera.K, box)
            if points.shape[0] == 0:
                continue
            on_object = points_to_object_mask(points, gt.R, gt.t_mm, obj, visible_tol_mm)
            if not on_object.any():
                continue
            rng = np.random.default_rng(np.random.SeedSequence([seed, scene_id, im_id, gt_idx]))
            sim = simulate_prediction(points, on_object, gt.R, gt.t_mm, obj, config, rng, gt.obj_id, scene_id, im_id)
            predictions.append(sim.prediction)
            if max_instances is not None and len(predictions) >= max_instances:
                return predictions
    return predictions


def objects_from_dataset(
    dataset,  # hipose_bop.data.BopDataset
    obj_ids: Iterable[int],
    encode_missing: bool = False,
    seed: int = 0,
) -> tuple[dict[int, SolverObject], dict[int, SimulationObject]]:
    """Solver and simulator objects for a BOP dataset: the encoding from ``models_codes/`` (or,
    with ``encode_missing``, computed on the fly from the model, not saved), region tables, the
    eval-model vertices as ADD(-S) points, the encoding vertices for ICP, diameter and symmetry."""
    infos = dataset.models_info("eval")
    symmetric = set(dataset.params.symmetric_obj_ids)
    solver_objects: dict[int, SolverObject] = {}
    sim_objects: dict[int, SimulationObject] = {}
    for obj_id in sorted(set(obj_ids)):
        if obj_id not in infos or not dataset.has_model(obj_id, "eval"):
            continue  # real GT may list objects without a model (e.g. the LM-O test frame)
        try:
            enc = load_dataset_encoding(dataset, obj_id)
        except (EncodingFileError, FileNotFoundError) as error:
            if not encode_missing:
                raise ValueError(
                    f"no usable encoding {encoding_path(dataset.path, obj_id)} for obj {obj_id} ({error}); "
                    "run the encoder first or pass --encode-missing"
                ) from error
            mesh = dataset.load_model(obj_id, resolve_model_kind(dataset, obj_id))
            enc = mesh_to_encoding(mesh.vertices_mm, mesh.faces, seed=seed, obj_id=obj_id)
        solver_objects[obj_id] = SolverObject(
            obj_id=obj_id,
            tables=build_region_tables(enc.code_points_mm),
            model_points_mm=dataset.load_model(obj_id, "eval").vertices_mm,
            diameter_mm=float(infos[obj_id].diameter_mm),
            symmetric=obj_id in symmetric,
            icp_points_mm=enc.vertices_mm,
        )
        sim_objects[obj_id] = simulation_object_from_arrays(enc.vertices_mm, enc.vertex_codes, enc.code_points_mm)
    return solver_objects, sim_objects
