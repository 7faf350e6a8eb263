"""Batched pose errors over many estimates (B,), numpy by default, torch on a device when asked.

``device=None`` runs the pruned numpy errors of :mod:`hipose_bop.metrics.pose_error` per estimate
(fastest on a CPU core). ``device="cuda"`` (or "cpu") runs a brute-force float64 torch version of the
same formulas — MSSD over the convex-hull vertices (exact, see pose_error), MSPD over all vertices,
ADI by chunked exact nearest neighbours — which is what pays off on a GPU.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hipose_bop.metrics import pose_error as pe
from hipose_bop.metrics.symmetry import symmetries_to_arrays

__all__ = ["add_batch", "adi_batch", "mssd_batch", "mspd_batch", "re_batch", "te_batch", "metric_backend_device"]


def metric_backend_device(device: str | None) -> str | None:
    """The backend of the batched errors: None = numpy; a torch device name ("cuda", "cpu", ...) = torch.
    "auto" picks "cuda" when torch sees a GPU, else None (numpy); anything else is returned as it is.
    (Not to be confused with ``train.loop.training_device``, the torch device of a training rank.)"""
    if device != "auto":
        return device
    try:
        import torch  # lazy: torch (~5 s) only for the GPU path; evaluation workers on numpy never load it

        return "cuda" if torch.cuda.is_available() else None
    except ImportError:  # torch is a dependency, but keep numpy usable without it
        return None


def _poses(name: str, R: ArrayLike, t: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if R.ndim != 3 or R.shape[1:] != (3, 3):
        raise ValueError(f"{name}: R must be (B, 3, 3); got {R.shape}")
    t = t.reshape(len(t), -1) if t.ndim >= 2 else t
    if t.shape != (len(R), 3):
        raise ValueError(f"{name}: t must be (B, 3) mm with B = {len(R)}; got {t.shape}")
    return R, t


def _all(R_e: ArrayLike, t_e: ArrayLike, R_g: ArrayLike, t_g: ArrayLike) -> tuple[NDArray, ...]:
    R_e, t_e = _poses("estimate", R_e, t_e)
    R_g, t_g = _poses("ground truth", R_g, t_g)
    if len(R_e) != len(R_g):
        raise ValueError(f"estimate and GT batches differ in size ({len(R_e)} vs {len(R_g)})")
    return R_e, t_e, R_g, t_g


def re_batch(R_e: ArrayLike, R_g: ArrayLike) -> NDArray[np.float64]:
    """Rotational errors (B,) [deg], with inv(R_g) as bop_toolkit ``re``."""
    R_e = np.asarray(R_e, dtype=np.float64)
    R_g = np.asarray(R_g, dtype=np.float64)
    if R_e.shape != R_g.shape or R_e.shape[-2:] != (3, 3):
        raise ValueError(f"re_batch: R_e and R_g must both be (B, 3, 3); got {R_e.shape}, {R_g.shape}")
    trace = np.trace(R_e @ np.linalg.inv(R_g), axis1=-2, axis2=-1)
    return np.rad2deg(np.arccos(np.clip(0.5 * (trace - 1.0), -1.0, 1.0)))


def te_batch(t_e: ArrayLike, t_g: ArrayLike) -> NDArray[np.float64]:
    """Translational errors (B,) [mm]."""
    t_e = np.asarray(t_e, dtype=np.float64)
    t_g = np.asarray(t_g, dtype=np.float64)
    if t_e.shape != t_g.shape or t_e.shape[-1] != 3:
        raise ValueError(f"te_batch: t_e and t_g must both be (B, 3); got {t_e.shape}, {t_g.shape}")
    return np.linalg.norm(t_g - t_e, axis=-1)


def _torch(device: str) -> Any:
    import torch  # lazy, as in metric_backend_device

    return torch, torch.device(device)


def add_batch(R_e: ArrayLike, t_e: ArrayLike, R_g: ArrayLike, t_g: ArrayLike, pts: ArrayLike | pe.PointModel,
              device: str | None = None) -> NDArray[np.float64]:
    """ADD (B,) [mm] for B estimates against B GT poses."""
    R_e, t_e, R_g, t_g = _all(R_e, t_e, R_g, t_g)
    P = pe._raw_points(pts)
    device = metric_backend_device(device)
    if device is None:
        return np.array([pe.add(R_e[i], t_e[i], R_g[i], t_g[i], P) for i in range(len(R_e))])
    torch, dev = _torch(device)
    Pt = torch.as_tensor(P, device=dev)
    Ret, tet, Rgt, tgt = (torch.as_tensor(a, device=dev) for a in (R_e, t_e, R_g, t_g))
    diff = Pt[None] @ (Ret - Rgt).transpose(1, 2) + (tet - tgt)[:, None, :]
    return diff.norm(dim=2).mean(dim=1).cpu().numpy()


_ADI_GRID_MIN_BATCH = 64  # raw-array batches at least this large build the grid (see adi_batch)


def adi_batch(R_e: ArrayLike, t_e: ArrayLike, R_g: ArrayLike, t_g: ArrayLike, pts: ArrayLike | pe.PointModel,
              device: str | None = None, chunk: int = 4096) -> NDArray[np.float64]:
    """ADD-S / ADI (B,) [mm]; on a torch device by exact chunked brute-force nearest neighbours.

    numpy path: a PointModel answers every estimate from its exact nearest-point grid (built once per
    model, ~1-2 s for 30k points, then ~2 ms per estimate). A raw (N, 3) array gets a throwaway
    PointModel only for batches of at least 64 estimates (where the build pays off); smaller batches
    use bop_toolkit's tree per estimate. Same values either way."""
    R_e, t_e, R_g, t_g = _all(R_e, t_e, R_g, t_g)
    device = metric_backend_device(device)
    if device is None:
        if isinstance(pts, pe.PointModel) or len(R_e) >= _ADI_GRID_MIN_BATCH:
            model = pe.as_point_model(pts)
            return np.array([pe.adi(R_e[i], t_e[i], R_g[i], t_g[i], model) for i in range(len(R_e))])
        P = pe._raw_points(pts)
        return np.array([pe.adi(R_e[i], t_e[i], R_g[i], t_g[i], P) for i in range(len(R_e))])
    torch, dev = _torch(device)
    Pt = torch.as_tensor(pe._raw_points(pts), device=dev)
    out = np.empty(len(R_e))
    for i in range(len(R_e)):  # one estimate at a time: (N, N) distances are already large
        est = Pt @ torch.as_tensor(R_e[i], device=dev).T + torch.as_tensor(t_e[i], device=dev)
        gt = Pt @ torch.as_tensor(R_g[i], device=dev).T + torch.as_tensor(t_g[i], device=dev)
        mins = [torch.cdist(gt[s : s + chunk], est).min(dim=1).values for s in range(0, len(gt), chunk)]
        out[i] = float(torch.cat(mins).mean())
    return out


