"""Headless Chromium driven over the DevTools protocol (websocket-client), for the report's browser test.

Chromium is started with no network features (the machine has none beyond the package registries) and
a new empty profile; the page is loaded from disk.  Collected: console errors and uncaught exceptions,
a DOM summary (sections, verdicts, plots and how many points each holds) and PNG screenshots.
"""
from __future__ import annotations

import base64
import json
import shutil
import subprocess
import time
import urllib.request
from pathlib import Path

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-default-apps", "--disable-extensions", "--hide-scrollbars", "--mute-audio"]

#: evaluated in the page: what rendered
DOM_PROBE = """(() => {
  const plots = [...document.querySelectorAll('div.plot')].map(el => ({
    id: el.id, svg: el.querySelectorAll('.main-svg').length,
    // drawn marks: marker and bar points plus the vertices of drawn lines (what a reader sees)
    points: el.querySelectorAll('path.point').length
            + [...el.querySelectorAll('path.js-line')].reduce(
                (n, p) => n + ((p.getAttribute('d') || '').match(/[ML]/g) || []).length, 0),
    height: el.getBoundingClientRect().height}));
  const sections = [...document.querySelectorAll('section')].map(s => ({
    id: s.id, level: s.dataset.level,
    verdict: (s.querySelector('.verdict') || {}).textContent || ''}));
  return JSON.stringify({plots, sections, title: document.title,
                         height: document.documentElement.scrollHeight});
})()"""


def chromium_path() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        p = shutil.which(name)
        if p:
            return p
    return None


class Browser:
    """One headless Chromium with its own profile folder; use as a context manager."""

    def __init__(self, profile_dir: Path, width: int = 1400, height: int = 900, timeout_s: float = 60.0):
        import websocket  # websocket-client

        exe = chromium_path()
        if exe is None:
            raise FileNotFoundError("chromium not found (tools/ensure-system-deps.sh installs it)")
        self.profile = Path(profile_dir)
        self.profile.mkdir(parents=True, exist_ok=True)
        self.width, self.height, self.timeout_s = width, height, timeout_s
        self._timeout_exc = websocket.WebSocketTimeoutException
        self.ws = None
        self.proc = subprocess.Popen([exe, *FLAGS, f"--user-data-dir={self.profile}", "--remote-debugging-port=0",
                                      f"--window-size={width},{height}", "about:blank"],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        port_file = self.profile / "DevToolsActivePort"
        t0 = time.monotonic()
        while not (port_file.is_file() and port_file.read_text().strip()):
            if self.proc.poll() is not None or time.monotonic() - t0 > timeout_s:
                self.close()
                raise RuntimeError(f"chromium did not start: {self.proc.stderr.read().decode(errors='replace')[-2000:]}")
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        targets = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10).read())
        page = next(t for t in targets if t["type"] == "page")
        self.ws = websocket.create_connection(page["webSocketDebuggerUrl"], timeout=timeout_s, suppress_origin=True)
        self._id = 0
        self.events: list[dict] = []
        for m in ("Runtime.enable", "Log.enable", "Page.enable"):
            self.call(m)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        if self.ws is not None:
            self.ws.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()

    def call(self, method: str, **params) -> dict:
        self._id += 1
        my = self._id
        self.ws.send(json.dumps({"id": my, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == my:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            if "method" in msg:
                self.events.append(msg)

    def _pump(self, until, timeout_s: float) -> bool:
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            if until():
                return True
            self.ws.settimeout(0.5)
            try:
                msg = json.loads(self.ws.recv())
                if "method" in msg:
                    self.events.append(msg)
            except self._timeout_exc:  # nothing arrived: poll the condition again
                pass
            finally:
                self.ws.settimeout(self.timeout_s)
        return until()

    def evaluate(self, expr: str):
        r = self.call("Runtime.evaluate", expression=expr, returnByValue=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"evaluate failed: {r['exceptionDetails']}")
        return r["result"].get("value")

    def load(self, path: Path) -> dict:
        """Open a file, wait until every plot rendered (or the timeout), return the DOM probe."""
        self.call("Page.navigate", url=Path(path).resolve().as_uri())
        self._pump(lambda: any(e["method"] == "Page.loadEventFired" for e in self.events), self.timeout_s)

        def rendered():
            n = self.evaluate("[...document.querySelectorAll('div.plot')].filter(e => !e.dataset.rendered).length")
            return n == 0

        self._pump(rendered, self.timeout_s)
        return json.loads(self.evaluate(DOM_PROBE))

    def console_errors(self) -> list[str]:
        out = []
        for e in self.events:
            m, p = e["method"], e.get("params", {})
            if m == "Runtime.exceptionThrown":
                d = p.get("exceptionDetails", {})
                out.append(f"exception: {d.get('text')} {d.get('exception', {}).get('description', '')}")
            elif m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                out.append("console." + p["type"] + ": " + " ".join(str(a.get("value", a.get("description", "")))
                                                                  for a in p.get("args", [])))
            elif m == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
                out.append(f"log: {p['entry'].get('text')} ({p['entry'].get('url', '')})")
        return out

    def screenshot(self, path: Path, full_page: bool = False, max_height: int = 20000) -> Path:
        if full_page:
            h = min(int(self.evaluate("document.documentElement.scrollHeight")), max_height)
            self.call("Emulation.setDeviceMetricsOverride", width=self.width, height=h, deviceScaleFactor=1,
                      mobile=False)
        self.call("Runtime.evaluate", expression="window.scrollTo(0, 0)")
        r = self.call("Page.captureScreenshot", format="png", captureBeyondViewport=full_page)
        if full_page:
            self.call("Emulation.clearDeviceMetricsOverride")
        Path(path).write_bytes(base64.b64decode(r["data"]))
        return Path(path)

    def pdf(self, path: Path) -> Path:
        """Print the page (the print style sheet) to PDF."""
        r = self.call("Page.printToPDF", printBackground=True, preferCSSPageSize=False)
        Path(path).write_bytes(base64.b64decode(r["data"]))
        return Path(path)
