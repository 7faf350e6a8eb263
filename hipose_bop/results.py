"""BOP19 results CSV: load, save (atomic), validate and merge (layer 1; imports nothing above numpy).

Format (docs/bop_rules.md §6): header ``scene_id,im_id,obj_id,score,R,t,time`` on line 1 (a UTF-8 BOM before
it is tolerated, as bop_toolkit checks ``header in line``), then one estimate per line with 7
comma-separated fields; R = 9 space-separated numbers (row-major), t = 3 numbers in mm, time in seconds
(-1 = unknown). All estimates of one image must carry the same time within 1 ms (bop_toolkit
``inout.check_consistent_timings``). File names follow ``METHOD_DATASET-SPLIT[-TYPE][_ID].csv``.

Beyond bop_toolkit's checks (docs/reliability.md): R must be a rotation (max |RᵀR - I| <= 0.02 and
det(R) > 0; the BOP server expects rotation matrices) unless ``allow_non_rotation`` turns that into a
warning, and score and time must be finite.
"""

from __future__ import annotations

import itertools
import os
import re
import warnings
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from hipose_bop.atomic import atomic_write
from hipose_bop.file_io import file_sha256, iter_text_lines

__all__ = [
    "BOP19_HEADER",
    "ROTATION_TOLERANCE",
    "TIME_TOLERANCE_S",
    "rotation_problem",
    "PoseEstimate",
    "Problem",
    "ResultFileName",
    "parse_result_filename",
    "load_bop19_csv",
    "save_bop19_csv_atomic",
    "validate_bop19_csv",
    "check_consistent_timings",
    "estimates_to_image_times",
    "merge_bop19_csvs",
]

BOP19_HEADER = "scene_id,im_id,obj_id,score,R,t,time"
TIME_TOLERANCE_S = 0.001
# max |R^T R - I| accepted as a rotation: the LM-O GT rotations themselves (scene_gt.json, 1445 test
# instances) deviate up to 0.0094, so 1e-3 would refuse BOP's own annotations; 2R, 0 or a shear do not pass.
ROTATION_TOLERANCE = 0.02
_BOM = "\ufeff"


@dataclass
class PoseEstimate:
    """One pose estimate of a BOP19 results file.

    R: (3, 3) float64 rotation (model -> camera), t_mm: (3,) float64 translation in mm,
    time_s: processing time of the whole image in seconds (-1 if unknown).
    """

    scene_id: int
    im_id: int
    obj_id: int
    score: float
    R: NDArray[np.float64]
    t_mm: NDArray[np.float64]
    time_s: float = -1.0

    def __post_init__(self) -> None:
        self.R = np.asarray(self.R, dtype=np.float64).reshape(3, 3)
        self.t_mm = np.asarray(self.t_mm, dtype=np.float64).reshape(3)


@dataclass(frozen=True)
class Problem:
    """One problem found by :func:`validate_bop19_csv`; ``line`` is 1-based (None = whole file);
    ``severity`` "error" (the file is refused) or "warning" (accepted, e.g. ``allow_non_rotation``)."""

    path: str
    line: int | None
    field: str
    value: str
    message: str
    severity: str = "error"

    def __str__(self) -> str:
        where = f"{self.path}:{self.line}" if self.line is not None else self.path
        return f"{where}: {self.field}: {self.message} (got {self.value!r})"


@dataclass(frozen=True)
class ResultFileName:
    """Parts of a result file name ``METHOD_DATASET-SPLIT[-TYPE][_ID].csv``."""

    method: str
    dataset: str
    split: str
    split_type: str | None = None
    optional_id: str | None = None


_NAME_RE = re.compile(r"^(?P<stem>.+?)\.(?P<ext>csv|json|json\.gz)$")


