"""The inputs of a BOP evaluation, shared by the BOP'19 and BOP'24 engines: the dataset and split a results
file is scored on, the refusal of a file that cannot score anything, and the warnings about estimates
that cannot score (bop_toolkit ignores them silently).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterable, Sequence
from pathlib import Path

from hipose_bop.data import BopDataset
from hipose_bop.data.io import BopFormatError
from hipose_bop.deprecation import renamed_keywords
from hipose_bop.results import PoseEstimate, parse_result_filename

__all__ = [
    "dataset_and_split",
    "require_estimates_on_targets",
    "untargeted_messages",
    "warn_inputs",
    "warn_untargeted",
]


@renamed_keywords(dataset_root="datasets_root")
def dataset_and_split(results_csv: Path, datasets_root: str | os.PathLike[str], dataset: str | None,
                      split: str | None) -> tuple[BopDataset, str]:
    """The dataset and split a results file is scored on: the arguments when given, else its BOP file
    name (``METHOD_DATASET-SPLIT[_TYPE].csv``); a name that does not parse is an error only when
    ``dataset`` is not given. A ``split`` that is not the one the name gives is refused
    (:func:`_check_split_of_name`)."""
    name = None
    try:
        name = parse_result_filename(results_csv)
    except ValueError:
        if dataset is None:
            raise
    ds = BopDataset(datasets_root, dataset or name.dataset)  # type: ignore[union-attr]  # name set unless dataset
    if name is not None and split is not None and name.dataset == ds.name:  # a name of another dataset says nothing
        _check_split_of_name(results_csv, ds, name.split, name.split_type, split)
    return ds, _resolve_split(ds, name.split if name else None, name.split_type if name else None, split)


def _check_split_of_name(results_csv: Path, ds: BopDataset, name_split: str, name_split_type: str | None,
                         split: str) -> None:
    """A split asked for must be the one the file name gives (the toolkit scores a file on the split of its
    name and nothing else): the same split folder when the name has a split type, else any type of the
    same split (``hb-test`` with ``test_kinect``). Another split has other GT under the same scene and
    image ids (a PBR split), so its score would be wrong without a word."""
    if name_split_type is not None:
        named = ds.resolve_split(name_split, name_split_type)
        if split == named:
            return
    else:
        named = name_split
        if split == name_split or split.startswith(f"{name_split}_"):
            return
    raise BopFormatError(f"{results_csv}: the file name gives split '{named}' but split '{split}' was asked for "
                         "(--split); a results file is scored on the split of its name "
                         "(METHOD_DATASET-SPLIT[-TYPE].csv): rename the file or leave --split out")


def _resolve_split(ds: BopDataset, name_split: str | None, name_split_type: str | None, split: str | None) -> str:
    """The split folder: ``--split``, else the file name's split and split type, the split type
    defaulting to the registry's (``hb-test`` -> ``test_primesense``, ``tudl-train`` -> ``train_render``),
    as bop_toolkit's ``get_split_params``."""
    return split if split is not None else ds.resolve_split(name_split, name_split_type)


def require_estimates_on_targets(estimates: Sequence[PoseEstimate], images: Iterable[tuple[int, int]],
                                 results_csv: Path, split: str, targets_path: Path) -> None:
    """Refuse a results file that cannot score anything: no estimate at all (``check-submission``
    refuses it too), or none on an image of the targets file (another split, image set or dataset: the
    toolkit would score 0 without a word). Estimates only partly outside the targets are warned about
    (:func:`untargeted_messages`)."""
    if not estimates:
        raise BopFormatError(f"{results_csv}: the result file holds no estimates (only the header); "
                             "expected one line per pose estimate")
    target_images = set(images)
    if any((e.scene_id, e.im_id) in target_images for e in estimates):
        return
    est_images = {(e.scene_id, e.im_id) for e in estimates}
    first = min(est_images)
    raise BopFormatError(
        f"{results_csv}: none of its {len(estimates)} estimates on {len(est_images)} images (first: scene "
        f"{first[0]} image {first[1]}) falls on one of the {len(target_images)} target images of {targets_path} "
        f"(split '{split}'); it would score 0. Check the dataset and split of the file name "
        "(METHOD_DATASET-SPLIT.csv), --dataset, --split and the targets file")


def untargeted_messages(estimates: Sequence[PoseEstimate], images: Iterable[tuple[int, int]],
                        obj_ids: Sequence[int]) -> list[str]:
    """One message per kind of estimate that cannot score: unknown object, scene or image of the target
    ``images`` (scene_id, im_id) (bop_toolkit ignores them silently), with the count and the first one;
    without the file name (see :func:`warn_inputs`)."""
    target_images = set(images)
    scenes = {s for s, _ in target_images}
    known = set(obj_ids)
    kinds: dict[str, list[PoseEstimate]] = {}
    for est in estimates:
        if est.obj_id not in known:
            kinds.setdefault("unknown object", []).append(est)
        elif est.scene_id not in scenes:
            kinds.setdefault("scene without targets", []).append(est)
        elif (est.scene_id, est.im_id) not in target_images:
            kinds.setdefault("image without targets", []).append(est)
    return [f"{len(ests)} estimate(s) for a {kind} are ignored (first: scene {ests[0].scene_id} image "
            f"{ests[0].im_id} object {ests[0].obj_id})" for kind, ests in kinds.items()]


def warn_inputs(results_csv: Path, messages: Iterable[str]) -> None:
    """Warn ``results_csv: message`` for each message (computed now, or kept in a cached table's meta),
    attributed to the caller of the engine's function that calls this."""
    for message in messages:
        warnings.warn(f"{results_csv}: {message}", stacklevel=3)


def warn_untargeted(estimates: Sequence[PoseEstimate], images: Iterable[tuple[int, int]], obj_ids: Sequence[int],
                    results_csv: Path) -> list[str]:
    """Warn about estimates that cannot score (:func:`untargeted_messages`); returns the messages."""
    messages = untargeted_messages(estimates, images, obj_ids)
    warn_inputs(results_csv, messages)
    return messages
