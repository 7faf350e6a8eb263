"""Per-pixel code images and per-point bit targets for training (docs/method.md §3).

A code image is rendered like the original: the encoded (upsampled) mesh alone, flat per-face
codes, z-buffered (self-occlusion only, no occlusion by other objects). Here the project renderer
returns face indices and the code is ``face_codes[face_id]``, which is exact (no colour
quantisation or blending).

Cached PNG labels keep the original's colour layout, R = code & 0xFF, G = (code >> 8) & 0xFF,
B = (code >> 16) & 0xFF, so the original decoder (``cv2.imread`` -> ``B << 16 | G << 8 | R``)
still reads them. They add an alpha channel, 255 on the object and 0 on background: the
original cannot tell background from code 0, this format can (``cv2.imread`` drops alpha).
"""

from __future__ import annotations

import weakref
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray
from tqdm.auto import tqdm

from hipose_bop.data.bop import BopDataset
from hipose_bop.data.io import BopFormatError, load_image, save_png_atomic
from hipose_bop.encoding.surface import SurfaceEncoding, load_dataset_encoding

__all__ = [
    "CODE_OBJECT_OFFSET",
    "encoding_to_renderer",
    "render_code_image",
    "codes_to_bits",
    "code_bits",
    "code_image_to_rgba",
    "rgba_to_code_image",
    "save_code_label_png",
    "load_code_label_png",
    "code_label_path",
    "cache_code_labels",
]

# Renderer id of an encoded mesh = offset + obj_id, so it never replaces the plain BOP model that
# the same renderer may hold under obj_id (their face indices differ).
CODE_OBJECT_OFFSET = 1_000_000

# Which mesh arrays each renderer holds under each id (keyed by the renderer object itself). The
# arrays themselves are kept, so an identity check cannot be fooled by a recycled id().
_UPLOADED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def encoding_to_renderer(renderer, encoding: SurfaceEncoding) -> int:
    """Upload the encoded mesh to ``renderer`` once (re-uploads if another encoding held the id);
    returns the renderer object id used for it."""
    key = CODE_OBJECT_OFFSET + int(encoding.obj_id)
    held = _UPLOADED.setdefault(renderer, {})
    previous = held.get(key)
    same = previous is not None and previous[0] is encoding.vertices_mm and previous[1] is encoding.faces
    if not same or not renderer.has_object(key):
        renderer.add_object(key, encoding.vertices_mm, encoding.faces, shading="unlit")
        held[key] = (encoding.vertices_mm, encoding.faces)
    return key


def render_code_image(
    renderer,
    encoding: SurfaceEncoding,
    R: ArrayLike,
    t_mm: ArrayLike,
    K: ArrayLike,
    im_size: tuple[int, int] | None = None,
) -> NDArray[np.int64]:
    """Code image (H, W) int64 of the object alone at pose (R (3, 3), t_mm (3,)) with K (3, 3);
    -1 = background. ``im_size`` (W, H) defaults to the renderer's size."""
    key = encoding_to_renderer(renderer, encoding)
    face_ids = renderer.render_face_ids(key, R, t_mm, K, im_size=im_size)
    n_faces = encoding.face_codes.shape[0]
    if face_ids.max(initial=-1) >= n_faces:
        raise ValueError(f"render_code_image: face id {face_ids.max()} >= {n_faces} faces of the encoding")
    # Append a -1 entry so background (-1) indexes it directly: no mask pass needed.
    lookup = np.append(encoding.face_codes.astype(np.int64), -1)
    return lookup[face_ids]


def codes_to_bits(codes: ArrayLike, n_bits: int = 16) -> NDArray[np.uint8]:
    """Bits (..., n_bits) uint8 of integer codes (...,), bit 0 = MSB; negative codes
    (background) give all zeros, as the original's background code 0 does."""
    codes = np.asarray(codes)
    if not np.issubdtype(codes.dtype, np.integer):
        raise ValueError(f"codes_to_bits: codes must be integers; got dtype {codes.dtype}")
    codes = codes.astype(np.int64)
    if codes.size and codes.max() >= (1 << n_bits):
        raise ValueError(f"codes_to_bits: code {codes.max()} does not fit in {n_bits} bits")
    shifts = np.arange(n_bits - 1, -1, -1, dtype=np.int64)
    bits = (np.maximum(codes, 0)[..., None] >> shifts) & 1
    return bits.astype(np.uint8)


def code_bits(code_image: ArrayLike, rows: ArrayLike, cols: ArrayLike, n_bits: int = 16) -> NDArray[np.uint8]:
    """Per-point targets (N, n_bits) uint8 at pixels (rows (N,), cols (N,)) of a code image
    (H, W); bit 0 = MSB, background = all zeros (the original's rule)."""
    image = np.asarray(code_image)
    if image.ndim != 2:
        raise ValueError(f"code_bits: code_image must be (H, W); got {image.shape}")
    rows = np.asarray(rows, dtype=np.int64)
    cols = np.asarray(cols, dtype=np.int64)
    if rows.shape != cols.shape or rows.ndim != 1:
        raise ValueError(f"code_bits: rows and cols must be (N,) of the same length; got {rows.shape}, {cols.shape}")
    h, w = image.shape
    if rows.size and (rows.min() < 0 or rows.max() >= h or cols.min() < 0 or cols.max() >= w):
        raise ValueError(f"code_bits: pixel indices outside the {h}x{w} image")
    return codes_to_bits(image[rows, cols], n_bits)