def parse_result_filename(path: str | os.PathLike[str]) -> ResultFileName:
    """Parse ``METHOD_DATASET-SPLIT[-TYPE][_ID].{csv,json,json.gz}`` like bop_toolkit
    ``inout.parse_result_filename``: the method is the text before the first "_", the dataset
    and split come from the second "_" field split on "-"."""
    name = Path(path).name
    match = _NAME_RE.match(name)
    if match is None:
        raise ValueError(f"{name}: result file name must end with .csv, .json or .json.gz")
    parts = match.group("stem").split("_")
    if len(parts) < 2 or not parts[0]:
        raise ValueError(
            f"{name}: result file name must be METHOD_DATASET-SPLIT[-TYPE][_ID].csv "
            "(method without '_')"
        )
    ds_parts = parts[1].split("-")
    if len(ds_parts) < 2 or not ds_parts[0] or not ds_parts[1]:
        raise ValueError(f"{name}: second '_' field must be DATASET-SPLIT[-TYPE]; got {parts[1]!r}")
    return ResultFileName(
        method=parts[0],
        dataset=ds_parts[0],
        split=ds_parts[1],
        split_type=ds_parts[2] if len(ds_parts) > 2 else None,
        optional_id="_".join(parts[2:]) if len(parts) > 2 else None,
    )


def _parse_numbers(text: str, count: int) -> NDArray[np.float64] | None:
    tokens = text.split()
    if len(tokens) != count:
        return None
    try:
        values = np.array([float(tok) for tok in tokens], dtype=np.float64)
    except ValueError:
        return None
    return values


def rotation_problem(R: NDArray[np.float64], tolerance: float = ROTATION_TOLERANCE) -> str | None:
    """Why a (3, 3) matrix is not a rotation (max |RᵀR - I| > tolerance, or det(R) <= 0), else None."""
    R = np.asarray(R, dtype=np.float64).reshape(3, 3)
    residual = float(np.abs(R.T @ R - np.eye(3)).max())
    det = float(np.linalg.det(R))
    if residual > tolerance:
        return f"not a rotation matrix: max |R^T R - I| = {residual:.3g} > {tolerance:g} (det {det:.3g})"
    if det <= 0:
        return f"not a rotation matrix: det(R) = {det:.3g} (a reflection; expected det = +1)"
    return None


_ID_LIMIT = 2**63


def _parse_row(
    path: str, line_no: int, line: str, allow_non_rotation: bool = False
) -> tuple[PoseEstimate | None, list[Problem]]:
    """Parse one data line; returns the estimate (None if broken) and the problems found (a
    non-rotation R is a warning with ``allow_non_rotation``, and the estimate is kept)."""
    problems: list[Problem] = []
    elems = line.split(",")
    if len(elems) != 7:
        message = f"expected 7 comma-separated fields, got {len(elems)}"
        problems.append(Problem(path, line_no, "line", line[:80], message))
        return None, problems
    ids: list[int] = []
    for name, text in zip(("scene_id", "im_id", "obj_id"), elems[:3]):
        try:
            value = int(text)
            if not 0 <= value < _ID_LIMIT:  # ids go into int64 arrays (the toolkit's numpy tables too)
                raise ValueError
            ids.append(value)
        except ValueError:  # also Python's limit on integer-string length
            problems.append(Problem(path, line_no, name, text, "expected a non-negative integer below 2^63"))
    try:
        score = float(elems[3])
        if not np.isfinite(score):
            raise ValueError
    except ValueError:
        problems.append(Problem(path, line_no, "score", elems[3], "expected a finite number"))
        score = float("nan")
    R = _parse_numbers(elems[4], 9)
    if R is None or not np.all(np.isfinite(R)):
        problems.append(Problem(path, line_no, "R", elems[4], "expected 9 finite space-separated numbers"))
    t = _parse_numbers(elems[5], 3)
    if t is None or not np.all(np.isfinite(t)):
        problems.append(Problem(path, line_no, "t", elems[5], "expected 3 finite space-separated numbers (mm)"))
    try:
        time_s = float(elems[6])
        if not np.isfinite(time_s):
            raise ValueError
    except ValueError:
        problems.append(Problem(path, line_no, "time", elems[6].strip(),
                                "expected a finite number (seconds, -1 = unknown)"))
        time_s = float("nan")
    if problems:
        return None, problems
    assert R is not None and t is not None
    why = rotation_problem(R)
    if why is not None:
        severity = "warning" if allow_non_rotation else "error"
        hint = "scored as given (--allow-non-rotation)" if allow_non_rotation else "--allow-non-rotation accepts it"
        problems.append(Problem(path, line_no, "R", elems[4], f"{why}; {hint}", severity))
        if not allow_non_rotation:
            return None, problems
    est = PoseEstimate(ids[0], ids[1], ids[2], score, R.reshape(3, 3), t, time_s)
    return est, problems


