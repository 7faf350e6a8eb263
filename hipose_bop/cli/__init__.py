"""Command-line face of the toolkit: `hipose-bop <subcommand>`.

Each domain registers its subcommands from its own module in this package
(`hipose_bop/cli/<domain>.py` defines `register(subparsers)`); the modules only parse
arguments and call library functions.

:func:`main` is the one error boundary of the toolkit (docs/reliability.md):

- user errors (``ValueError`` and its subclasses such as ``BopFormatError``, ``OSError``,
  ``EOFError``, unpickling and YAML errors) print ONE line ``hipose-bop CMD: error: MESSAGE`` (the
  message names the file and key) and exit 2, no traceback;
- a closed stdout (``| head``) exits quietly with 141 (128 + SIGPIPE);
- SIGINT / SIGTERM raise ``KeyboardInterrupt`` in the main thread, so every ``finally`` runs (temp
  files removed, worker pools torn down) and the command exits 130 / 143 with one line;
- anything else is a bug: the traceback is printed with a hint to report it, exit 1;
- every line it prints (errors, warnings, argparse's errors, traceback lines) goes through
  :func:`bound_message`: a value longer than ``MESSAGE_VALUE_CHARS`` (80) characters is cut, keeping
  its start and saying how much was cut, so that a 200 MB field cannot flood the terminal, while the
  file and key at the start of the message stay whole;
- a closed stdout or stderr (``>&-``, ``2>&-``; Python then has ``sys.stdout`` None) is no bug: what
  would be printed there is dropped, the command does its job, and the file descriptor is pointed at
  /dev/null so that no file the command opens gets number 1 or 2 (a library writing to "stdout" would
  write into it).

Imports: the modules of this package import only the standard library and ``hipose_bop.cli`` at
their top; each command imports the library code it runs inside its own function, so that
``hipose-bop --help`` and every command start without numpy, torch, pandas, trimesh or OpenGL
(``tests/cli/test_startup.py`` checks it).
"""

from __future__ import annotations

import argparse
import importlib
import os
import pickle
import re
import signal
import sys
import threading
import traceback
import warnings
import zlib
from collections.abc import Callable, Sequence
from types import FrameType
from typing import IO, Any, NoReturn

# Order = order in `--help`. A module missing here simply contributes nothing.
_COMMAND_MODULES = (
    "data",
    "convert",
    "encoding",
    "detections",
    "solvers",
    "metrics",
    "coco",
    "results",
    "visualize",
    "train",
    "pipeline",
    "tables",
)


MESSAGE_VALUE_CHARS = 80  # an echoed value longer than this is cut in every printed message
MESSAGE_LINE_CHARS = 1000  # no printed message line is longer than this
_PATH_CHARS = 4096  # PATH_MAX: a run this short holding a path separator is a file name, never cut
# A quoted value ('...' or "...", opening after a space or ( [ { = : , and closing before a space,
# punctuation or the end: not an apostrophe inside a word) or a run without spaces.
_LONG_VALUE = re.compile(r"""(?<![^\s(\[{=:,])(?:'([^'\n]*)'|"([^"\n]*)")(?=$|[\s,;:.)\]}])|\S{"""
                         + str(MESSAGE_VALUE_CHARS + 1) + ",}")
_INT_LIMIT = re.compile(r"Exceeds the limit \((\d+) digits\) for integer string conversion(?:: value has (\d+) digits)?"
                        r"(?:; use sys\.set_int_max_str_digits\(\) to increase the limit)?")


_SCAN_CHARS = 1 << 20  # of a longer message only the first and the last this many characters are scanned
_SKIPPED = "\ue000"  # stands for the unscanned middle of a huge message while it is scanned


def _cut(value: str, length: int) -> str:
    """The start of a value of ``length`` characters and how many were cut."""
    return f"{value[:MESSAGE_VALUE_CHARS].replace(_SKIPPED, '')}\u2026 ({length - MESSAGE_VALUE_CHARS} characters cut)"


def _value_cutter(skipped: int) -> Callable[[re.Match[str]], str]:
    def cut_value(match: re.Match[str]) -> str:
        whole = match.group(0)
        quoted = match.group(1) if match.group(1) is not None else match.group(2)
        value = whole if quoted is None else quoted
        length = len(value) + (skipped - 1 if _SKIPPED in value else 0)
        if length <= MESSAGE_VALUE_CHARS or (length <= _PATH_CHARS and os.sep in value):
            return whole
        return _cut(value, length) if quoted is None else f"{whole[0]}{_cut(value, length)}{whole[0]}"

    return cut_value