def _sym_poses(R_g: NDArray, t_g: NDArray, syms: Any) -> tuple[NDArray, NDArray]:
    R_s, t_s = symmetries_to_arrays(syms)
    R_gs = R_g[:, None] @ R_s[None]  # (B, S, 3, 3)
    t_gs = np.einsum("bij,sj->bsi", R_g, t_s) + t_g[:, None, :]
    return R_gs, t_gs


def mssd_batch(R_e: ArrayLike, t_e: ArrayLike, R_g: ArrayLike, t_g: ArrayLike, pts: ArrayLike | pe.PointModel,
               syms: Any, device: str | None = None, sym_chunk: int = 128) -> NDArray[np.float64]:
    """MSSD (B,) [mm]; torch path evaluates every symmetry on the convex-hull vertices (exact)."""
    R_e, t_e, R_g, t_g = _all(R_e, t_e, R_g, t_g)
    model = pe.as_point_model(pts)
    device = metric_backend_device(device)
    if device is None:
        return np.array([pe.mssd(R_e[i], t_e[i], R_g[i], t_g[i], model, syms) for i in range(len(R_e))])
    torch, dev = _torch(device)
    H = torch.as_tensor(model.hull_pts, device=dev)
    R_gs, t_gs = _sym_poses(R_g, t_g, syms)
    est = H[None] @ torch.as_tensor(R_e, device=dev).transpose(1, 2) + torch.as_tensor(t_e, device=dev)[:, None]
    best = torch.full((len(R_e),), float("inf"), dtype=torch.float64, device=dev)
    for s in range(0, R_gs.shape[1], sym_chunk):
        Rc = torch.as_tensor(R_gs[:, s : s + sym_chunk], device=dev)
        tc = torch.as_tensor(t_gs[:, s : s + sym_chunk], device=dev)
        moved = H[None, None] @ Rc.transpose(2, 3) + tc[:, :, None, :]  # (B, s, H, 3)
        dist = (est[:, None] - moved).norm(dim=3).amax(dim=2)
        best = torch.minimum(best, dist.amin(dim=1))
    return best.cpu().numpy()


def mspd_batch(R_e: ArrayLike, t_e: ArrayLike, R_g: ArrayLike, t_g: ArrayLike, K: ArrayLike,
               pts: ArrayLike | pe.PointModel, syms: Any, device: str | None = None,
               sym_chunk: int = 32) -> NDArray[np.float64]:
    """MSPD (B,) [px]; torch path evaluates every symmetry on every vertex."""
    R_e, t_e, R_g, t_g = _all(R_e, t_e, R_g, t_g)
    K = pe._mat3("K", K)
    device = metric_backend_device(device)
    if device is None:
        model = pe.as_point_model(pts)
        return np.array([pe.mspd(R_e[i], t_e[i], R_g[i], t_g[i], K, model, syms) for i in range(len(R_e))])
    torch, dev = _torch(device)
    P = torch.as_tensor(pe._raw_points(pts), device=dev)
    Kt = torch.as_tensor(K, device=dev)
    R_gs, t_gs = _sym_poses(R_g, t_g, syms)

    def project(R: Any, t: Any) -> Any:  # R (..., 3, 3), t (..., 3) -> (..., N, 2)
        uvw = P @ (Kt @ R).transpose(-1, -2) + (t @ Kt.T)[..., None, :]
        return uvw[..., :2] / uvw[..., 2:3]

    est = project(torch.as_tensor(R_e, device=dev), torch.as_tensor(t_e, device=dev))  # (B, N, 2)
    best = torch.full((len(R_e),), float("inf"), dtype=torch.float64, device=dev)
    for s in range(0, R_gs.shape[1], sym_chunk):
        moved = project(torch.as_tensor(R_gs[:, s : s + sym_chunk], device=dev),
                        torch.as_tensor(t_gs[:, s : s + sym_chunk], device=dev))  # (B, s, N, 2)
        dist = (est[:, None] - moved).norm(dim=3).amax(dim=2)
        best = torch.minimum(best, dist.amin(dim=1))
    return best.cpu().numpy()
