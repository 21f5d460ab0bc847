"""Headless Chromium driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``): no
extra Python package, no network port.

``Browser.open(url)`` loads a page, waits until every plot in view has rendered, and returns what the
page logged as errors (console errors, uncaught exceptions, failed loads) and a PNG screenshot.

Also a small command for the README's screenshot::

    python -m tests.browser runs/<time>/report.html docs/report.png --height 1400
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import fcntl
import json
import os
import select
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Browser", "BrowserError", "PageResult", "find_chromium"]

# Wait until no plot in view is still loading (data-state set by estimator.html_report's runtime).
_PLOTS_SETTLED = """
(() => {
  const inView = Array.from(document.querySelectorAll('div.plot')).filter(d => {
    const r = d.getBoundingClientRect(); return r.bottom > 0 && r.top < window.innerHeight; });
  return JSON.stringify({settled: inView.every(d => ['rendered', 'error'].includes(d.dataset.state)),
                         states: inView.map(d => d.dataset.state || 'waiting')});
})()
"""


class BrowserError(RuntimeError):
    """Chromium did not start, answer or load the page in time."""


def find_chromium() -> str | None:
    """The Chromium executable (Debian's ``chromium``), or None."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


@dataclass
class PageResult:
    """What loading a page gave: error messages, the plots' final states, the screenshot (PNG bytes)."""

    errors: list[str]
    plot_states: list[str]
    screenshot_png: bytes
    evaluate: dict = field(default_factory=dict)


class Browser:
    """One headless Chromium; use as a context manager.  Every wait has a timeout [s]."""

    def __init__(self, width: int = 1280, height: int = 1600, timeout_s: float = 90.0) -> None:
        exe = find_chromium()
        if exe is None:
            raise BrowserError("chromium not found")
        self.width, self.height, self.timeout_s = width, height, timeout_s
        self._profile = tempfile.mkdtemp(prefix="crossgrasp-chromium-")
        cmd_r, self._cmd_w = os.pipe()
        self._resp_r, resp_w = os.pipe()

        def child_fds() -> None:  # runs in the child: the protocol expects fds 3 (in) and 4 (out)
            a, b = fcntl.fcntl(cmd_r, fcntl.F_DUPFD, 10), fcntl.fcntl(resp_w, fcntl.F_DUPFD, 10)
            os.dup2(a, 3)
            os.dup2(b, 4)

        args = [exe, "--headless=new", "--remote-debugging-pipe", f"--user-data-dir={self._profile}",
                "--no-first-run", "--no-default-browser-check", "--disable-extensions", "--mute-audio",
                "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--hide-scrollbars",
                f"--window-size={width},{height}", "about:blank"]
        if os.geteuid() == 0:
            args.insert(1, "--no-sandbox")  # Chromium refuses to run as root with its sandbox
        self._proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL, pass_fds=(3, 4), preexec_fn=child_fds)
        os.close(cmd_r)
        os.close(resp_w)
        self._buffer = b""
        self._next_id = 0
        self._events: list[dict] = []

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- protocol -------------------------------------------------------------------------------
    def _read_message(self, deadline: float) -> dict:
        while b"\0" not in self._buffer:
            left = deadline - time.monotonic()
            if left <= 0:
                raise BrowserError("chromium did not answer in time")
            ready, _, _ = select.select([self._resp_r], [], [], left)
            if ready:
                chunk = os.read(self._resp_r, 1 << 20)
                if not chunk:
                    raise BrowserError(f"chromium closed the pipe (exit code {self._proc.poll()})")
                self._buffer += chunk
        raw, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(raw)

    def send(self, method: str, params: dict | None = None, session: str | None = None) -> dict:
        """One command; returns its result (events that arrive meanwhile are kept)."""
        self._next_id += 1
        message = {"id": self._next_id, "method": method, "params": params or {}}
        if session is not None:
            message["sessionId"] = session
        os.write(self._cmd_w, json.dumps(message).encode() + b"\0")
        deadline = time.monotonic() + self.timeout_s
        while True:
            reply = self._read_message(deadline)
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise BrowserError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            self._events.append(reply)

    def _wait_event(self, method: str, deadline: float) -> dict:
        while True:
            for i, e in enumerate(self._events):
                if e.get("method") == method:
                    return self._events.pop(i)
            self._events.append(self._read_message(deadline))

    # -- pages -----------------------------------------------------------------------------------
    def open(self, url: str, *, settle_s: float = 0.5, evaluate: dict[str, str] | None = None) -> PageResult:
        """Load ``url`` in a new tab, wait for the load and for the plots in view, screenshot it.

        ``evaluate`` maps names to JS expressions returning JSON-able values, evaluated after the wait.
        """
        target = self.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = self.send("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        self._events.clear()
        for domain in ("Runtime", "Log", "Page"):
            self.send(f"{domain}.enable", session=session)
        self.send("Emulation.setDeviceMetricsOverride", {"width": self.width, "height": self.height,
                                                          "deviceScaleFactor": 1, "mobile": False}, session)
        deadline = time.monotonic() + self.timeout_s
        self.send("Page.navigate", {"url": url}, session)
        self._wait_event("Page.loadEventFired", deadline)
        states: list[str] = []
        while True:
            answer = self.send("Runtime.evaluate", {"expression": _PLOTS_SETTLED, "returnByValue": True}, session)
            status = json.loads(answer["result"]["value"])
            states = status["states"]
            if status["settled"]:
                break
            if time.monotonic() > deadline:
                raise BrowserError(f"plots did not render in {self.timeout_s} s: {states}")
            time.sleep(0.25)
        time.sleep(settle_s)  # one more frame for WebGL to present
        values = {name: self.send("Runtime.evaluate", {"expression": js, "returnByValue": True}, session)
                  ["result"].get("value") for name, js in (evaluate or {}).items()}
        png = base64.b64decode(self.send("Page.captureScreenshot", {"format": "png"}, session)["data"])
        # Drain what arrived without waiting for it.
        while select.select([self._resp_r], [], [], 0.0)[0] or b"\0" in self._buffer:
            self._events.append(self._read_message(time.monotonic() + 1.0))
        errors = [_describe(e) for e in self._events if _is_error(e)]
        self.send("Target.closeTarget", {"targetId": target})
        return PageResult(errors, states, png, values)

    def close(self) -> None:
        if self._proc.poll() is None:
            with contextlib.suppress(BrowserError, OSError):
                self.send("Browser.close")
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait(timeout=10)
        for fd in (self._cmd_w, self._resp_r):
            with contextlib.suppress(OSError):
                os.close(fd)
        shutil.rmtree(self._profile, ignore_errors=True)


def _is_error(event: dict) -> bool:
    method, params = event.get("method"), event.get("params", {})
    if method == "Runtime.exceptionThrown":
        return True
    if method == "Runtime.consoleAPICalled":
        return params.get("type") in ("error", "assert")
    if method == "Log.entryAdded":
        return params.get("entry", {}).get("level") == "error"
    return False


def _describe(event: dict) -> str:
    params = event.get("params", {})
    if event["method"] == "Runtime.exceptionThrown":
        d = params.get("exceptionDetails", {})
        return f"uncaught: {d.get('exception', {}).get('description') or d.get('text')}"
    if event["method"] == "Runtime.consoleAPICalled":
        return "console.error: " + " ".join(str(a.get("value", a.get("description", ""))) for a in params["args"])
    entry = params["entry"]
    return f"log {entry.get('source')}: {entry.get('text')} {entry.get('url', '')}".strip()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Screenshot an HTML file in headless Chromium (PNG).")
    parser.add_argument("page", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=1400)
    args = parser.parse_args(argv)
    with Browser(args.width, args.height) as browser:
        result = browser.open(args.page.resolve().as_uri())
    args.out.write_bytes(result.screenshot_png)
    for error in result.errors:
        print(error)
    return 1 if result.errors else 0


if __name__ == "__main__":
    raise SystemExit(main())
