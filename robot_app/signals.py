"""Operator stops by signal: SIGINT (Ctrl-C), SIGTERM (``kill``, systemd, ``docker stop``), SIGHUP.

Inside ``with stop_on_signals():`` the first of these signals raises :class:`OperatorStop` in the
main thread wherever it is (a motion, a camera read, a sleep), so the caller's stop path runs:
motion stopped, the reason logged, the summary and report written.  Once that path has begun it
calls :func:`hold`; from then on (and after the first signal) further signals are logged and
ignored, so a second Ctrl-C or a repeated ``kill`` cannot cut the stop short.  The CLIs exit with
``128 + signal number`` (130 for SIGINT, 143 for SIGTERM, 129 for SIGHUP), the shell's convention.

Example:
    >>> with stop_on_signals():                       # doctest: +SKIP
    ...     try:
    ...         robot.execute(trajectory)
    ...     except OperatorStop as stop:
    ...         hold(); robot.stop(); print(stop.signal_name)
"""

from __future__ import annotations

import contextlib
import logging
import signal
from collections.abc import Iterator

__all__ = ["STOP_SIGNALS", "OperatorStop", "hold", "stop_on_signals"]

log = logging.getLogger(__name__)

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class OperatorStop(BaseException):
    """The operator stopped the run with a signal.

    A BaseException, like KeyboardInterrupt: an ``except Exception`` in device or estimator code
    must not swallow it.  ``exit_code`` is ``128 + signum``.
    """

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        self.signal_name = signal.Signals(signum).name
        super().__init__(f"operator stop ({self.signal_name})")

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


class _Handler:
    """The handler of one ``stop_on_signals`` block: raises once, then only logs."""

    def __init__(self) -> None:
        self.received: int | None = None
        self.armed = True

    def __call__(self, signum: int, frame: object) -> None:
        name = signal.Signals(signum).name
        if self.received is not None or not self.armed:
            log.warning("%s received while the run is stopping: ignored (the stop completes first)", name)
            return
        self.received = signum
        raise OperatorStop(signum)


_ACTIVE: list[_Handler] = []


def hold() -> None:
    """The stop path has begun: from now on signals are logged and ignored (no-op outside ``stop_on_signals``)."""
    for handler in _ACTIVE:
        handler.armed = False


@contextlib.contextmanager
def stop_on_signals(signals: tuple[signal.Signals, ...] = STOP_SIGNALS) -> Iterator[None]:
    """Turn ``signals`` into :class:`OperatorStop` in the main thread; the previous handlers come back after.

    Raises:
        ValueError: not called from the main thread (Python delivers signals there only).
    """
    handler = _Handler()
    previous = {s: signal.signal(s, handler) for s in signals}
    _ACTIVE.append(handler)
    try:
        yield
    finally:
        _ACTIVE.remove(handler)
        for s, h in previous.items():
            signal.signal(s, h)
