"""Untrusted files cannot take unbounded memory (failure class 7): a gzip bomb, a file larger than the
input cap (``HIPOSE_BOP_MAX_INPUT_MB``) or a gzip whose size field lies is refused with one line naming
the file and the variable, by every reader of untrusted files (detection files in both formats, the
results CSV, the shared bounded reader); under an address-space cap the refusal is still one line,
never a MemoryError. Table-driven with a 1 MiB cap and bombs of a few MiB, so it runs in a second."""

from __future__ import annotations

import gzip
import os
import resource
import struct
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from hipose_bop.results import BOP19_HEADER

from .conftest import CliResult, changed, snapshot

CAP_ENV = "HIPOSE_BOP_MAX_INPUT_MB"
MIB = 1 << 20
ROW = b"2,3,5,1.0,1 0 0 0 1 0 0 0 1,1 2 3,0.5\n"


def _bomb(head: bytes, tail: bytes, mib: int) -> bytes:
    """gzip members of 1 MiB of spaces each (valid JSON around them): ``mib`` MiB from ~1 KiB per MiB."""
    space = gzip.compress(b" " * MIB, 9)
    return gzip.compress(head, 9) + space * mib + gzip.compress(tail, 9)


def _forged_size(gz: bytes) -> bytes:
    """A one-member gzip whose size field (ISIZE, the last 4 bytes) claims 100 bytes."""
    return gz[:-4] + struct.pack("<I", 100)


def _big_csv(mib: int) -> bytes:
    return BOP19_HEADER.encode() + b"\n" + ROW * (mib * MIB // len(ROW) + 1)


# (case id, file name, bytes, command) -- every case exceeds the 1 MiB cap of the tests
BOMB_CASES: list[tuple[str, str, bytes, str]] = [
    ("dict_gz_bomb", "d.json.gz", _bomb(b'{"2/3": []', b"}", 4), "detections"),
    ("coco_gz_bomb", "c.json.gz", _bomb(b"[", b"]", 4), "detections"),
    ("coco_gz_bomb_named_json", "c.json", _bomb(b"[", b"]", 4), "detections"),
    ("coco_gz_forged_size", "c.json.gz", _forged_size(gzip.compress(b"[" + b" " * (3 * MIB) + b"]", 9)),
     "detections"),
    ("coco_plain_too_big", "c.json", b"[" + b" " * (2 * MIB) + b"]", "detections"),
    ("dict_plain_too_big", "d.json", b'{"2/3": []' + b" " * (2 * MIB) + b"}", "detections"),
    ("csv_too_big_merge", "r_lmo-test.csv", _big_csv(2), "merge-results"),
    ("csv_too_big_check", "r_lmo-test.csv", _big_csv(2), "check-submission"),
]


@pytest.mark.parametrize(("case", "name", "content", "command"), BOMB_CASES, ids=[c[0] for c in BOMB_CASES])
def test_oversized_input_refused_in_one_line(case: str, name: str, content: bytes, command: str, tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch, cli: Callable[..., CliResult]) -> None:
    monkeypatch.setenv(CAP_ENV, "1")
    path = tmp_path / name
    path.write_bytes(content)
    before = snapshot(tmp_path)
    args = {"detections": ("detections", path), "merge-results": ("merge-results", path, "-o", tmp_path / "m.csv"),
            "check-submission": ("check-submission", path)}[command]
    result = cli(*args)
    text = result.out if command == "check-submission" else result.err
    lines = [ln for ln in text.splitlines() if ln.strip()]
    assert result.rc == (1 if command == "check-submission" else 2), (case, result.out, result.err)
    assert len(lines) == 1 and "Traceback" not in result.err, (case, result.out, result.err)
    assert str(path) in lines[0] and CAP_ENV in lines[0] and "1 MiB" in lines[0], lines[0]
    assert changed(before, snapshot(tmp_path)) == []


def test_the_shared_bounded_reader_refuses_and_the_variable_raises_the_cap(tmp_path: Path,
                                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    from hipose_bop.bounded_read import InputTooLargeError, read_input_bytes

    path = tmp_path / "scene_gt.json.gz"
    path.write_bytes(_bomb(b"{", b"}", 3))
    monkeypatch.setenv(CAP_ENV, "1")
    with pytest.raises(InputTooLargeError, match=rf"{path}: .*more than the 1 MiB .*{CAP_ENV}"):
        read_input_bytes(path)

    class NamedError(ValueError):
        pass

    with pytest.raises(NamedError):  # each reader keeps its own one-line error type
        read_input_bytes(path, what="JSON file", error=NamedError)
    monkeypatch.setenv(CAP_ENV, "8")
    assert read_input_bytes(path) == b"{" + b" " * (3 * MIB) + b"}"


@pytest.mark.parametrize("value", ["abc", "0", "-3", "nan"])
def test_a_bad_cap_value_is_one_line_naming_the_variable(value: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                         cli: Callable[..., CliResult]) -> None:
    path = tmp_path / "d.json"
    path.write_text("[]")
    monkeypatch.setenv(CAP_ENV, value)
    result = cli("detections", path)
    assert result.rc == 2 and CAP_ENV in result.err and len(result.err.strip().splitlines()) == 1, result.err


_CHILD = """
import resource, sys
limit = int(sys.argv[2])
resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
from hipose_bop.cli import main
sys.exit(main(["detections", sys.argv[1]]))
"""


def test_bomb_under_an_address_space_cap_is_one_line_not_a_memory_error(tmp_path: Path) -> None:
    """A 512 MiB bomb (~0.5 MiB on disk) in a process capped at 512 MiB of address space: whole-file
    decompression would die with MemoryError; the bounded reader refuses it in one line (exit 2)."""
    path = tmp_path / "bomb.json.gz"
    path.write_bytes(_bomb(b"[", b"]", 512))
    env = {**os.environ, CAP_ENV: "1", "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    limit = 512 * MIB
    assert resource.getrlimit(resource.RLIMIT_AS)[1] in (resource.RLIM_INFINITY,) or \
        resource.getrlimit(resource.RLIMIT_AS)[1] >= limit
    proc = subprocess.run([sys.executable, "-c", _CHILD, str(path), str(limit)], capture_output=True, text=True,
                          env=env, timeout=60)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert len(lines) == 1 and "MemoryError" not in proc.stderr and str(path) in lines[0], proc.stderr[-2000:]
    assert CAP_ENV in lines[0]