def _read_lines(path: Path) -> Iterator[str]:
    """The lines of a results CSV, streamed under the input size cap (hipose_bop.file_io): split on
    "\n" only, like iterating a file (a final newline does not create an empty line), "\r" stripped."""
    for line in iter_text_lines(path, "BOP19 results CSV file", error=ValueError):
        yield line.rstrip("\r")


def _scan(path: Path, allow_non_rotation: bool = False) -> tuple[list[PoseEstimate], list[Problem]]:
    spath = str(path)
    problems: list[Problem] = []
    estimates: list[PoseEstimate] = []
    lines = _read_lines(path)
    first = next(lines, None)
    rows: Iterable[str] = lines
    first_row = 2
    if first is not None and BOP19_HEADER in first:
        if first.lstrip(_BOM) != BOP19_HEADER:
            problems.append(Problem(spath, 1, "header", first, f"header must be exactly {BOP19_HEADER!r}"))
    else:
        problems.append(Problem(spath, 1, "header", first or "", f"line 1 must be the header {BOP19_HEADER!r}"))
        rows, first_row = itertools.chain([] if first is None else [first], lines), 1
    for line_no, line in enumerate(rows, start=first_row):
        est, row_problems = _parse_row(spath, line_no, line, allow_non_rotation)
        problems.extend(row_problems)
        if est is not None:
            estimates.append(est)
    return estimates, problems


def load_bop19_csv(path: str | os.PathLike[str], allow_non_rotation: bool = False) -> list[PoseEstimate]:
    """Load a BOP19 results CSV (tolerates a missing final newline and a UTF-8 BOM).

    Raises ValueError naming the file, line number, field and offending value on the first
    malformed line (blank lines included, as in bop_toolkit), a non-rotation R included; with
    ``allow_non_rotation`` those estimates are kept and one warning says how many there are.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"results file not found: {path}")
    estimates, problems = _scan(path, allow_non_rotation)
    errors = [p for p in problems if p.severity == "error"]
    if errors:
        raise ValueError(str(errors[0]))
    if problems:
        warnings.warn(f"{len(problems)} estimate(s) with a non-rotation R, scored as given; first: {problems[0]}",
                      stacklevel=2)
    return estimates


def _format_row(est: PoseEstimate) -> str:
    R = " ".join(str(float(v)) for v in np.asarray(est.R, dtype=np.float64).reshape(9))
    t = " ".join(str(float(v)) for v in np.asarray(est.t_mm, dtype=np.float64).reshape(3))
    time_s = -1.0 if est.time_s is None else float(est.time_s)
    return f"{int(est.scene_id)},{int(est.im_id)},{int(est.obj_id)},{float(est.score)},{R},{t},{time_s}"


def save_bop19_csv_atomic(path: str | os.PathLike[str], estimates: Iterable[PoseEstimate]) -> Path:
    """Write estimates as a BOP19 CSV (header + one line per estimate, ``str(float)`` values,
    lines joined by "\\n" like bop_toolkit ``save_bop_results``) through a temp file + rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [BOP19_HEADER] + [_format_row(est) for est in estimates]
    with atomic_write(path, "w", encoding="utf-8", newline="") as handle:
        handle.write("\n".join(lines))
    return path


