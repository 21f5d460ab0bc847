"""Sockets of the Dobot backend: a request/reply command channel and the feedback reader thread.

Every socket operation has a timeout, failures become typed faults (``RobotConnectionError``,
``RobotTimeout``), and nothing reconnects on its own: a broken link stays broken until the
owner disconnects and connects again.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
import time

from robot_app.backends.base import RobotConnectionError, RobotTimeout
from robot_app.backends.dobot.protocol import (
    Feedback,
    FeedbackFramer,
    ProtocolVersion,
    Reply,
    ReplyFramer,
    error_for_code,
    parse_reply,
)

__all__ = ["CommandChannel", "FeedbackReader", "open_socket"]

log = logging.getLogger(__name__)


def open_socket(host: str, port: int, timeout_s: float, role: str) -> socket.socket:
    """TCP connection to ``host:port`` within ``timeout_s``; Nagle off (ServoJ latency)."""
    try:
        sock = socket.create_connection((host, port), timeout=timeout_s)
    except OSError as exc:
        raise RobotConnectionError(f"cannot connect to the {role} port {host}:{port}: {exc}") from exc
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return sock


def _close(sock: socket.socket) -> None:
    # shutdown() first: it wakes a thread blocked in recv() on this socket, close() alone may not.
    with contextlib.suppress(OSError):
        sock.shutdown(socket.SHUT_RDWR)
    sock.close()


class CommandChannel:
    """One request/reply text connection (dashboard 29999 or V3 motion 30003), thread-safe.

    ``request`` sends a command, reads until its ``;``-terminated reply and raises the typed
    fault for a non-zero ErrorID.  A send error, a closed peer or a reply timeout marks the
    channel broken, because a late reply would otherwise be taken as the answer to the next
    command; later requests then raise RobotConnectionError at once.
    """

    def __init__(self, sock: socket.socket, role: str, reply_timeout_s: float) -> None:
        self._sock = sock
        self.role = role
        self.reply_timeout_s = reply_timeout_s
        self._framer = ReplyFramer()
        self._lock = threading.Lock()
        self._broken: str | None = None

    @property
    def broken(self) -> str | None:
        """Why the channel is unusable, or None while it works."""
        return self._broken

    def request(self, command: str, timeout_s: float | None = None) -> Reply:
        """Send ``command`` and return its reply (ErrorID 0).

        Raises:
            RobotConnectionError: the link is (or just became) broken.
            RobotTimeout: no complete reply within ``timeout_s`` (default ``reply_timeout_s``).
            RobotAlarm / RobotEStop / RobotPowerOff / RobotCommandError: ErrorID != 0.
        """
        reply = self.request_raw(command, timeout_s)
        if not reply.ok:
            raise error_for_code(command, reply.code)
        return reply

    def request_raw(self, command: str, timeout_s: float | None = None) -> Reply:
        """Like :meth:`request` but returns a reply with any ErrorID instead of raising for it."""
        timeout = self.reply_timeout_s if timeout_s is None else timeout_s
        with self._lock:
            if self._broken:
                raise RobotConnectionError(f"{self.role} link is broken ({self._broken}); reconnect")
            deadline = time.monotonic() + timeout
            try:
                self._sock.settimeout(timeout)
                self._sock.sendall(command.encode("ascii"))
                while (text := self._framer.pop()) is None:
                    remaining = deadline - time.monotonic()
                    if remaining <= 0:
                        raise TimeoutError
                    self._sock.settimeout(remaining)
                    data = self._sock.recv(4096)
                    if not data:
                        raise ConnectionResetError("peer closed the connection")
                    self._framer.feed(data)
            except TimeoutError:
                self._broken = f"no reply to {command!r} within {timeout:.3g} s"
                raise RobotTimeout(f"{self.role}: {self._broken}") from None
            except RobotConnectionError as exc:  # ProtocolError from the framer
                self._broken = str(exc)
                raise
            except OSError as exc:
                self._broken = f"{type(exc).__name__}: {exc}"
                raise RobotConnectionError(f"{self.role} link failed during {command!r}: {exc}") from exc
            try:
                reply = parse_reply(text)
            except RobotConnectionError as exc:
                self._broken = str(exc)
                raise
        log.debug("%s %s -> %s", self.role, command, text)
        return reply

    def close(self) -> None:
        self._broken = self._broken or "closed"
        _close(self._sock)


class FeedbackReader:
    """Reads the 1440-byte feedback stream in a thread and keeps the latest valid packet.

    Received bytes go through a :class:`FeedbackFramer`: only packets that pass every check
    (length, TestValue, no spliced header, robot mode, finite values, monotonic time stamp) are
    published, under a condition variable; bad stretches are dropped and counted while the
    framer resynchronises.  A closed stream, or ``timeout_s`` without a valid packet, ends the
    thread; every later access raises that fault as RobotConnectionError.
    """

    def __init__(self, sock: socket.socket, protocol: ProtocolVersion, timeout_s: float) -> None:
        self._sock = sock
        self._framer = FeedbackFramer(protocol)
        self.timeout_s = timeout_s
        self._cond = threading.Condition()
        self._latest: Feedback | None = None
        self._received_at = 0.0
        self._count = 0
        self._error: RobotConnectionError | None = None
        self._stopping = False
        self._thread = threading.Thread(target=self._run, name="dobot-feedback", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        self._sock.settimeout(self.timeout_s)
        last_valid = time.monotonic()
        try:
            while True:
                try:
                    data = self._sock.recv(65536)
                except TimeoutError:
                    data = None
                if data == b"":
                    raise ConnectionResetError("the controller closed the feedback connection")
                packets = self._framer.feed(data) if data else []
                now = time.monotonic()
                if packets:
                    last_valid = now
                    with self._cond:
                        self._latest = packets[-1]
                        self._received_at = now
                        self._count += len(packets)
                        self._cond.notify_all()
                elif now - last_valid > self.timeout_s:
                    raise TimeoutError(f"no valid feedback packet for {self.timeout_s:.3g} s{self._rejects()}")
        except OSError as exc:
            with self._cond:
                if not self._stopping:
                    log.warning("feedback stream lost: %s", exc)
                self._error = RobotConnectionError(f"feedback stream lost: {exc}")
                self._cond.notify_all()

    def _rejects(self) -> str:
        rejected = self._framer.rejected
        return f", {rejected} rejected (last: {self._framer.last_reject})" if rejected else ""

    @property
    def stats(self) -> tuple[int, int]:
        """(valid packets published, packets or stretches rejected) since the reader started."""
        with self._cond:
            return self._count, self._framer.rejected

    def _checked_latest(self) -> Feedback:
        # Caller holds self._cond.
        if self._error is not None:
            raise self._error
        if self._latest is None:
            raise RobotConnectionError("no feedback packet received yet")
        age_s = time.monotonic() - self._received_at
        if age_s > self.timeout_s:
            raise RobotConnectionError(f"feedback stream lost: no valid packet for {age_s:.3f} s{self._rejects()}")
        return self._latest

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def latest(self) -> Feedback:
        """The newest packet; raises RobotConnectionError if the feed died, is stale or never started."""
        with self._cond:
            return self._checked_latest()

    def wait_next(self, timeout_s: float) -> Feedback:
        """Block for a packet newer than the current one (at most ``timeout_s``)."""
        with self._cond:
            count = self._count
            deadline = time.monotonic() + timeout_s
            while self._count == count:
                if self._error is not None:
                    raise self._error
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise RobotConnectionError(f"no feedback packet within {timeout_s:.3g} s")
                self._cond.wait(remaining)
            return self._checked_latest()

    def stop(self, join_timeout_s: float = 2.0) -> None:
        with self._cond:
            self._stopping = True
        _close(self._sock)
        if self._thread.is_alive():
            self._thread.join(join_timeout_s)
