"""Open a page in a real headless Chromium and drive it over the DevTools protocol (tests only).

Needs Debian's ``chromium`` (/usr/bin/chromium) and the ``websocket-client`` package. Every console
message, exception, log entry and network request of the page is recorded.
"""

from __future__ import annotations

import base64
import json
import os
import queue
import shutil
import subprocess
import threading
import time
import urllib.request
from dataclasses import dataclass, field

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--remote-debugging-port=0", "--remote-allow-origins=*", "--window-size=1200,900",
                  "--hide-scrollbars", "--mute-audio"]


def chromium_path() -> str | None:
    for name in ("chromium", "chromium-browser"):
        p = shutil.which(name)
        if p:
            return p
    return None


@dataclass
class PageRun:
    console_errors: list[str] = field(default_factory=list)
    console_warnings: list[str] = field(default_factory=list)
    requests: list[str] = field(default_factory=list)
    screenshot_png: bytes = b""
    values: dict = field(default_factory=dict)


class Browser:
    """A headless Chromium with a fresh profile; use as a context manager."""

    def __init__(self, profile_dir: str, timeout_s: float = 40.0) -> None:
        self.profile_dir = profile_dir
        self.timeout_s = timeout_s
        self.proc: subprocess.Popen | None = None
        self.ws = None
        self._id = 0
        self._events: list[dict] = []

    def __enter__(self) -> "Browser":
        exe = chromium_path()
        self.proc = subprocess.Popen([exe, *CHROMIUM_FLAGS, f"--user-data-dir={self.profile_dir}",
                                      "about:blank"], stdin=subprocess.DEVNULL,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        lines: queue.Queue = queue.Queue()

        def pump():
            for line in self.proc.stderr:
                lines.put(line)

        threading.Thread(target=pump, daemon=True).start()
        deadline = time.monotonic() + self.timeout_s
        port = None
        seen = []
        while port is None:
            left = deadline - time.monotonic()
            if left <= 0:
                raise RuntimeError("chromium did not start:\n" + "".join(seen[-20:]))
            try:
                line = lines.get(timeout=left)
            except queue.Empty:
                continue
            seen.append(line)
            if "DevTools listening on ws://" in line:
                port = int(line.split("ws://", 1)[1].split("/", 1)[0].rsplit(":", 1)[1])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json", timeout=10) as r:
            targets = json.loads(r.read())
        page = next(t for t in targets if t.get("type") == "page")
        import websocket
        self.ws = websocket.create_connection(page["webSocketDebuggerUrl"], timeout=self.timeout_s,
                                              suppress_origin=True)
        return self

    def __exit__(self, *exc) -> None:
        if self.ws is not None:
            try:
                # A clean shutdown, so that no child process still writes to the profile afterwards.
                self.ws.send(json.dumps({"id": self._id + 1, "method": "Browser.close"}))
            except OSError:
                pass
            self.ws.close()
        if self.proc is not None:
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.terminate()
                try:
                    self.proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait(timeout=5)

    def call(self, method: str, **params) -> dict:
        self._id += 1
        my = self._id
        self.ws.send(json.dumps({"id": my, "method": method, "params": params}))
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == my:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            if "method" in msg:
                self._events.append(msg)
        raise TimeoutError(method)

    def wait_event(self, name: str) -> dict:
        for i, ev in enumerate(self._events):
            if ev["method"] == name:
                return self._events.pop(i)
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            msg = json.loads(self.ws.recv())
            if msg.get("method") == name:
                return msg
            if "method" in msg:
                self._events.append(msg)
        raise TimeoutError(name)

    def evaluate(self, expr: str):
        r = self.call("Runtime.evaluate", expression=expr, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expr}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def drag(self, x0: float, y0: float, x1: float, y1: float, steps: int = 8) -> None:
        """A real mouse drag (pressed, moved, released) in viewport CSS pixels."""
        self.call("Input.dispatchMouseEvent", type="mousePressed", x=x0, y=y0, button="left",
                  buttons=1, clickCount=1)
        for i in range(1, steps + 1):
            f = i / steps
            self.call("Input.dispatchMouseEvent", type="mouseMoved", x=x0 + f * (x1 - x0),
                      y=y0 + f * (y1 - y0), button="left", buttons=1)
        self.call("Input.dispatchMouseEvent", type="mouseReleased", x=x1, y=y1, button="left",
                  buttons=0, clickCount=1)

    def open(self, path: str, expressions: dict[str, str], before=None) -> PageRun:
        """Load a file, run ``before(browser)`` if given, evaluate ``expressions`` (name -> JS), take
        a full-page screenshot."""
        for domain in ("Runtime", "Log", "Network", "Page"):
            self.call(f"{domain}.enable")
        self.call("Emulation.setDeviceMetricsOverride", width=1200, height=900, deviceScaleFactor=1,
                  mobile=False)
        url = "file://" + os.path.abspath(path)
        self.call("Page.navigate", url=url)
        self.wait_event("Page.loadEventFired")
        run = PageRun()
        if before is not None:
            run.values.update(before(self) or {})
        run.values.update({k: self.evaluate(js) for k, js in expressions.items()})
        metrics = self.call("Page.getLayoutMetrics")
        size = metrics.get("cssContentSize") or metrics["contentSize"]
        shot = self.call("Page.captureScreenshot", format="png", captureBeyondViewport=True,
                         clip={"x": 0, "y": 0, "width": size["width"], "height": size["height"],
                               "scale": 1})
        run.screenshot_png = base64.b64decode(shot["data"])
        self.evaluate("1")  # flush events that arrived meanwhile
        for ev in self._events:
            m, p = ev["method"], ev.get("params", {})
            if m == "Runtime.exceptionThrown":
                run.console_errors.append(json.dumps(p.get("exceptionDetails", {}))[:500])
            elif m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                run.console_errors.append(json.dumps(p.get("args", []))[:500])
            elif m == "Runtime.consoleAPICalled" and p.get("type") == "warning":
                run.console_warnings.append(json.dumps(p.get("args", []))[:500])
            elif m == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
                run.console_errors.append(p["entry"].get("text", "")[:500])
            elif m == "Log.entryAdded" and p.get("entry", {}).get("level") == "warning":
                run.console_warnings.append(p["entry"].get("text", "")[:500])
            elif m == "Network.requestWillBeSent":
                run.requests.append(p["request"]["url"][:200])
        return run
