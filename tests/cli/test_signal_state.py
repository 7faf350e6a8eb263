"""The CLI's signal handling puts back whatever handler it replaced, even one Python cannot name."""

from __future__ import annotations

import signal

from hipose_bop.cli import _SignalState


def test_restore_puts_back_a_handler_set_outside_python() -> None:
    before, before_int = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    state = _SignalState()
    try:
        state.install()
        assert signal.getsignal(signal.SIGTERM) == state.handler
        # signal.signal returns None for a handler that was not installed from Python (an embedding
        # process, a C extension); restoring it must not raise TypeError but give the default back.
        state.previous[signal.SIGTERM] = None
        state.restore()
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
        assert signal.getsignal(signal.SIGINT) == state.previous[signal.SIGINT]
    finally:
        signal.signal(signal.SIGTERM, before)
        signal.signal(signal.SIGINT, before_int)


def test_restore_puts_back_python_handlers() -> None:
    before, before_int = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    try:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        state = _SignalState()
        state.install()
        state.restore()
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGTERM, before)
        signal.signal(signal.SIGINT, before_int)