def check_consistent_timings(estimates: Sequence[PoseEstimate]) -> list[tuple[int, int, float, float]]:
    """Images whose estimates disagree on ``time_s`` by more than 1 ms.

    Returns (scene_id, im_id, min_time_s, max_time_s) per offending image (empty = consistent).
    """
    if not estimates:
        return []
    keys = np.array([(e.scene_id, e.im_id) for e in estimates], dtype=np.int64)
    times = np.array([e.time_s for e in estimates], dtype=np.float64)
    uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    t_min = np.full(len(uniq), np.inf)
    t_max = np.full(len(uniq), -np.inf)
    np.minimum.at(t_min, inverse, times)
    np.maximum.at(t_max, inverse, times)
    bad = np.flatnonzero(t_max - t_min > TIME_TOLERANCE_S)
    return [(int(uniq[i, 0]), int(uniq[i, 1]), float(t_min[i]), float(t_max[i])) for i in bad]


def estimates_to_image_times(estimates: Sequence[PoseEstimate],
                             source: str | os.PathLike[str] = "results") -> dict[tuple[int, int], float] | None:
    """Per-image time {(scene_id, im_id): time_s}, or None when times are unavailable (any
    estimate with time < 0), as bop_toolkit sets ``times_available = False``.

    Raises ValueError naming ``source`` (the results file) when the times of one image differ by more
    than 1 ms.
    """
    bad = check_consistent_timings(estimates)
    if bad:
        scene_id, im_id, _, _ = bad[0]
        raise ValueError(
            f"{source}: the running time for scene {scene_id} and image {im_id} is not the same for all "
            "estimates (expected one time per image, within 1 ms)"
        )
    if not estimates or any(e.time_s < 0 for e in estimates):
        return None
    return {(e.scene_id, e.im_id): float(e.time_s) for e in estimates}


def validate_bop19_csv(
    path: str | os.PathLike[str], check_name: bool = True, allow_non_rotation: bool = False
) -> list[Problem]:
    """Every problem of a BOP19 submission file (no problem of severity "error" = OK).

    Checks: the file name convention (when ``check_name``), the exact header on line 1, 7 fields per
    line, integer ids, a finite score, 9 + 3 finite numbers, R a rotation (max |RᵀR - I| <= 0.02,
    det > 0; a warning with ``allow_non_rotation``), a finite time, a non-empty result and one time
    per image within 1 ms.
    """
    path = Path(path)
    spath = str(path)
    if path.is_dir():
        return [Problem(spath, None, "file", spath, "is a folder; expected a BOP19 results CSV file")]
    if not path.is_file():
        return [Problem(spath, None, "file", spath, "file not found")]
    problems: list[Problem] = []
    if check_name:
        try:
            parse_result_filename(path)
        except ValueError as error:
            problems.append(Problem(spath, None, "file name", path.name, str(error)))
        if not path.name.endswith(".csv"):
            problems.append(Problem(spath, None, "file name", path.name, "a BOP19 pose submission must be a .csv"))
    try:
        estimates, row_problems = _scan(path, allow_non_rotation)
    except ValueError as error:
        return problems + [Problem(spath, None, "file", spath, str(error))]
    problems.extend(row_problems)
    if not estimates and not any(p.severity == "error" for p in row_problems):
        problems.append(Problem(spath, None, "content", "", "the result file holds no estimates"))
    for scene_id, im_id, t_min, t_max in check_consistent_timings(estimates):
        problems.append(
            Problem(
                spath,
                None,
                "time",
                f"{t_min}..{t_max}",
                f"scene {scene_id} image {im_id}: all estimates of an image must have the same time within 1 ms",
            )
        )
    return problems


@dataclass
class _MergeState:
    estimates: list[PoseEstimate] = field(default_factory=list)
    image_time: dict[tuple[int, int], float] = field(default_factory=dict)
    unknown: set[tuple[int, int]] = field(default_factory=set)


def _file_image_times(estimates: Sequence[PoseEstimate]) -> dict[tuple[int, int], float]:
    """Time of each image within one file: the shared time if the rows agree within 1 ms (a BOP-
    consistent file), else the sum of row times (HiPose writes seconds per detection, docs/method.md §10.2)."""
    groups: dict[tuple[int, int], list[float]] = {}
    for est in estimates:
        groups.setdefault((est.scene_id, est.im_id), []).append(float(est.time_s))
    out: dict[tuple[int, int], float] = {}
    for key, times in groups.items():
        arr = np.asarray(times)
        if np.any(arr < 0):
            out[key] = -1.0
        elif arr.max() - arr.min() <= TIME_TOLERANCE_S:
            out[key] = float(arr.max())
        else:
            out[key] = float(arr.sum())
    return out


