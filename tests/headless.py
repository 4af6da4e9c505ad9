"""Open a local HTML file in headless Chromium (Debian's chromium-headless-shell, installed by scripts/setup.sh)
over the DevTools protocol, and report what a person opening it would see: console errors, uncaught
exceptions, every network request, and a screenshot.

    with Browser(tmp) as b:
        page = b.open(path, settle_s=2.0)      # Page(errors, requests, screenshot_png, evaluate)

The browser binds its DevTools port to 127.0.0.1 only, runs with a throw-away profile, and is killed on exit.
WebGL runs on SwiftShader (software), as on a machine without a GPU.
"""

from __future__ import annotations

import base64
import itertools
import json
import os
import shutil
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

CHROMIUM = ("chromium-headless-shell", "chromium")
LOCAL_SCHEMES = ("file:", "data:", "blob:", "about:", "chrome:", "devtools:")


def chromium() -> str:
    for name in CHROMIUM:
        found = shutil.which(name) or next((str(p) for p in [Path("/usr/bin") / name] if p.is_file()), None)
        if found:
            return found
    raise AssertionError("no headless Chromium: scripts/setup.sh installs the Debian package "
                         "chromium-headless-shell (as root; else `sudo apt-get install chromium-headless-shell`)")


@dataclass
class Page:
    errors: list[str] = field(default_factory=list)      # console errors and uncaught exceptions
    requests: list[str] = field(default_factory=list)    # every URL the page asked for
    screenshot_png: bytes = b""
    values: dict = field(default_factory=dict)           # results of the `checks` expressions

    @property
    def remote_requests(self) -> list[str]:
        return [u for u in self.requests if not u.startswith(LOCAL_SCHEMES)]


class Browser:
    def __init__(self, workdir: Path, timeout_s: float = 60.0) -> None:
        self.workdir, self.timeout_s = Path(workdir), timeout_s
        self._ids = itertools.count(1)

    def __enter__(self) -> "Browser":
        profile = self.workdir / "chromium-profile"
        profile.mkdir(parents=True, exist_ok=True)
        self.proc = subprocess.Popen(
            [chromium(), "--headless", "--no-sandbox", "--remote-debugging-address=127.0.0.1",
             "--remote-debugging-port=0", f"--user-data-dir={profile}", "--no-first-run",
             "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-background-networking",
             "--disable-component-update", "--window-size=1200,900", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=(self.workdir / "chromium.log").open("wb"), start_new_session=True)
        active = profile / "DevToolsActivePort"
        t0 = time.time()
        while not (active.is_file() and len(active.read_text().split()) >= 2):
            if self.proc.poll() is not None or time.time() - t0 > self.timeout_s:
                raise AssertionError(f"Chromium did not start: {(self.workdir / 'chromium.log').read_text()[-2000:]}")
            time.sleep(0.1)
        self.port = int(active.read_text().split()[0])
        return self

    def __exit__(self, *exc) -> None:
        try:   # the whole session: Chromium's zygote, renderer and GPU processes outlive the main one
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait(timeout=30)
        time.sleep(0.5)     # the re-parented children take a moment to die

    def open(self, path: Path, checks: dict[str, str] | None = None, settle_s: float = 2.0) -> Page:
        """Load `path` in a new tab, wait for its load event and `settle_s` more, evaluate each JavaScript
        expression of `checks` ({name: expression}) and take a screenshot."""
        import httpx
        from websockets.sync.client import connect

        target = httpx.put(f"http://127.0.0.1:{self.port}/json/new?about:blank", timeout=10).json()
        page = Page()
        with connect(target["webSocketDebuggerUrl"], max_size=None, open_timeout=self.timeout_s) as ws:
            def send(method: str, params: dict | None = None) -> dict:
                i = next(self._ids)
                ws.send(json.dumps({"id": i, "method": method, "params": params or {}}))
                while True:
                    msg = json.loads(ws.recv(timeout=self.timeout_s))
                    if msg.get("id") == i:
                        if "error" in msg:
                            raise AssertionError(f"DevTools {method}: {msg['error']}")
                        return msg.get("result", {})
                    record(msg)

            def record(msg: dict) -> None:
                method, p = msg.get("method"), msg.get("params", {})
                if method == "Network.requestWillBeSent":
                    page.requests.append(p["request"]["url"])
                elif method == "Runtime.exceptionThrown":
                    d = p["exceptionDetails"]
                    page.errors.append(f"exception: {d.get('exception', {}).get('description') or d.get('text')}")
                elif method == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                    page.errors.append("console: " + " ".join(str(a.get("value", a.get("description")))
                                                              for a in p.get("args", [])))
                elif method == "Log.entryAdded" and p["entry"].get("level") == "error":
                    page.errors.append(f"log: {p['entry'].get('text')} {p['entry'].get('url', '')}")
                elif method == "Page.loadEventFired":
                    page.values["_loaded"] = True

            for domain in ("Page", "Runtime", "Network", "Log"):
                send(f"{domain}.enable")
            send("Page.navigate", {"url": Path(path).resolve().as_uri()})
            t0 = time.time()
            while not page.values.get("_loaded"):
                if time.time() - t0 > self.timeout_s:
                    raise AssertionError(f"{path}: no load event in {self.timeout_s:.0f} s")
                record(json.loads(ws.recv(timeout=self.timeout_s)))
            end = time.time() + settle_s
            while (left := end - time.time()) > 0:       # late console errors and requests
                try:
                    record(json.loads(ws.recv(timeout=left)))
                except TimeoutError:
                    break
            for name, expr in (checks or {}).items():
                r = send("Runtime.evaluate", {"expression": expr, "returnByValue": True})
                page.values[name] = r.get("result", {}).get("value")
            shot = send("Page.captureScreenshot", {"format": "png"})
            page.screenshot_png = base64.b64decode(shot["data"])
        return page
