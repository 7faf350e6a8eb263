"""hipose_bop.file_io: the one reader layer (every failure names the file), BopFormatError, file digests."""

from __future__ import annotations

import gzip
import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hipose_bop import file_io
from hipose_bop.file_io import (
    BopFormatError,
    check_file,
    file_sha256,
    hash_file_into,
    iter_text_lines,
    load_image,
    load_json,
    read_bytes,
    read_json_text,
    read_text,
)


class _OwnError(ValueError):
    pass


def test_one_class_and_one_implementation_behind_every_old_name() -> None:
    from hipose_bop import data
    from hipose_bop.data import io

    assert io.BopFormatError is BopFormatError and data.BopFormatError is BopFormatError
    for name in ("file_sha256", "read_bytes", "read_text", "load_json", "load_image"):
        assert getattr(io, name) is getattr(file_io, name), name


def test_standard_library_only_at_import_time() -> None:
    code = ("import sys, hipose_bop.file_io, hipose_bop.atomic; "
            "print(sorted(m for m in ('numpy', 'imageio', 'torch') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_folder_and_missing_file_name_the_path(tmp_path: Path) -> None:
    with pytest.raises(BopFormatError, match=rf"^{tmp_path}: is a folder; expected a JSON file$"):
        load_json(tmp_path)
    with pytest.raises(BopFormatError, match=rf"^{tmp_path / 'x.json'}: JSON file not found$"):
        load_json(tmp_path / "x.json")
    with pytest.raises(_OwnError, match="is a folder; expected a detection file"):
        check_file(tmp_path, "detection file", error=_OwnError)
    with pytest.raises(FileNotFoundError, match="x.json: detection file not found"):
        read_text(tmp_path / "x.json", "detection file", error=_OwnError, missing_error=FileNotFoundError)
    assert check_file(tmp_path / "." / __file__) == Path(__file__)


def test_gzip_and_fake_gzip(tmp_path: Path) -> None:
    (tmp_path / "a.json.gz").write_bytes(gzip.compress(b'{"1": [2]}'))
    assert load_json(tmp_path / "a.json.gz", keys_to_int=True) == {1: [2]}
    (tmp_path / "b.json.gz").write_bytes(b'{"1": [2]}')
    with pytest.raises(BopFormatError, match=r"b\.json\.gz: name ends in \.gz but the content is not gzip"):
        read_bytes(tmp_path / "b.json.gz")
    (tmp_path / "c.gz").write_bytes(gzip.compress(b"x" * 1000)[:-12])
    with pytest.raises(_OwnError, match=r"c\.gz: truncated or corrupt gzip stream"):
        read_bytes(tmp_path / "c.gz", error=_OwnError)


def test_utf8_json_and_bom(tmp_path: Path) -> None:
    path = tmp_path / "t.json"
    path.write_bytes(b'{"a": "\xe9"}')
    with pytest.raises(BopFormatError, match=r"t\.json: byte 7 is not UTF-8 \(b'\\xe9'\); expected UTF-8 text"):
        load_json(path)
    path.write_bytes(b'\xef\xbb\xbf{"a": 1}')
    assert read_text(path).startswith("\ufeff") and read_json_text(path) == '{"a": 1}'
    assert load_json(path) == {"a": 1}
    path.write_text('{"a": 1,\n "b": }')
    with pytest.raises(BopFormatError, match=r"t\.json:2:7: not valid JSON"):
        load_json(path)
    path.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(BopFormatError, match="nested too deeply"):
        load_json(path)


def test_text_lines_name_file_line_and_byte(tmp_path: Path) -> None:
    path = tmp_path / "r.csv"
    path.write_bytes(b"head\r\nrow one\nrow\xff\n")
    lines = iter_text_lines(path, "results CSV", error=_OwnError)
    assert next(lines) == "head\r" and next(lines) == "row one"
    with pytest.raises(_OwnError, match=r"r\.csv:3: byte 17 is not UTF-8 \(b'\\xff'\)"):
        next(lines)
    path.write_bytes(b"a\nb\n")
    assert list(iter_text_lines(path)) == ["a", "b"]  # a final newline makes no empty line
    with pytest.raises(BopFormatError, match="is a folder"):
        next(iter_text_lines(tmp_path))


def test_load_image_names_a_bad_image(tmp_path: Path) -> None:
    from hipose_bop.atomic import write_png_atomic

    image = np.arange(12, dtype=np.uint16).reshape(3, 4)
    write_png_atomic(tmp_path / "a.png", image)
    np.testing.assert_array_equal(load_image(tmp_path / "a.png"), image)
    (tmp_path / "b.png").write_bytes(b"not a png")
    with pytest.raises(BopFormatError, match=r"b\.png: cannot read image .*expected a PNG/JPEG/TIFF image"):
        load_image(tmp_path / "b.png")
    with pytest.raises(BopFormatError, match="image file not found"):
        load_image(tmp_path / "c.png")


def test_digests(tmp_path: Path) -> None:
    path = tmp_path / "w.bin"
    data = bytes(range(256)) * 9000  # more than one 1 MiB chunk
    path.write_bytes(data)
    assert file_sha256(path) == hashlib.sha256(data).hexdigest()
    keyed, expected = hashlib.sha256(), hashlib.sha256(b"w.bin\0" + data + b"gone.bin\0<absent>")
    hash_file_into(keyed, path)
    hash_file_into(keyed, tmp_path / "gone.bin")
    assert keyed.hexdigest() == expected.hexdigest()


def test_floor_one_readers_keep_their_errors(tmp_path: Path) -> None:
    from hipose_bop.detections import DetectionFormatError, load_detections
    from hipose_bop.results import load_bop19_csv

    with pytest.raises(FileNotFoundError, match="detection file not found"):
        load_detections(tmp_path / "none.json")
    with pytest.raises(DetectionFormatError, match="is a folder"):
        load_detections(tmp_path)
    bad = tmp_path / "d.json"
    bad.write_bytes(b'\xef\xbb\xbf[{"scene_id": "\xff"}]')
    with pytest.raises(DetectionFormatError, match=r"d\.json: byte \d+ is not UTF-8"):
        load_detections(bad)
    csv = tmp_path / "x_lmo-test.csv"
    csv.write_bytes(b"scene_id,im_id,obj_id,score,R,t,time\n\xe9\n")
    with pytest.raises(ValueError, match=r"x_lmo-test\.csv:2: byte 37 is not UTF-8") as caught:
        load_bop19_csv(csv)
    assert not isinstance(caught.value, BopFormatError)  # results keeps its plain ValueError


def test_portable_path_records_no_folder_of_the_machine(tmp_path: Path) -> None:
    from hipose_bop.file_io import portable_path

    repo = tmp_path / "repo"
    (repo / "reports").mkdir(parents=True)
    assert portable_path(repo / "reports" / "x.json", repo) == "reports/x.json"
    assert portable_path(tmp_path / "elsewhere" / "datasets" / "demo", repo) == ".../datasets/demo"


def test_committed_reports_record_no_absolute_path() -> None:
    import re

    reports = Path(__file__).resolve().parents[1] / "reports"
    found = {p.name for p in reports.rglob("*.json") if re.search(r'": "/(work|tmp|home|root)/', p.read_text())}
    assert not found, f"absolute machine paths in {sorted(found)}"