def _refuse_repeated_inputs(paths: Sequence[Path]) -> None:
    """The same file twice (same path, another spelling, a link to it) or the same content under two
    names: merged, its rows would be doubled and its per-image time summed twice."""
    files: dict[tuple[int, int], Path] = {}
    contents: dict[tuple[int, str], Path] = {}
    for path in paths:
        try:
            info = path.stat()
        except OSError:
            continue  # load_bop19_csv names the missing or unreadable file
        identity = (info.st_dev, info.st_ino)
        if identity in files:
            raise ValueError(f"{path}: given twice (also as {files[identity]}); each input must be merged once")
        files[identity] = path
        if path.is_file():
            content = (info.st_size, file_sha256(path))
            if content in contents:
                raise ValueError(f"{path}: same content as {contents[content]}; merging a file with a copy of "
                                 "itself would double its rows and its per-image time")
            contents[content] = path


def merge_bop19_csvs(
    paths: Sequence[str | os.PathLike[str]], out: str | os.PathLike[str], time_policy: str = "sum"
) -> Path:
    """Merge per-object (or per-chunk) BOP19 CSVs into one submission with consistent times.

    time_policy: "sum" (default; per image, the sum over files of each file's image time — each
    per-object run processed the image on its own), "max" (the largest), or "keep" (times must
    already agree; raises ValueError otherwise). An image with an unknown time (< 0) in any file gets
    -1 everywhere. Rows with score == -1 (HiPose's failed estimates) are dropped.

    The inputs must be disjoint, since their times are summed: the same file twice (any spelling or
    link), two files of the same content, or one estimate (ids, score, R, t; the time may differ) in two
    files is refused with a ValueError naming both, before anything is written. Repeated rows inside
    one file are kept, as the file has them.
    """
    if time_policy not in ("sum", "max", "keep"):
        raise ValueError(f"merge_bop19_csvs: time_policy must be 'sum', 'max' or 'keep'; got {time_policy!r}")
    if not paths:
        raise ValueError("merge_bop19_csvs: no input files")
    inputs = [Path(p) for p in paths]
    _refuse_repeated_inputs(inputs)
    state = _MergeState()
    seen: dict[tuple[int, int, int, float, bytes, bytes], tuple[int, str]] = {}
    for index, path in enumerate(inputs):
        estimates = []
        for line_no, est in enumerate(load_bop19_csv(path), start=2):  # load refuses any bad line: row i is line i + 2
            if est.score == -1:
                continue
            row = (est.scene_id, est.im_id, est.obj_id, est.score, est.R.tobytes(), est.t_mm.tobytes())
            first = seen.setdefault(row, (index, f"{path}:{line_no}"))
            if first[0] != index:
                raise ValueError(f"{path}:{line_no}: the same estimate (scene {est.scene_id}, image {est.im_id}, "
                                 f"object {est.obj_id}) as {first[1]}; the inputs overlap (their times would be "
                                 "summed twice): merge disjoint files")
            estimates.append(est)
        state.estimates.extend(estimates)
        for key, time_s in _file_image_times(estimates).items():
            if time_s < 0:
                state.unknown.add(key)
            elif key not in state.image_time:
                state.image_time[key] = time_s
            elif time_policy == "sum":
                state.image_time[key] += time_s
            else:
                state.image_time[key] = max(state.image_time[key], time_s)
    if time_policy == "keep":
        bad = check_consistent_timings(state.estimates)
        if bad:
            scene_id, im_id, t_min, t_max = bad[0]
            raise ValueError(
                f"merge_bop19_csvs: scene {scene_id} image {im_id} has times {t_min}..{t_max} s across files "
                "(use time_policy='sum' or 'max')"
            )
    else:
        for est in state.estimates:
            key = (est.scene_id, est.im_id)
            est.time_s = -1.0 if key in state.unknown else state.image_time[key]
    return save_bop19_csv_atomic(out, state.estimates)
