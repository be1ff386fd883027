"""The signals that stop a render: Ctrl-C (SIGINT), SIGTERM and SIGHUP, handled alike.

Farm managers, ``timeout`` and ``kill`` send SIGTERM, a closed terminal or ssh session
SIGHUP; both are turned into the same :class:`Interrupted` (a ``KeyboardInterrupt``) that
Ctrl-C raises, so every ``except``/``finally`` that cleans up after Ctrl-C (a half-written
video removed, the workers stopped, finished frames kept) runs for them too. The exit
status is the shell's ``128 + signal number`` (130, 143, 129).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

#: The signals handled like Ctrl-C (SIGHUP does not exist on Windows).
STOP_SIGNALS: tuple[int, ...] = tuple(
    getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name)
)


class Interrupted(KeyboardInterrupt):
    """A render stopped by a signal.

    Parameters
    ----------
    signum : int
        The signal received.
    """

    def __init__(self, signum: int = signal.SIGINT):
        self.signum = int(signum)
        super().__init__(signal.Signals(self.signum).name)

    @property
    def exit_status(self) -> int:
        """``128 + signum``, what a shell reports for a process ended by the signal."""
        return 128 + self.signum


def _raise_interrupted(signum, frame):  # noqa: ARG001 - signal handler signature
    raise Interrupted(signum)


def install_stop_handlers() -> dict:
    """Make SIGINT, SIGTERM and SIGHUP raise :class:`Interrupted`; returns what to restore.

    SIGINT is always taken over (as Ctrl-C always stopped a render); SIGTERM and SIGHUP only
    where they still have their default action, so a host application's own handler and an
    ignored SIGHUP (``nohup``) are left alone. Outside the main thread (where Python cannot
    set handlers) this does nothing.

    Returns
    -------
    dict
        Signal -> previous handler, for :func:`restore_handlers`.
    """
    previous: dict = {}
    if threading.current_thread() is not threading.main_thread():
        return previous
    for signum in STOP_SIGNALS:
        current = signal.getsignal(signum)
        if signum == signal.SIGINT or current is signal.SIG_DFL:
            previous[signum] = current
            signal.signal(signum, _raise_interrupted)
    return previous


def restore_handlers(previous: dict) -> None:
    """Put back the handlers :func:`install_stop_handlers` replaced."""
    for signum, handler in previous.items():
        signal.signal(signum, handler if handler is not None else signal.SIG_DFL)


@contextlib.contextmanager
def stop_signals_interrupt() -> Iterator[None]:
    """Inside the block, SIGINT, SIGTERM and SIGHUP raise :class:`Interrupted`
    (:func:`install_stop_handlers`); the previous handlers come back afterwards."""
    previous = install_stop_handlers()
    try:
        yield
    finally:
        restore_handlers(previous)
