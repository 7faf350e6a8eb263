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
- anything else is a bug: the traceback is printed with a hint to report it, exit 1.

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
import signal
import sys
import threading
import traceback
import warnings
import zlib
from collections.abc import Callable, Sequence
from types import FrameType
from typing import Any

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
    "model",
    "pipeline",
    "tables",
)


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
    parser = argparse.ArgumentParser(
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
    parser = build_parser()
    args = parser.parse_args(argv)
    prefix = f"hipose-bop {args.command}"
    signals = _SignalState()
    signals.install()
    previous_showwarning = warnings.showwarning

    def show_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                     file: object = None, line: str | None = None) -> None:
        # One line per warning, like the errors: no source line, no module path.
        print(f"{prefix}: warning: {message}", file=sys.stderr)

    warnings.showwarning = show_warning
    try:
        result = args.func(args)
        sys.stdout.flush()
    except BrokenPipeError:
        _silence_stdout()
        return 141
    except KeyboardInterrupt:
        name = signal.Signals(signals.signum).name
        print(f"{prefix}: interrupted by {name}; finished outputs are kept, unfinished ones were not written",
              file=sys.stderr)
        return 128 + int(signals.signum)
    except Exception as error:
        if _is_user_error(error):
            print(f"{prefix}: error: {_one_line(error)}", file=sys.stderr)
            return 2
        traceback.print_exc()
        print(f"{prefix}: internal error: {_REPORT_HINT}", file=sys.stderr)
        return 1
    finally:
        signals.restore()
        warnings.showwarning = previous_showwarning
    return int(result or 0)


if __name__ == "__main__":
    raise SystemExit(main())
