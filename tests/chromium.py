"""Render local HTML pages in headless Chromium (Debian's ``chromium``) and inspect them.

Shared by the browser and report tests. Chromium is started with a fresh profile and a
DevTools port on 127.0.0.1 (the port is read from ``DevToolsActivePort``, so parallel test runs
never collide), and driven over the DevTools protocol with the ``websockets`` client:

* console errors, uncaught exceptions, failed loads and log-level errors are collected;
* every request's URL is recorded, so a test can check that a page fetched nothing from the
  network;
* :meth:`Page.overflowing` lists elements that stick out of the window (an element inside a
  horizontally scrollable or clipping box that itself fits is not counted: it scrolls inside it);
* :meth:`Page.screenshot` returns a PNG and :func:`is_blank` checks it shows something.

Without Chromium the browser tests skip, with the install command as the reason (the README's
test command must pass on a machine that only followed the README); under
``FAILBENCH_REQUIRE_BROWSER=1`` (set by ``.ci/run``, which installs it) a missing Chromium fails
them instead, so CI never skips them. Mark a browser test ``@pytest.mark.browser``: tests/conftest.py
skips it before its fixtures are built; :func:`chromium_binary` applies the same rule inside a test.
"""

from __future__ import annotations

import base64
import io
import json
import os
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

import PIL.Image
import pytest
from websockets.sync.client import connect

FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-dev-shm-usage",
    "--remote-debugging-address=127.0.0.1",
    "--remote-debugging-port=0",
)

# Elements that stick out of the window, unless a scrolling/clipping ancestor that fits holds them.
_OVERFLOW_JS = r"""
(function () {
  var W = document.documentElement.clientWidth, out = [];
  function clipped(el) {
    for (var p = el.parentElement; p; p = p.parentElement) {
      var s = getComputedStyle(p).overflowX;
      if (s === 'auto' || s === 'scroll' || s === 'hidden' || s === 'clip') {
        var r = p.getBoundingClientRect();
        return r.left >= -1 && r.right <= W + 1;
      }
    }
    return false;
  }
  var all = document.body.getElementsByTagName('*');
  for (var i = 0; i < all.length; i++) {
    var el = all[i], r = el.getBoundingClientRect();
    if (r.width === 0 && r.height === 0) continue;
    if ((r.right > W + 1 || r.left < -1) && !clipped(el)) {
      out.push(el.tagName.toLowerCase() + (el.className ? '.' + el.className : '') +
               ' [' + Math.round(r.left) + ', ' + Math.round(r.right) + ']');
    }
  }
  if (document.documentElement.scrollWidth > W + 1) {
    out.push('document scrollWidth ' + document.documentElement.scrollWidth + ' > ' + W);
  }
  return out;
})()
"""


MISSING = "chromium is not installed: apt-get install -y chromium (.ci/run installs it)"


