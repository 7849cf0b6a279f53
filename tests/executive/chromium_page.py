"""A headless Chromium page driven over the DevTools protocol (websocket-client), for the browser tests.

Debian's /usr/bin/chromium (or $CHROMIUM), launched with the flags that keep it off the network (without them it
hangs on a closed network) and a fresh profile."""
from __future__ import annotations

import base64
import itertools
import json
import os
import shutil
import socket
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

CHROMIUM = os.environ.get("CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-dev-shm-usage", "--remote-allow-origins=*"]


def missing() -> str:
    if not Path(CHROMIUM).exists():
        return f"Chromium not found at {CHROMIUM} (apt-get install -y chromium, or set CHROMIUM)"
    try:
        import websocket  # noqa: F401
    except ImportError:
        return "the Python package websocket-client is missing (pip install '.[test]')"
    return ""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Page:
    """One tab: navigate, evaluate JavaScript, take screenshots."""

    def __init__(self, width: int = 1400, height: int = 900):
        import websocket
        self._profile = tempfile.mkdtemp(prefix="compservo-chromium-")
        port = _free_port()
        self._proc = subprocess.Popen([CHROMIUM, *FLAGS, f"--user-data-dir={self._profile}",
                                       f"--remote-debugging-port={port}", f"--window-size={width},{height}",
                                       "about:blank"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        end = time.monotonic() + 60
        targets = None
        while time.monotonic() < end:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=2) as r:
                    targets = [t for t in json.load(r) if t.get("type") == "page"]
                if targets:
                    break
            except OSError:
                pass
            time.sleep(0.2)
        if not targets:
            self.close()
            raise RuntimeError("Chromium's DevTools did not come up within 60 s")
        self._ws = websocket.create_connection(targets[0]["webSocketDebuggerUrl"], timeout=30)
        self._ids = itertools.count(1)

    def send(self, method: str, **params) -> dict:
        rid = next(self._ids)
        self._ws.send(json.dumps({"id": rid, "method": method, "params": params}))
        while True:
            msg = json.loads(self._ws.recv())
            if msg.get("id") == rid:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def goto(self, url: str) -> None:
        self.send("Page.enable")
        self.send("Page.navigate", url=url)
        self.wait_for("document.readyState === 'complete'")

    def js(self, expression: str):
        r = self.send("Runtime.evaluate", expression=expression, returnByValue=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expression}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def wait_for(self, expression: str, timeout: float = 30.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            value = self.js(expression)
            if value:
                return value
            time.sleep(0.1)
        raise TimeoutError(f"{expression} still false after {timeout} s")

    def statuses(self) -> dict[int, int]:
        return {int(k): int(v) for k, v in self.js(
            "Object.fromEntries([...document.querySelectorAll('g.node')].map(g => [g.dataset.uid, g.dataset.status]))"
        ).items()}

    def slide(self, value: str) -> None:
        """Move the replay's slider to `value` (a JavaScript expression of `s`, the slider) as a person would."""
        self.js(f"(() => {{ const s = document.getElementById('slider'); s.value = {value}; s.oninput(); "
                f"return true; }})()")

    def screenshot(self, path: str | Path) -> Path:
        data = self.send("Page.captureScreenshot", format="png", captureBeyondViewport=True)["data"]
        Path(path).write_bytes(base64.b64decode(data))
        return Path(path)

    def close(self) -> None:
        try:
            self._ws.close()
        except Exception:
            pass
        self._proc.kill()
        self._proc.wait()
        shutil.rmtree(self._profile, ignore_errors=True)