def _int_limit(match: re.Match[str]) -> str:
    limit, digits = match.group(1), match.group(2)
    if digits is None:  # int -> str
        return f"an integer of more than {limit} digits, over Python's limit for integers written as text"
    return (f"an integer of {digits} digits, over Python's limit of {limit} digits for integers read from text "
            "(expected ids, counts and sizes of ordinary length)")


def bound_message(text: str) -> str:
    """``text`` as one bounded line: line breaks joined, every quoted value or space-free run longer
    than ``MESSAGE_VALUE_CHARS`` cut to its start plus ``… (N characters cut)`` (a run that holds a
    path separator and fits PATH_MAX is a file name and stays), and the whole line cut in the middle
    to ``MESSAGE_LINE_CHARS``. Python's int-string limit message is said plainly. For every line a
    command prints about a problem (the boundary applies it to errors and warnings)."""
    skipped = 0
    if len(text) > 2 * _SCAN_CHARS:  # a 200 MB message: scan its ends only, in linear time either way
        skipped = len(text) - 2 * _SCAN_CHARS
        text = f"{text[:_SCAN_CHARS]}{_SKIPPED}{text[-_SCAN_CHARS:]}"
    line = " ".join(part.strip() for part in text.splitlines() if part.strip())
    line = _INT_LIMIT.sub(_int_limit, _LONG_VALUE.sub(_value_cutter(skipped), line))
    line = line.replace(_SKIPPED, f" \u2026 ({skipped} characters cut) \u2026 ")
    if len(line) > MESSAGE_LINE_CHARS:
        tail = 100
        head = MESSAGE_LINE_CHARS - tail - 60
        line = f"{line[:head]} \u2026 ({len(line) - head - tail} characters cut) \u2026 {line[-tail:]}"
    return line


class _ArgumentParser(argparse.ArgumentParser):
    """argparse, with its error line bounded like every other message (it echoes the bad value)."""

    def error(self, message: str) -> NoReturn:
        super().error(bound_message(message))


def print_json(content: object, indent: int = 1) -> None:
    """Print ``content`` to stdout as strict JSON (non-finite numbers as null), like every JSON file we write."""
    # Lazy: hipose_bop.data pulls numpy and the dataset layer, which `--help` does not need.
    from hipose_bop.data.io import dumps_strict

    print(dumps_strict(content, where="<stdout>", indent=indent))


def _setup_environment() -> None:
    # Headless rendering and offline timm must be configured before the libraries load.
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    os.environ.setdefault("HF_HUB_OFFLINE", "1")


