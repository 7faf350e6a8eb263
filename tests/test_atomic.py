"""hipose_bop.atomic: every writer kind succeeds, leaves no temp file, keeps the old file on failure."""

from __future__ import annotations

import gzip
import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from hipose_bop.atomic import (
    atomic_folder,
    atomic_path,
    atomic_write,
    default_file_mode,
    dumps_strict,
    remove_stale_temps,
    save_torch_atomic,
    swap_in_folder,
    write_bytes_atomic,
    write_gzip_atomic,
    write_json_atomic,
    write_png_atomic,
    write_text_atomic,
)


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


class _Boom(RuntimeError):
    pass


def test_every_kind_round_trips_with_the_user_mode(tmp_path: Path) -> None:
    import imageio.v2 as imageio

    write_text_atomic(tmp_path / "a.txt", "x\r\ny\n")
    write_bytes_atomic(tmp_path / "b.bin", b"\x00\x01")
    write_gzip_atomic(tmp_path / "c.json.gz", b'{"k": 1}')
    write_json_atomic(tmp_path / "d.json", {"b": 1, "a": [1.5]}, sort_keys=True)
    image = np.arange(12, dtype=np.uint16).reshape(3, 4) * 5000
    write_png_atomic(tmp_path / "sub" / "e.png", image)  # parents are created
    with atomic_write(tmp_path / "f.txt", "w", encoding="utf-8") as handle:
        handle.write("handle")
    assert (tmp_path / "a.txt").read_bytes() == b"x\r\ny\n"  # newline="" translates nothing
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"
    assert gzip.decompress((tmp_path / "c.json.gz").read_bytes()) == b'{"k": 1}'
    assert (tmp_path / "d.json").read_text() == '{"a": [1.5], "b": 1}'
    np.testing.assert_array_equal(imageio.imread(tmp_path / "sub" / "e.png"), image)
    assert (tmp_path / "f.txt").read_text() == "handle"
    for path in tmp_path.rglob("*"):
        if path.is_file():
            assert path.stat().st_mode & 0o777 == default_file_mode(), path
    assert _leftovers(tmp_path) == [] and _leftovers(tmp_path / "sub") == []


def test_strict_json_refuses_nan_on_request_and_writes_nothing(tmp_path: Path) -> None:
    path = tmp_path / "s.json"
    path.write_text("old")
    with pytest.raises(ValueError, match=r"s\.json:/x: non-finite number nan"):
        write_json_atomic(path, {"x": float("nan")}, nonfinite="error")
    with pytest.raises(ValueError, match="always writes strict JSON"):
        write_json_atomic(path, {}, allow_nan=True)
    with pytest.raises(ValueError, match="nonfinite must be"):
        write_json_atomic(path, {}, nonfinite="raise")  # type: ignore[arg-type]
    assert path.read_text() == "old" and _leftovers(tmp_path) == []


def test_strict_json_writes_non_finite_as_null_by_default(tmp_path: Path) -> None:
    """The package's one JSON rule (dumps_strict): NaN and +-inf become null unless nonfinite="error"."""
    path = write_json_atomic(tmp_path / "n.json", {"a": [1.0, float("nan")], "b": float("-inf")}, sort_keys=True)
    assert path.read_text() == '{"a": [1.0, null], "b": null}'
    assert dumps_strict({"t": np.float32(np.inf), "v": np.arange(2), "ok": np.bool_(True)}) == \
        '{"t": null, "v": [0, 1], "ok": true}'


def test_dumps_strict_is_the_one_rule_of_the_data_layer() -> None:
    from hipose_bop.data import io

    assert io.dumps_strict is dumps_strict


@pytest.mark.parametrize("kind", ["handle", "path", "png", "torch"])
def test_failure_keeps_the_old_file_and_leaves_no_temp(tmp_path: Path, kind: str) -> None:
    path = tmp_path / "out.dat"
    path.write_bytes(b"old")
    with pytest.raises((_Boom, ValueError, TypeError, AttributeError, RuntimeError)):
        if kind == "handle":
            with atomic_write(path, "wb") as handle:
                handle.write(b"half")
                raise _Boom
        elif kind == "path":
            with atomic_path(path) as tmp:
                tmp.write_bytes(b"half")
                raise _Boom
        elif kind == "png":
            write_png_atomic(path, np.zeros((2, 2, 7), dtype=np.float64))  # no PNG has 7 channels
        else:
            save_torch_atomic(path, {"f": lambda: 1})  # a lambda cannot be pickled
    assert path.read_bytes() == b"old"
    assert _leftovers(tmp_path) == []


