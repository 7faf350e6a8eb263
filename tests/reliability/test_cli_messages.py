"""Messages of the one error boundary (class 8 of "no silent wrong answer"): a closed stdout or
stderr is no bug; the atomic writers name the target, never their temp file, whatever fails (a full
disk, no permission, a rename); every printed error, warning and traceback line is bounded (a huge
value is cut to 80 characters, the file and key stay); an integer over Python's int-string limit
gives one plain line; a bad ``--obj-id`` names the option."""

from __future__ import annotations

import errno
import io
import os
import subprocess
import sys
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hipose_bop import atomic
from hipose_bop.cli import MESSAGE_LINE_CHARS, bound_message
from hipose_bop.results import load_bop19_csv, save_bop19_csv_atomic

from .conftest import TEST_DATA, CliResult, changed, snapshot

BIG = 1_000_000  # characters of a "huge" value (the 200 MB field of the issue, scaled down)


# ------------------------------------------------------------------------------------ faults


class _FullRaw(io.FileIO):
    """A file on a full disk: every write fails with ENOSPC, as write(2) does."""

    def write(self, data: Any) -> int:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def _full_fdopen(fd: int, mode: str = "r", buffering: int = -1, encoding: str | None = None,
                 errors: str | None = None, newline: str | None = None, closefd: bool = True) -> Any:
    buffered = io.BufferedWriter(_FullRaw(fd, "w", closefd=closefd))
    return buffered if "b" in mode else io.TextIOWrapper(buffered, encoding=encoding, errors=errors, newline=newline)


def _denied_mkstemp(suffix: str | None = None, prefix: str | None = None, dir: str | None = None,
                    text: bool = False) -> tuple[int, str]:
    # What mkstemp raises in a folder without write permission: the temp name it tried.
    raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), os.path.join(dir or ".", f"{prefix}x1y2z3{suffix}"))


def _denied_mkdtemp(suffix: str | None = None, prefix: str | None = None, dir: str | None = None) -> str:
    raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), os.path.join(dir or ".", f"{prefix}x1y2z3"))


def _failing_replace(src: Any, dst: Any, **kwargs: Any) -> None:
    raise OSError(errno.EIO, os.strerror(errno.EIO), os.fspath(src), None, os.fspath(dst))


def _full_torch_save(payload: Any, f: Any, *args: Any, **kwargs: Any) -> None:
    # torch.save by path on a full disk (checked on a 64 kB tmpfs): part of the file, then this RuntimeError.
    Path(f).write_bytes(b"PK\x03\x04")
    raise RuntimeError("basic_ios::clear: iostream error")


def _fault(monkeypatch: pytest.MonkeyPatch, fault: str, torch_too: bool = False) -> None:
    if fault == "full disk":
        monkeypatch.setattr(os, "fdopen", _full_fdopen)
        if torch_too:
            import torch

            monkeypatch.setattr(torch, "save", _full_torch_save)
    elif fault == "no permission":
        monkeypatch.setattr(tempfile, "mkstemp", _denied_mkstemp)
        monkeypatch.setattr(tempfile, "mkdtemp", _denied_mkdtemp)
    elif fault == "rename fails":
        monkeypatch.setattr(os, "replace", _failing_replace)
    else:
        raise AssertionError(fault)


def _write_folder(target: Path) -> None:
    with atomic.atomic_folder(target) as stage:
        atomic.write_text_atomic(stage / "a.txt", "a" * 100_000)


WRITERS: dict[str, Callable[[Path], object]] = {
    "text": lambda p: atomic.write_text_atomic(p, "x" * 100_000),
    "bytes": lambda p: atomic.write_bytes_atomic(p, b"x" * 100_000),
    "gzip": lambda p: atomic.write_gzip_atomic(p, os.urandom(100_000)),
    "json": lambda p: atomic.write_json_atomic(p, {"a": list(range(10_000))}),
    "png": lambda p: atomic.write_png_atomic(p, np.zeros((64, 64), np.uint8)),
    "torch": lambda p: atomic.save_torch_atomic(p, {"w": list(range(100))}),
    "folder": _write_folder,
}