def build_parser() -> argparse.ArgumentParser:
    parser = _ArgumentParser(
        prog="hipose-bop",
        description="HiPose on the BOP benchmark: data, encoding, solvers, network, BOP metrics, tables.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="<command>")
    subparsers.required = True
    for name in _COMMAND_MODULES:
        try:
            module = importlib.import_module(f"hipose_bop.cli.{name}")
        except ModuleNotFoundError as error:
            if error.name == f"hipose_bop.cli.{name}":
                continue
            raise
        module.register(subparsers)
    return parser


_USER_ERRORS: tuple[type[BaseException], ...] = (ValueError, OSError, EOFError, pickle.UnpicklingError, zlib.error)
_REPORT_HINT = "this is a bug in hipose-bop: please report it with the command line and the traceback above"


def _is_user_error(error: BaseException) -> bool:
    if isinstance(error, _USER_ERRORS):
        return True
    # YAML syntax errors (PyYAML is imported lazily by the commands that read configs).
    return type(error).__module__.split(".")[0] == "yaml" and type(error).__name__.endswith("Error")


def _one_line(error: BaseException) -> str:
    if isinstance(error, OSError) and error.filename is not None and error.strerror:
        return f"{error.filename}: {error.strerror}"
    text = str(error).strip() or type(error).__name__
    return " ".join(part.strip() for part in text.splitlines() if part.strip())


def _say(line: str, bound: bool = True) -> None:
    """Print one line to stderr, bounded (:func:`bound_message`); a closed stderr takes nothing and
    is no error."""
    stream = sys.stderr
    if stream is None:  # print(file=None) would write to stdout
        return
    try:
        print(bound_message(line) if bound else line, file=stream)
    except (OSError, ValueError):
        pass


def _print_traceback(error: BaseException) -> None:
    """The traceback as Python prints it, but a line over ``MESSAGE_LINE_CHARS`` (the exception's
    message holding a huge value) bounded like the other messages."""
    for chunk in traceback.format_exception(error):
        for line in chunk.rstrip("\n").split("\n"):
            if len(line) > MESSAGE_LINE_CHARS:
                line = line[: len(line) - len(line.lstrip())] + bound_message(line)
            _say(line, bound=False)


def _closed(stream: IO[str] | None) -> bool:
    return stream is None or bool(getattr(stream, "closed", False))


def _reserve_standard_fds() -> None:
    """Point a closed fd 0, 1 or 2 (``>&-``) at /dev/null: otherwise the next file the command opens
    gets that number, and whatever writes to "stdout" (a C library, a child process) writes into it."""
    for fd in (0, 1, 2):
        try:
            os.fstat(fd)
        except OSError:
            try:
                new = os.open(os.devnull, os.O_RDWR)
            except OSError:
                return
            if new != fd:
                os.dup2(new, fd)
                os.close(new)
            else:
                os.set_inheritable(fd, True)


class _MissingStreams:
    """sys.stdout / sys.stderr that are None (the fd was closed when Python started) replaced, while
    the command runs, by /dev/null streams: prints are dropped instead of failing (progress bars
    write to sys.stderr without checking it)."""

    def __init__(self) -> None:
        self.opened: dict[str, IO[str]] = {}

    def install(self) -> None:
        for name in ("stdout", "stderr"):
            if getattr(sys, name) is None:
                self.opened[name] = open(os.devnull, "w", encoding="utf-8")  # noqa: SIM115  # closed in restore
                setattr(sys, name, self.opened[name])

    def restore(self) -> None:
        for name, stream in self.opened.items():
            if getattr(sys, name) is stream:
                setattr(sys, name, None)
            stream.close()


def _ignore_unraisable(unraisable: object) -> None:
    return None


class _SignalState:
    """The signal that interrupted the command (SIGTERM is turned into KeyboardInterrupt)."""

    def __init__(self) -> None:
        self.signum = signal.SIGINT
        # What signal.signal returned: a handler, SIG_DFL / SIG_IGN, or None (set outside Python).
        self.previous: dict[int, Callable[[int, FrameType | None], Any] | int | signal.Handlers | None] = {}
        self.previous_unraisablehook = sys.unraisablehook

    def handler(self, signum: int, frame: object) -> None:
        self.signum = signal.Signals(signum)
        for sig in self.previous:  # a second signal must not interrupt the teardown of the first
            signal.signal(sig, signal.SIG_IGN)
        # Objects the interrupt left half-built (e.g. an image plugin) may fail in __del__ while the
        # stack unwinds; that "Exception ignored" noise is a consequence of the signal, not a bug.
        sys.unraisablehook = _ignore_unraisable
        raise KeyboardInterrupt(signal.Signals(signum).name)

    def install(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return  # signal handlers can only be set from the main thread (e.g. main() in a test thread)
        for sig in (signal.SIGINT, signal.SIGTERM):
            self.previous[sig] = signal.signal(sig, self.handler)

    def restore(self) -> None:
        for sig, previous in self.previous.items():
            # None (a handler set outside Python) cannot be put back: signal.signal would raise TypeError
            signal.signal(sig, signal.SIG_DFL if previous is None else previous)
        sys.unraisablehook = self.previous_unraisablehook


def _silence_stdout() -> None:
    # The reader went away: point stdout at /dev/null so the interpreter's final flush is silent too.
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


def main(argv: Sequence[str] | None = None) -> int:
    _setup_environment()
    _reserve_standard_fds()
    streams = _MissingStreams()
    streams.install()
    try:
        return _main(argv)
    finally:
        streams.restore()


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    prefix = f"hipose-bop {args.command}"
    signals = _SignalState()
    signals.install()
    previous_showwarning = warnings.showwarning

    def show_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                     file: object = None, line: str | None = None) -> None:
        # One line per warning, like the errors: no source line, no module path.
        _say(f"{prefix}: warning: {message}")

    warnings.showwarning = show_warning
    try:
        result = args.func(args)
        if not _closed(sys.stdout):
            sys.stdout.flush()
    except BrokenPipeError:
        _silence_stdout()
        return 141
    except KeyboardInterrupt:
        name = signal.Signals(signals.signum).name
        _say(f"{prefix}: interrupted by {name}; finished outputs are kept, unfinished ones were not written")
        return 128 + int(signals.signum)
    except Exception as error:
        if isinstance(error, ValueError) and _closed(sys.stdout) and "closed file" in str(error):
            return 141  # stdout closed under the command (main() called with a closed sys.stdout): as | head
        if _is_user_error(error):
            _say(f"{prefix}: error: {_one_line(error)}")
            return 2
        _print_traceback(error)
        _say(f"{prefix}: internal error: {_REPORT_HINT}")
        return 1
    finally:
        signals.restore()
        warnings.showwarning = previous_showwarning
    return int(result or 0)


if __name__ == "__main__":
    raise SystemExit(main())