def test_temp_names_are_unique_beside_the_target(tmp_path: Path) -> None:
    path = tmp_path / "same.txt"
    seen: list[list[str]] = []
    barrier = threading.Barrier(4)

    def write(k: int) -> None:
        with atomic_write(path) as handle:
            barrier.wait(timeout=10)  # all four temp files exist at once
            seen.append(_leftovers(tmp_path))
            barrier.wait(timeout=10)
            handle.write(str(k))

    threads = [threading.Thread(target=write, args=(k,)) for k in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    names = seen[0]
    assert len(names) == 4 and all(n.startswith(".same.txt.") and n.endswith(".tmp") for n in names), names
    assert path.read_text() in {"0", "1", "2", "3"} and _leftovers(tmp_path) == []


def test_torch_payload_round_trip(tmp_path: Path) -> None:
    torch = pytest.importorskip("torch")
    payload = {"w": torch.arange(6, dtype=torch.float32).reshape(2, 3), "step": 7, "meta": {"a": [1, 2]}}
    path = save_torch_atomic(tmp_path / "ckpt" / "model.pt", payload)
    back = torch.load(path, weights_only=True)
    torch.testing.assert_close(back["w"], payload["w"], rtol=0, atol=0)
    assert back["step"] == 7 and back["meta"] == {"a": [1, 2]}
    assert path.stat().st_mode & 0o777 == default_file_mode()
    assert _leftovers(path.parent) == []


def test_atomic_module_imports_only_the_stdlib() -> None:
    code = ("import sys, hipose_bop.atomic as a; a.default_file_mode(); "
            "print(sorted(m for m in ('numpy', 'torch', 'imageio') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


# --------------------------------------------------------------------------------------- folders


def _folder(path: Path, files: dict[str, str]) -> Path:
    path.mkdir(parents=True)
    for name, text in files.items():
        (path / name).write_text(text)
    return path


def _contents(path: Path) -> dict[str, str]:
    return {p.name: p.read_text() for p in sorted(path.iterdir())}


def test_folder_swap_replaces_the_old_folder_whole(tmp_path: Path) -> None:
    final = _folder(tmp_path / "ds", {"old.txt": "1", "shared.txt": "old"})
    with atomic_folder(final) as stage:
        assert stage.parent == tmp_path and stage.name.startswith(".ds.tmp") and final.is_dir()
        (stage / "shared.txt").write_text("new")
    assert _contents(final) == {"shared.txt": "new"}  # nothing of the old folder survives
    assert _leftovers(tmp_path) == []
    with atomic_folder(tmp_path / "fresh") as stage:  # no old folder
        (stage / "a").write_text("a")
    assert _contents(tmp_path / "fresh") == {"a": "a"}


def test_folder_swap_failure_keeps_the_old_folder(tmp_path: Path) -> None:
    final = _folder(tmp_path / "ds", {"old.txt": "1"})
    with pytest.raises(_Boom), atomic_folder(final) as stage:
        (stage / "half.txt").write_text("half")
        raise _Boom
    assert _contents(final) == {"old.txt": "1"} and _leftovers(tmp_path) == []


def test_folder_keep_mode_keeps_the_first_writer(tmp_path: Path) -> None:
    final = _folder(tmp_path / "cache", {"theirs": "1"})
    with atomic_folder(final, if_exists="keep") as stage:
        (stage / "mine").write_text("2")
    assert _contents(final) == {"theirs": "1"} and _leftovers(tmp_path) == []


def test_swap_in_folder_recovers_from_a_crash_between_the_renames(tmp_path: Path) -> None:
    staged = _folder(tmp_path / ".ds.stage", {"new": "n"})
    aside = _folder(tmp_path / ".ds.aside", {"old": "o"})  # the old folder went aside, then the process died
    swap_in_folder(staged, tmp_path / "ds", aside=aside)
    assert _contents(tmp_path / "ds") == {"new": "n"} and not aside.exists() and not staged.exists()


def test_remove_stale_temps_keeps_live_writers(tmp_path: Path) -> None:
    dead = _folder(tmp_path / ".errors_k.tmp999999999.abc", {})
    legacy_dead = _folder(tmp_path / "errors_k.tmp999999998", {})  # an earlier version's name
    alive = _folder(tmp_path / f".errors_k.tmp{os.getppid()}.abc", {})
    own = _folder(tmp_path / f".errors_k.tmp{os.getpid()}.abc", {})
    other = _folder(tmp_path / "other.tmp999999999", {})  # another pattern
    assert remove_stale_temps(tmp_path, "errors_*") == sorted([dead, legacy_dead])
    assert alive.exists() and own.exists() and other.exists()
    assert remove_stale_temps(tmp_path, "errors_*", include_own=True) == [own]
    assert remove_stale_temps(tmp_path / "missing") == []


def test_json_written_by_the_module_is_plain_json(tmp_path: Path) -> None:
    path = write_json_atomic(tmp_path / "x.json", [1, "é"], ensure_ascii=False)
    assert json.loads(path.read_text(encoding="utf-8")) == [1, "é"]