def code_image_to_rgba(code_image: ArrayLike) -> NDArray[np.uint8]:
    """(H, W) int codes (-1 = background) -> (H, W, 4) uint8: RGB as the original, A = object."""
    codes = np.asarray(code_image)
    if codes.ndim != 2 or not np.issubdtype(codes.dtype, np.integer):
        raise ValueError(f"code_image_to_rgba: expected an (H, W) integer code image; got {codes.shape} {codes.dtype}")
    codes = codes.astype(np.int64)
    if codes.size and codes.max() >= (1 << 24):
        raise ValueError("code_image_to_rgba: codes must fit in 24 bits")
    valid = codes >= 0
    c = np.where(valid, codes, 0)
    return np.stack([c & 0xFF, (c >> 8) & 0xFF, (c >> 16) & 0xFF, valid * 255], axis=-1).astype(np.uint8)


def rgba_to_code_image(image: ArrayLike) -> NDArray[np.int64]:
    """(H, W, 3|4) uint8 label (RGB order) -> (H, W) int64 codes. With alpha, alpha 0 = -1
    (background); an original 3-channel label maps background to code 0 (indistinguishable)."""
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] not in (3, 4) or image.dtype != np.uint8:
        raise ValueError(f"rgba_to_code_image: expected (H, W, 3|4) uint8; got {image.shape} {image.dtype}")
    rgb = image[..., :3].astype(np.int64)
    codes = rgb[..., 2] << 16 | rgb[..., 1] << 8 | rgb[..., 0]
    if image.shape[2] == 4:
        codes = np.where(image[..., 3] > 0, codes, -1)
    return codes


def save_code_label_png(path: str | Path, code_image: ArrayLike) -> Path:
    """Write a code image as an RGBA PNG (atomic)."""
    save_png_atomic(path, code_image_to_rgba(code_image))
    return Path(path)


def load_code_label_png(path: str | Path) -> NDArray[np.int64]:
    """Read a label PNG written by :func:`save_code_label_png` (or an original RGB one)."""
    image = load_image(path)
    try:
        return rgba_to_code_image(image)
    except ValueError as error:
        raise BopFormatError(f"{path}: not a code label image ({error})") from error


def code_label_path(dataset: BopDataset, split: str, scene_id: int, im_id: int, gt_idx: int) -> Path:
    """``<dataset>/<split>_GT/<scene:06d>/<im:06d>_<gt:06d>.png`` (the original's layout)."""
    return dataset.path / f"{split}_GT" / f"{scene_id:06d}" / f"{im_id:06d}_{gt_idx:06d}.png"


def cache_code_labels(
    dataset: BopDataset,
    split: str,
    encodings: dict[int, SurfaceEncoding] | None = None,
    scene_ids: list[int] | None = None,
    force: bool = False,
    progress: bool = True,
    renderer=None,
    obj_ids: list[int] | None = None,
) -> int:
    """Render and write the code label of every GT instance of a split; returns files written.

    ``encodings`` maps obj_id -> encoding (default: loaded from ``models_codes/`` on first use,
    checked against the models). Existing files are kept unless ``force``. ``obj_ids`` restricts
    the instances labelled; otherwise an instance whose object has no encoding file raises (every
    trained object needs labels).
    """
    from hipose_bop.render import Renderer  # rendering stack loads only when labels are made

    encodings = {} if encodings is None else dict(encodings)
    scenes = dataset.scene_ids(split) if scene_ids is None else [int(s) for s in scene_ids]
    jobs = [(s, i) for s in scenes for i in dataset.image_ids(split, s)]
    own_renderer = renderer is None
    written = 0
    try:
        for scene_id, im_id in tqdm(jobs, desc=f"code labels {dataset.name}/{split}", disable=not progress):
            camera = dataset.camera(split, scene_id, im_id)
            for gt_idx, inst in enumerate(dataset.gt(split, scene_id, im_id)):
                if obj_ids is not None and inst.obj_id not in obj_ids:
                    continue
                path = code_label_path(dataset, split, scene_id, im_id, gt_idx)
                if path.exists() and not force:
                    continue
                if inst.obj_id not in encodings:
                    encodings[inst.obj_id] = load_dataset_encoding(dataset, inst.obj_id)
                if renderer is None:
                    renderer = Renderer(camera.width, camera.height)
                codes = render_code_image(
                    renderer, encodings[inst.obj_id], inst.R, inst.t_mm, camera.K, im_size=(camera.width, camera.height)
                )
                save_code_label_png(path, codes)
                written += 1
    finally:
        if own_renderer and renderer is not None:
            renderer.close()
    return written
