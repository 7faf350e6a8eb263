"""Original HiPose checkpoints <-> our :class:`~hipose_bop.model.network.HiPoseNet`.

Decision: our module names equal the original's (`docs/method.md` §6.6 key lists), so the key mapping is
the identity; the converter's work is unwrapping and validation:

* the file is untrusted: always read by :func:`hipose_bop.model.torch_file.load_torch_file`
  (``weights_only=True``, one line naming the file on failure);
* the original train.py saves ``{model_state_dict, optimizer_state_dict, iteration_step,
  best_score}`` (docs/method.md §11); we also accept ``state_dict`` / ``model`` / ``net`` wrappers and a bare
  state dict;
* ``module.`` (DataParallel / DDP) and ``_orig_mod.`` (torch.compile) prefixes are stripped;
* every key is checked against the model, shape by shape, and the tied `final` conv
  (``cnn_up_stages.2.0.0.*`` = ``cnn_up_stages.3.1.0.*``, docs/method.md §17.5) must hold equal tensors.

The reverse, :func:`ours_to_original` / :func:`save_original_checkpoint`, writes the original
layout, so a round trip is exact.
"""

from __future__ import annotations

import io
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from hipose_bop.data.io import atomic_write
from hipose_bop.model.network import build_network
from hipose_bop.model.torch_file import CheckpointError, describe_load_failure, load_torch_file

# Deprecated alias (one release): the one loader is hipose_bop.model.torch_file.load_torch_file.
load_checkpoint_file = load_torch_file

__all__ = [
    "CheckpointError",
    "ConversionReport",
    "WRAPPER_KEYS",
    "STRIPPED_PREFIXES",
    "read_key_list",
    "describe_load_failure",
    "load_checkpoint_file",
    "extract_state_dict",
    "original_to_ours",
    "ours_to_original",
    "tied_key_groups",
    "compare_state_dict",
    "load_original_checkpoint",
    "save_original_checkpoint",
    "detect_preset",
]

# Keys under which a training checkpoint may hold the network's state dict, in the order tried.
WRAPPER_KEYS: tuple[str, ...] = ("model_state_dict", "state_dict", "model", "net")
# Prefixes added by DataParallel/DistributedDataParallel and torch.compile.
STRIPPED_PREFIXES: tuple[str, ...] = ("module.", "_orig_mod.")