def find_chromium() -> str | None:
    """Chromium's path, or None."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


def browser_required() -> bool:
    """Whether a missing Chromium fails the browser tests (``FAILBENCH_REQUIRE_BROWSER=1``)."""
    return os.environ.get("FAILBENCH_REQUIRE_BROWSER") == "1"


def chromium_binary() -> str:
    """Chromium's path; skips the calling test when it is missing, fails under
    ``FAILBENCH_REQUIRE_BROWSER=1``."""
    found = find_chromium()
    if not found:
        if browser_required():
            raise AssertionError(f"{MISSING}; FAILBENCH_REQUIRE_BROWSER=1 makes this a failure")
        pytest.skip(MISSING)
    return found


class Page:
    """One browser tab over the DevTools protocol."""

    def __init__(self, ws_url: str, width: int, height: int):
        self.ws = connect(ws_url, max_size=None, open_timeout=30)
        self._id = 0
        self.errors: list[str] = []
        self.requests: list[str] = []
        for method in ("Runtime.enable", "Log.enable", "Page.enable", "Network.enable"):
            self.call(method)
        self.call(
            "Emulation.setDeviceMetricsOverride",
            width=width,
            height=height,
            deviceScaleFactor=1,
            mobile=False,
        )

    def _event(self, msg: dict[str, Any]) -> None:
        method, p = msg.get("method"), msg.get("params", {})
        if method == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            self.errors.append(
                "console: " + " ".join(str(a.get("value", a.get("description"))) for a in p["args"])
            )
        elif method == "Runtime.exceptionThrown":
            d = p["exceptionDetails"]
            self.errors.append(
                f"exception: {d.get('exception', {}).get('description') or d.get('text')}"
            )
        elif method == "Log.entryAdded" and p["entry"].get("level") == "error":
            self.errors.append(f"log: {p['entry'].get('text')} {p['entry'].get('url', '')}")
        elif method == "Network.loadingFailed":
            self.errors.append(f"load failed: {p.get('errorText')} ({p.get('requestId')})")
        elif method == "Network.requestWillBeSent":
            self.requests.append(p["request"]["url"])

    def call(self, method: str, timeout: float = 60, **params: Any) -> dict[str, Any]:
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        deadline = time.monotonic() + timeout
        while True:
            msg = json.loads(self.ws.recv(timeout=max(0.1, deadline - time.monotonic())))
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self._event(msg)

    def wait_for(self, event: str, timeout: float = 60) -> None:
        deadline = time.monotonic() + timeout
        while True:
            msg = json.loads(self.ws.recv(timeout=max(0.1, deadline - time.monotonic())))
            self._event(msg)
            if msg.get("method") == event:
                return

    def open(self, path: Path) -> None:
        self.errors.clear()
        self.requests.clear()
        self.call("Page.navigate", url=Path(path).resolve().as_uri())
        self.wait_for("Page.loadEventFired")
        # Let lazy images near the viewport and the page's script settle.
        self.evaluate("new Promise(r => setTimeout(r, 300))", await_promise=True)

    def evaluate(self, expression: str, await_promise: bool = False) -> Any:
        res = self.call(
            "Runtime.evaluate",
            expression=expression,
            returnByValue=True,
            awaitPromise=await_promise,
        )
        if "exceptionDetails" in res:
            raise RuntimeError(f"page script failed: {res['exceptionDetails']}")
        return res.get("result", {}).get("value")

    def overflowing(self) -> list[str]:
        return self.evaluate(_OVERFLOW_JS)

    def screenshot(self, full_page: bool = False) -> bytes:
        params: dict[str, Any] = {"format": "png"}
        if full_page:
            params["captureBeyondViewport"] = True
        return base64.b64decode(self.call("Page.captureScreenshot", **params)["data"])

    def close(self) -> None:
        self.ws.close()


class Chromium:
    """A headless Chromium with a fresh profile; ``with Chromium() as c: page = c.page()``."""

    def __init__(self) -> None:
        self.profile = tempfile.TemporaryDirectory(prefix="chromium-profile-")
        self.proc = subprocess.Popen(
            [chromium_binary(), *FLAGS, f"--user-data-dir={self.profile.name}", "about:blank"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        port_file = Path(self.profile.name) / "DevToolsActivePort"
        deadline = time.monotonic() + 60
        while not (port_file.is_file() and port_file.read_text().strip()):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.close()
                raise AssertionError("chromium did not start (no DevToolsActivePort)")
            time.sleep(0.1)
        self.port = int(port_file.read_text().split()[0])

    def _targets(self) -> list[dict[str, Any]]:
        with urllib.request.urlopen(f"http://127.0.0.1:{self.port}/json/list", timeout=10) as r:
            return json.load(r)

    def page(self, width: int = 1024, height: int = 768) -> Page:
        deadline = time.monotonic() + 30
        while True:
            pages = [t for t in self._targets() if t.get("type") == "page"]
            if pages:
                return Page(pages[0]["webSocketDebuggerUrl"], width, height)
            if time.monotonic() > deadline:
                raise AssertionError("chromium has no page target")
            time.sleep(0.1)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.profile.cleanup()

    def __enter__(self) -> Chromium:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def is_blank(png: bytes) -> bool:
    """Whether a screenshot is one flat colour (nothing rendered)."""
    image = PIL.Image.open(io.BytesIO(png)).convert("L")
    lo, hi = image.getextrema()
    return hi - lo < 16


def local_only(urls: list[str]) -> list[str]:
    """The requested URLs that are not local files or inline data."""
    return [u for u in urls if not u.startswith(("file://", "data:", "about:"))]
