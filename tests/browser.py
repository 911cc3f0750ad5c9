"""Open a page in a real headless Chromium and report what happened: console errors, uncaught
exceptions, every network request, the plots drawn, a screenshot.

Chromium is driven over its DevTools protocol on a pipe (``--remote-debugging-pipe``: JSON messages
ended by NUL on file descriptors 3 and 4), so no driver package is needed. :func:`find_browser`
returns None where no Chromium is installed; the tests then skip, saying so.
"""

import base64
import json
import os
import select
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome-headless-shell")


def find_browser():
    """Path of a Chromium-family browser on PATH (or ``VANPOS_BROWSER``), else None."""
    given = os.environ.get("VANPOS_BROWSER")
    if given:
        return given
    return next((p for p in map(shutil.which, BROWSERS) if p), None)


@dataclass
class PageLoad:
    """What loading a page did."""

    errors: list = field(default_factory=list)
    """Console errors, uncaught exceptions and log entries of level error, as text."""
    requests: list = field(default_factory=list)
    """URL of every request the page made (the page itself included)."""
    plots: dict = field(default_factory=dict)
    """What the page's script reported: ``state`` (body's data-plots), ``figures`` (plot divs) and
    ``drawn`` (those holding at least one drawn trace)."""
    screenshot: bytes = b""
    """PNG of the window (1400 x 1000) as the page opened."""
    figure_shots: list = field(default_factory=list)
    """PNG of each plot, in page order (with ``figures=True``)."""


class _Pipe:
    def __init__(self, browser, user_dir):
        to_child_r, self.to_child = os.pipe()
        self.from_child, from_child_w = os.pipe()
        args = [browser, "--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run",
                "--no-default-browser-check", "--disable-extensions", "--disable-background-networking",
                "--remote-debugging-pipe", f"--user-data-dir={user_dir}", "--window-size=1400,1000", "about:blank"]
        devnull = os.open(os.devnull, os.O_RDWR)
        self.pid = os.posix_spawn(browser, args, os.environ, file_actions=[
            (os.POSIX_SPAWN_DUP2, to_child_r, 3), (os.POSIX_SPAWN_DUP2, from_child_w, 4),
            (os.POSIX_SPAWN_DUP2, devnull, 1), (os.POSIX_SPAWN_DUP2, devnull, 2)])
        for fd in (to_child_r, from_child_w, devnull):
            os.close(fd)
        self.buffer = b""
        self.next_id = 0
        self.events = []

    def send(self, method, params=None, session=None):
        self.next_id += 1
        message = {"id": self.next_id, "method": method, "params": params or {}}
        if session:
            message["sessionId"] = session
        os.write(self.to_child, json.dumps(message).encode() + b"\0")
        return self.next_id

    def receive(self, deadline):
        """The next message, or None at the deadline."""
        while b"\0" not in self.buffer:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self.from_child], [], [], left)[0]:
                return None
            chunk = os.read(self.from_child, 1 << 20)
            if not chunk:
                raise RuntimeError("the browser closed its pipe")
            self.buffer += chunk
        raw, self.buffer = self.buffer.split(b"\0", 1)
        return json.loads(raw)

    def call(self, method, params=None, session=None, timeout=30.0):
        """Send a command and wait for its answer; events meanwhile are kept in ``events``."""
        wanted = self.send(method, params, session)
        deadline = time.monotonic() + timeout
        while True:
            message = self.receive(deadline)
            if message is None:
                raise TimeoutError(f"no answer to {method} in {timeout} s")
            if message.get("id") == wanted:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message.get("result", {})
            self.events.append(message)

    def close(self):
        try:
            self.send("Browser.close")
        except OSError:
            pass
        for _ in range(50):
            pid, _status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                break
            time.sleep(0.1)
        else:
            os.kill(self.pid, 9)
            os.waitpid(self.pid, 0)
        os.close(self.to_child)
        os.close(self.from_child)


def _event_errors(events):
    errors = []
    for e in events:
        method, p = e.get("method"), e.get("params", {})
        if method == "Runtime.exceptionThrown":
            d = p.get("exceptionDetails", {})
            errors.append("uncaught: " + (d.get("exception", {}).get("description") or d.get("text", "")))
        elif method == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            errors.append("console.error: " + " ".join(str(a.get("value", a.get("description", "")))
                                                       for a in p.get("args", [])))
        elif method == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
            errors.append("log: " + p["entry"].get("text", ""))
    return errors


PLOT_STATE = """(() => {
  const divs = Array.from(document.querySelectorAll('div.plot'));
  const drawn = divs.filter(d => d.querySelector('.main-svg') &&
      d.querySelectorAll('.scatterlayer .trace, .barlayer .trace').length > 0);
  return JSON.stringify({state: document.body.dataset.plots || null, figures: divs.length, drawn: drawn.length});
})()"""


FIGURE_BOXES = """JSON.stringify(Array.from(document.querySelectorAll('div.plot')).map(d => {
  const r = d.getBoundingClientRect();
  return [r.left + window.scrollX, r.top + window.scrollY, r.width, r.height];
}))"""


def load(path, browser, timeout=90.0, figures=False):
    """Open the file ``path`` in ``browser``; wait until its plots are drawn (or failed) or ``timeout``;
    with ``figures`` also take a screenshot of every plot."""
    url = Path(path).resolve().as_uri()
    with tempfile.TemporaryDirectory(prefix="vanpos-browser-") as user_dir:
        pipe = _Pipe(browser, user_dir)
        try:
            targets = pipe.call("Target.getTargets")["targetInfos"]
            target = next(t["targetId"] for t in targets if t["type"] == "page")
            session = pipe.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
            for domain in ("Runtime", "Log", "Page", "Network"):
                pipe.call(f"{domain}.enable", session=session)
            pipe.events.clear()  # about:blank's
            pipe.call("Page.navigate", {"url": url}, session=session)
            deadline = time.monotonic() + timeout
            plots = {}
            while time.monotonic() < deadline:
                value = pipe.call("Runtime.evaluate", {"expression": PLOT_STATE, "returnByValue": True},
                                  session=session)["result"].get("value")
                plots = json.loads(value) if value else {}
                if plots.get("state") in ("drawn", "failed"):
                    break
                time.sleep(0.25)
            shot = pipe.call("Page.captureScreenshot", {"format": "png", "captureBeyondViewport": False},
                             session=session)["data"]
            shots = []
            if figures:
                boxes = json.loads(pipe.call("Runtime.evaluate", {"expression": FIGURE_BOXES, "returnByValue": True},
                                             session=session)["result"]["value"])
                for x, y, w, h in boxes:
                    clip = {"x": x, "y": y, "width": w, "height": h, "scale": 1}
                    shots.append(base64.b64decode(pipe.call("Page.captureScreenshot", {
                        "format": "png", "clip": clip, "captureBeyondViewport": True}, session=session)["data"]))
            events = pipe.events
            result = PageLoad(errors=_event_errors(events),
                              requests=[e["params"]["request"]["url"] for e in events
                                        if e.get("method") == "Network.requestWillBeSent"],
                              plots=plots, screenshot=base64.b64decode(shot), figure_shots=shots)
        finally:
            pipe.close()
    return result