@pytest.mark.parametrize("fault", ["full disk", "no permission", "rename fails"])
@pytest.mark.parametrize("writer", sorted(WRITERS))
def test_atomic_writers_name_the_target(writer: str, fault: str, tmp_path: Path,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "out" / f"result.{writer}"
    target.parent.mkdir()
    before = snapshot(tmp_path)
    _fault(monkeypatch, fault, torch_too=writer == "torch")
    with pytest.raises(OSError) as caught:
        WRITERS[writer](target)
    monkeypatch.undo()
    error = caught.value
    assert error.filename is not None and str(error.filename).startswith(str(target)), (writer, fault, error)
    assert ".tmp" not in str(error) and error.strerror, (writer, fault, error)
    assert changed(before, snapshot(tmp_path)) == [], (writer, fault)  # no temp file or stage left


def test_an_unrelated_os_error_in_the_block_keeps_its_file(tmp_path: Path) -> None:
    other = tmp_path / "input.csv"
    with pytest.raises(FileNotFoundError) as caught, atomic.atomic_write(tmp_path / "out.txt") as handle:
        handle.write("x")
        other.read_text()
    assert caught.value.filename == str(other)
    assert not list(tmp_path.iterdir())


# ------------------------------------------------------------------------------------ the CLI's messages


def _csv(folder: Path, name: str, field: int | None = None, value: str = "") -> Path:
    """The real frame's GT as a results CSV; with ``field``, that field of its first row replaced by ``value``."""
    rows = [e for e in load_bop19_csv(TEST_DATA / "lmo_test_gt_bop19.csv") if (e.scene_id, e.im_id) == (2, 3)]
    path = save_bop19_csv_atomic(folder / name, rows)
    if field is not None:
        lines = path.read_text().splitlines()
        fields = lines[1].split(",")
        fields[field] = value
        lines[1] = ",".join(fields)
        path.write_text("\n".join(lines) + "\n")
    return path


def _warns_hugely(*args: Any, **kwargs: Any) -> Path:
    warnings.warn(f"{args[1]}: " + "w" * BIG, stacklevel=2)
    return Path(args[1])


def _raises_hugely(*args: Any, **kwargs: Any) -> None:
    raise ZeroDivisionError("z" * BIG)


# name -> (build(tmp, lmo_root, monkeypatch) -> (args, named), rc, words the message must hold, words it must not)
Case = tuple[Callable[[Path, Path, pytest.MonkeyPatch], tuple[list[Any], str]], int, tuple[str, ...], tuple[str, ...]]


def _merge_with(fault: str) -> Callable[[Path, Path, pytest.MonkeyPatch], tuple[list[Any], str]]:
    def build(tmp: Path, lmo_root: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[list[Any], str]:
        a = _csv(tmp, "a_lmo-test.csv")
        out = tmp / "merged" / "m_lmo-test.csv"
        out.parent.mkdir()
        _fault(monkeypatch, fault)
        return ["merge-results", a, "-o", out], str(out)

    return build


def _evaluate(field: int, value: str) -> Callable[[Path, Path, pytest.MonkeyPatch], tuple[list[Any], str]]:
    def build(tmp: Path, lmo_root: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[list[Any], str]:
        path = _csv(tmp, "bad_lmo-test.csv", field, value)
        return ["evaluate", path, "--datasets-root", lmo_root, "--quiet", "--out", tmp / "scores"], str(path)

    return build


def _detections(body: str, targets: str | None = None) -> Callable[[Path, Path, pytest.MonkeyPatch],
                                                                     tuple[list[Any], str]]:
    def build(tmp: Path, lmo_root: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[list[Any], str]:
        dets = tmp / "dets.json"
        dets.write_text(body)
        if targets is None:
            return ["detections", dets], str(dets)
        target_file = tmp / "targets.json"
        target_file.write_text(targets)
        return ["detections", dets, "--targets", target_file], ""  # the reader, not the boundary, names it

    return build


def _plot_codes(obj_id: str) -> Callable[[Path, Path, pytest.MonkeyPatch], tuple[list[Any], str]]:
    def build(tmp: Path, lmo_root: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[list[Any], str]:
        return ["plot-codes", "--datasets-root", lmo_root, "--dataset", "lmo", "--obj-id", obj_id,
                "--out", tmp / "c.png"], "--obj-id"

    return build


def _visualize(obj_id: str) -> Callable[[Path, Path, pytest.MonkeyPatch], tuple[list[Any], str]]:
    def build(tmp: Path, lmo_root: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[list[Any], str]:
        return ["visualize", _csv(tmp, "a_lmo-test.csv"), "--datasets-root", lmo_root, "--out", tmp / "gallery",
                "--obj-id", obj_id, "--quiet"], "--obj-id"

    return build


def _patched(name: str, replacement: Callable[..., Any], names_the_file: bool = True) -> Callable[
        [Path, Path, pytest.MonkeyPatch], tuple[list[Any], str]]:
    def build(tmp: Path, lmo_root: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[list[Any], str]:
        import hipose_bop.results

        monkeypatch.setattr(hipose_bop.results, name, replacement)
        a = _csv(tmp, "a_lmo-test.csv")
        return ["merge-results", a, "-o", tmp / "m_lmo-test.csv"], str(tmp / "m_lmo-test.csv") if names_the_file else ""

    return build


CASES: dict[str, Case] = {
    "full disk": (_merge_with("full disk"), 2, ("No space left on device",), (".tmp",)),
    "no permission": (_merge_with("no permission"), 2, ("Permission denied",), (".tmp",)),
    "rename fails": (_merge_with("rename fails"), 2, ("Input/output error",), (".tmp",)),
    "1 MB time field": (_evaluate(6, "x" * BIG), 2, ("time:", "characters cut"), ()),
    "1 MB R field with spaces": (_evaluate(4, "1 " * (BIG // 2)), 2, ("R:", "characters cut"), ()),
    "10^5-digit id in the CSV": (_evaluate(0, "1" * 100_000), 2, ("scene_id", "characters cut"), ()),
    "1 MB string in a detection file": (
        _detections('{"2/3": [{"bbox_est": "%s", "obj_id": 1, "score": 1}]}' % ("y" * BIG)), 2,
        ("bbox_est", "characters cut"), ()),
    "10^5-digit integer in a JSON file": (
        _detections('{"2/3": []}', '[{"scene_id": %s, "im_id": 3, "obj_id": 1, "inst_count": 1}]' % ("1" * 100_000)),
        2, ("100000 digits",), ("set_int_max_str_digits",)),
    "--obj-id abc (visualize)": (_visualize("abc"), 2, ("'abc'",), ()),
    "--obj-id 1,,2 (visualize)": (_visualize("1,,2"), 2, ("'1,,2'",), ()),
    "--obj-id of 10^5 digits (plot-codes)": (_plot_codes("1" * 100_000), 2, ("characters cut",), ()),
    "a huge warning": (_patched("merge_bop19_csvs", _warns_hugely), 0, ("warning:", "characters cut"), ()),
    "a bug with a huge message": (_patched("merge_bop19_csvs", _raises_hugely, False), 1,
                                  ("ZeroDivisionError", "characters cut", "please report"), ()),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_messages_are_one_bounded_line_naming_the_file(case: str, tmp_path: Path, lmo_root: Path,
                                                       monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture,
                                                       cli: Callable[..., CliResult]) -> None:
    build, rc, words, banned = CASES[case]
    work = tmp_path / "work"
    work.mkdir()
    args, named = build(work, lmo_root, monkeypatch)
    before = snapshot(work)
    try:
        result = cli(*args)
    except SystemExit as stop:  # argparse refuses the argument before the boundary runs
        result = CliResult(int(stop.code or 0), "", capsys.readouterr().err)
    monkeypatch.undo()
    lines = [ln for ln in result.err.splitlines() if ln.strip()]
    assert result.rc == rc, (case, result.rc, result.err[:2000])
    assert all(len(ln) <= MESSAGE_LINE_CHARS for ln in lines), (case, max(map(len, lines)))
    if rc == 1:  # a bug: the traceback, bounded line by line, then the hint
        assert "Traceback" in result.err and len(result.err) < 20 * MESSAGE_LINE_CHARS, case
    else:
        message = [ln for ln in lines if not ln.startswith("usage:") and not ln.startswith(" ")]
        assert len(message) == 1 and "Traceback" not in result.err, (case, result.err[:2000])
        assert len(message[0]) < 400, (case, message[0])
    text = result.err
    assert named in text, (case, text[:2000])
    for word in words:
        assert word in text, (case, word, text[:2000])
    for word in banned:
        assert word not in text, (case, word, text[:2000])
    if rc == 2:
        assert changed(before, snapshot(work)) == [], case


# ------------------------------------------------------------------------------------ the cut itself


@pytest.mark.parametrize(("text", "kept", "cut"), [
    ("a.csv:2: time: expected a number (got '" + "x" * 500 + "')", ["a.csv:2: time: expected a number (got 'x"],
     ["x" * 81]),
    ("d.json: key '2/3' record 0: field 'bbox' must be a list, got \"" + "1 " * 300 + "\"",
     ["d.json: key '2/3' record 0: field 'bbox'"], ["1 " * 41]),
    ("/" + "long_folder_name/" * 20 + "file.csv:2: bad value " + "v" * 300,
     ["/" + "long_folder_name/" * 20 + "file.csv:2: bad value"], ["v" * 81]),
    ("the camera's K is wrong and this text is long" + " and long" * 20, ["camera's K", " and long" * 20], []),
    ("x.csv:2: time: bad (got '" + "x" * 10_000_000 + "') tail", ["x.csv:2: time: bad (got 'x",
                                                                  "(9999920 characters cut)') tail"], ["x" * 81]),
    ("x.csv:2: R: bad (got '" + "1 " * 5_000_000 + "')", ["x.csv:2: R: bad (got '1 1", "(9999920 characters cut)')"],
     ["1 " * 41]),
])
def test_the_cut_keeps_files_keys_and_text(text: str, kept: list[str], cut: list[str]) -> None:
    line = bound_message(text)
    for part in kept:
        assert part in line, (part, line)
    for part in cut:
        assert part not in line, (part, line)
    assert ("characters cut" in line) == bool(cut)
    assert len(line) <= MESSAGE_LINE_CHARS


# ------------------------------------------------------------------------------------ closed standard streams

# merge-results that also warns once (stdout: "wrote ...", stderr: one warning line)
_WARNING_MERGE = """
import sys, warnings
import hipose_bop.results as results
real = results.merge_bop19_csvs
def merge(*args, **kwargs):
    warnings.warn("a warning", stacklevel=2)
    return real(*args, **kwargs)
results.merge_bop19_csvs = merge
from hipose_bop.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize("closed", ["stdout", "stderr", "both"])
def test_closed_standard_streams_are_no_bug(closed: str, tmp_path: Path) -> None:
    """``hipose-bop ... >&-`` / ``2>&-``: the command does its job and exits 0. Before, the final flush
    of a None stdout was reported as a bug, and a warning for a None stderr was printed to stdout."""
    a = _csv(tmp_path, "a_lmo-test.csv")
    out = tmp_path / "m_lmo-test.csv"
    redirect = {"stdout": ">&-", "stderr": "2>&-", "both": ">&- 2>&-"}[closed]
    proc = subprocess.run(["sh", "-c", f'exec "$@" {redirect}', "sh", sys.executable, "-c", _WARNING_MERGE,
                           "merge-results", str(a), "-o", str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert [(e.scene_id, e.im_id, e.obj_id) for e in load_bop19_csv(out)] == [
        (e.scene_id, e.im_id, e.obj_id) for e in load_bop19_csv(a)]
    assert "warning" not in proc.stdout, proc.stdout
    assert proc.stdout == ("" if closed != "stderr" else f"wrote {out}\n"), proc.stdout
    assert proc.stderr == ("hipose-bop merge-results: warning: a warning\n" if closed == "stdout" else ""), proc.stderr


@pytest.mark.parametrize(("stream", "state"), [("stdout", "none"), ("stdout", "closed"), ("stderr", "none"),
                                               ("stderr", "closed")])
def test_none_or_closed_streams_in_process(stream: str, state: str, tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture) -> None:
    """main() called with sys.stdout / sys.stderr None or closed: no bug, no message on the wrong stream;
    a closed stdout object is a reader that went away (141, as with ``| head``)."""
    import hipose_bop.results
    from hipose_bop.cli import main

    real = hipose_bop.results.merge_bop19_csvs

    def merge(*args: Any, **kwargs: Any) -> Path:
        warnings.warn("a warning", stacklevel=2)
        return real(*args, **kwargs)

    a = _csv(tmp_path, "a_lmo-test.csv")
    out = tmp_path / "m_lmo-test.csv"
    replacement = None
    if state == "closed":
        replacement = io.StringIO()
        replacement.close()
    capsys.readouterr()
    monkeypatch.setattr(hipose_bop.results, "merge_bop19_csvs", merge)
    monkeypatch.setattr(sys, stream, replacement)
    try:
        rc = main(["merge-results", str(a), "-o", str(out)])
    finally:
        monkeypatch.undo()
    captured = capsys.readouterr()
    assert rc == (141 if (stream, state) == ("stdout", "closed") else 0), (stream, state, rc)
    assert out.is_file()
    assert "warning" not in captured.out, captured.out
    if stream == "stdout":
        assert captured.out == "" and captured.err == "hipose-bop merge-results: warning: a warning\n", captured
    else:
        assert captured.out == f"wrote {out}\n" and captured.err == "", captured