@dataclass
class ConversionReport:
    """Key-by-key comparison of a checkpoint with a network state dict."""

    source: str
    n_checkpoint_keys: int = 0
    n_model_keys: int = 0
    wrapper_key: str | None = None
    stripped_prefixes: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    unexpected: list[str] = field(default_factory=list)
    mismatched: list[tuple[str, tuple[int, ...], tuple[int, ...]]] = field(default_factory=list)
    tied_conflicts: list[tuple[str, ...]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when every key is present with the right shape and tied tensors agree."""
        return not (self.missing or self.unexpected or self.mismatched or self.tied_conflicts)

    def summary(self, max_items: int = 20) -> str:
        """Human-readable report (first ``max_items`` entries of each problem list)."""
        lines = [
            f"checkpoint {self.source}: {self.n_checkpoint_keys} keys"
            + (f" (under {self.wrapper_key!r})" if self.wrapper_key else "")
            + (f", stripped prefixes {self.stripped_prefixes}" if self.stripped_prefixes else "")
            + f"; model expects {self.n_model_keys} keys: " + ("OK" if self.ok else "MISMATCH")
        ]

        def block(title: str, items: list[Any]) -> None:
            if items:
                lines.append(f"  {title} ({len(items)}):")
                lines.extend(f"    {item}" for item in items[:max_items])
                if len(items) > max_items:
                    lines.append(f"    ... {len(items) - max_items} more")

        block("missing in checkpoint", self.missing)
        block("unexpected in checkpoint", self.unexpected)
        block("shape mismatch (key, expected, got)", self.mismatched)
        block("tied keys with different tensors", self.tied_conflicts)
        return "\n".join(lines)


def read_key_list(path: str | os.PathLike[str]) -> dict[str, tuple[int, ...]]:
    """Parse a spec key list (``key<TAB>(d0, d1, ...)`` per line, `docs/method.md` §6.6) into key -> shape."""
    path = Path(path)
    out: dict[str, tuple[int, ...]] = {}
    for line_no, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            key, shape_text = line.split("\t")
            inner = shape_text.strip().strip("()").strip()
            shape = tuple(int(d) for d in inner.split(",") if d.strip()) if inner else ()
        except ValueError as error:
            raise CheckpointError(f"{path}:{line_no}: expected 'key<TAB>(d0, d1, ...)'; got {line!r}") from error
        out[key] = shape
    return out


def _strip_prefixes(state: dict[str, Any]) -> tuple[dict[str, Any], list[str]]:
    stripped: list[str] = []
    changed = True
    while changed and state:
        changed = False
        for prefix in STRIPPED_PREFIXES:
            if all(key.startswith(prefix) for key in state):
                state = {key[len(prefix) :]: value for key, value in state.items()}
                stripped.append(prefix)
                changed = True
    return state, stripped


def extract_state_dict(obj: Any, source: str = "<checkpoint>") -> tuple[dict[str, Tensor], str | None, list[str]]:
    """The network state dict inside a loaded checkpoint.

    Returns (state dict with prefixes stripped, wrapper key or None, stripped prefixes).
    """
    if not isinstance(obj, Mapping):
        raise CheckpointError(f"checkpoint {source}: expected a dict, got {type(obj).__name__}")
    wrapper = None
    for key in WRAPPER_KEYS:
        if isinstance(obj.get(key), Mapping):
            wrapper, obj = key, obj[key]
            break
    state = dict(obj)
    if not state:
        raise CheckpointError(f"checkpoint {source}: empty state dict")
    bad = [key for key, value in state.items() if not isinstance(key, str) or not torch.is_tensor(value)]
    if bad:
        raise CheckpointError(
            f"checkpoint {source}: entries {bad[:5]} are not tensors; expected a state dict or a dict with one "
            f"of {list(WRAPPER_KEYS)} holding one"
        )
    state, stripped = _strip_prefixes(state)
    return state, wrapper, stripped


# Renames original -> ours. Empty by design: our module names are the original's.
_RENAMES: tuple[tuple[str, str], ...] = ()


def original_to_ours(state: Mapping[str, Tensor]) -> dict[str, Tensor]:
    """Original key names -> ours (identity apart from :data:`_RENAMES`; prefixes are stripped earlier)."""
    out: dict[str, Tensor] = {}
    for key, value in state.items():
        for old, new in _RENAMES:
            if key.startswith(old):
                key = new + key[len(old) :]
        out[key] = value
    return out


def ours_to_original(state: Mapping[str, Tensor]) -> dict[str, Tensor]:
    """Our key names -> the original's (inverse of :func:`original_to_ours`), tensors detached to the CPU."""
    out: dict[str, Tensor] = {}
    for key, value in state.items():
        for old, new in _RENAMES:
            if key.startswith(new):
                key = old + key[len(new) :]
        out[key] = value.detach().cpu()
    return out


def tied_key_groups(model: nn.Module) -> list[tuple[str, ...]]:
    """State-dict keys that name the same tensor (shared modules), e.g. the original's `final` conv."""
    # Shared modules hand out the same Parameter object under each key (also on the meta device,
    # where data pointers are all 0 and cannot be used).
    by_id: dict[int, list[str]] = {}
    for key, value in model.state_dict(keep_vars=True).items():
        by_id.setdefault(id(value), []).append(key)
    return [tuple(keys) for keys in by_id.values() if len(keys) > 1]


def compare_state_dict(
    expected: Mapping[str, Tensor | tuple[int, ...]],
    given: Mapping[str, Tensor],
    *,
    tied_groups: Sequence[tuple[str, ...]] = (),
    source: str = "<checkpoint>",
) -> ConversionReport:
    """Compare keys and shapes of ``given`` against ``expected`` (tensors or shapes)."""
    report = ConversionReport(source=source, n_checkpoint_keys=len(given), n_model_keys=len(expected))
    for key, ref in expected.items():
        if key not in given:
            report.missing.append(key)
            continue
        want = tuple(ref.shape) if torch.is_tensor(ref) else tuple(ref)
        got = tuple(given[key].shape)
        if want != got:
            report.mismatched.append((key, want, got))
    report.unexpected = [key for key in given if key not in expected]
    for group in tied_groups:
        present = [given[key] for key in group if key in given]
        if any(t.is_meta for t in present):
            continue
        if len(present) > 1 and any(
            t.shape != present[0].shape or not torch.equal(t, present[0]) for t in present[1:]
        ):
            report.tied_conflicts.append(tuple(group))
    return report


def load_original_checkpoint(
    model: nn.Module,
    checkpoint: str | os.PathLike[str] | Mapping[str, Any],
    *,
    strict: bool = True,
) -> ConversionReport:
    """Load an original HiPose checkpoint (file or already-loaded dict) into ``model``, validated.

    With ``strict`` (default) any missing/unexpected/mis-shaped key or tied-weight conflict raises a
    :class:`CheckpointError` carrying the full report and nothing is loaded; otherwise the keys that
    match are loaded and the report lists the rest.
    """
    if isinstance(checkpoint, Mapping):
        source, obj = "<dict>", checkpoint
    else:
        source, obj = str(checkpoint), load_torch_file(checkpoint)
    state, wrapper, stripped = extract_state_dict(obj, source)
    state = original_to_ours(state)
    reference = model.state_dict()
    report = compare_state_dict(reference, state, tied_groups=tied_key_groups(model), source=source)
    report.wrapper_key, report.stripped_prefixes = wrapper, stripped
    if strict and not report.ok:
        raise CheckpointError(report.summary())
    bad = set(report.missing) | {key for key, _, _ in report.mismatched}
    loadable = {key: value for key, value in state.items() if key in reference and key not in bad}
    model.load_state_dict(loadable, strict=strict)
    return report


def detect_preset(
    checkpoint: str | os.PathLike[str] | Mapping[str, Any],
    candidates: tuple[str, ...] = ("convnext_base", "convnext_large", "convnext_small", "convnext_tiny", "demo"),
    **overrides: Any,
) -> str:
    """Name of the preset whose network matches the checkpoint key by key and shape by shape.

    Useful for the released checkpoints, believed to be `convnext_base` (`docs/method.md` §6.1,
    [unverified]). Candidates are built on the meta device (no memory, no init cost); ``overrides``
    are applied to each (e.g. ``n_code_bits``). Raises a :class:`CheckpointError` listing the closest
    candidate's report when none matches.
    """
    if isinstance(checkpoint, Mapping):
        source, obj = "<dict>", checkpoint
    else:
        source, obj = str(checkpoint), load_torch_file(checkpoint)
    state, _, _ = extract_state_dict(obj, source)
    state = original_to_ours(state)
    reports: list[tuple[int, str, ConversionReport]] = []
    for name in candidates:
        with torch.device("meta"):
            net = build_network(name, **overrides)
        report = compare_state_dict(net.state_dict(), state, source=source)
        if report.ok:
            return name
        reports.append((len(report.missing) + len(report.unexpected) + len(report.mismatched), name, report))
    _, best_name, best = min(reports, key=lambda item: item[0])
    raise CheckpointError(f"checkpoint {source} matches no preset of {list(candidates)}; closest is "
                          f"{best_name!r}:\n{best.summary()}")


def save_original_checkpoint(
    model: nn.Module,
    path: str | os.PathLike[str],
    *,
    iteration_step: int | None = None,
    best_score: float | None = None,
    optimizer_state: Mapping[str, Any] | None = None,
) -> None:
    """Write ``model`` in the original train.py layout ``{'model_state_dict': ..., ...}``, atomically."""
    payload: dict[str, Any] = {"model_state_dict": ours_to_original(model.state_dict())}
    if optimizer_state is not None:
        payload["optimizer_state_dict"] = optimizer_state
    if iteration_step is not None:
        payload["iteration_step"] = int(iteration_step)
    if best_score is not None:
        payload["best_score"] = float(best_score)
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    with atomic_write(path, "wb") as handle:
        handle.write(buffer.getvalue())
