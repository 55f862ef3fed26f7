"""Browser check of the rerun viewer on the tracking page of the built book.

The page is served from ``book/_build/html`` by a local HTTP server (127.0.0.1,
a free port) and opened in Debian's headless ``chromium``, driven through the
DevTools protocol over a pipe (``--remote-debugging-pipe``: no extra package).
The test presses the page's button and then checks that

* the viewer's WebAssembly and the recording were fetched from the book's own
  files (the server's log), and nothing from elsewhere (every host name but
  this machine's is unresolvable);
* the viewer drew the recording: a screenshot of the viewer's area holds the
  colours that the recording gives its series (``tpf.record.SERIES``), which no
  other part of the viewer uses.

The screenshot is kept in the build, ``_static/rerun/viewer-screenshot.png``.
Opened from ``file://``, the page must say how to serve it. Rendering is
software (SwiftShader), so the viewer takes tens of seconds to appear.
"""

from __future__ import annotations

import base64
import functools
import http.server
import io
import json
import os
import queue
import shutil
import subprocess
import threading
import time
from pathlib import Path

import pytest

from tpf.record import SERIES

ROOT = Path(__file__).resolve().parents[2]
HTML = Path(os.environ.get("TPF_BOOK_HTML", ROOT / "book" / "_build" / "html"))  # a build elsewhere, if set
PAGE = "06_tracking.html"
STATIC = HTML / "_static" / "rerun"
SCREENSHOT = STATIC / "viewer-screenshot.png"
RECORDING = "tracking_proposed_0.06Hz.rrd"
CHROMIUM = next((p for p in (shutil.which("chromium"), "/usr/bin/chromium") if p and os.access(p, os.X_OK)), None)
FLAGS = ["--headless", "--no-sandbox", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--disable-default-apps", "--disable-extensions",
         "--mute-audio", "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1, EXCLUDE localhost", "--use-angle=swiftshader",
         "--enable-unsafe-swiftshader", "--window-size=1280,1400"]
LOAD_TIMEOUT_S = 240


@pytest.fixture(scope="module")
def built():
    if CHROMIUM is None:
        pytest.skip("chromium is not installed (Debian: apt-get install chromium)")
    if not (HTML / PAGE).is_file():
        pytest.skip(f"the book is not built ({HTML / PAGE} is missing): run `make book` first")
    return HTML


# --------------------------------------------------------------------------- a local server
class _Handler(http.server.SimpleHTTPRequestHandler):
    def log_request(self, code="-", size="-"):  # record, do not print
        self.server.requests.append((self.command, self.path, str(getattr(code, "value", code))))

    def log_message(self, format, *args):
        pass


def serve(directory: Path):
    """A threaded HTTP server of ``directory`` on 127.0.0.1; ``server.requests`` logs (method, path, status)."""
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_Handler, directory=str(directory)))
    server.requests = []
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


# --------------------------------------------------------------------------- chromium over a pipe
class Browser:
    """Headless chromium driven by DevTools messages over fds 3 and 4 (``--remote-debugging-pipe``)."""

    def __init__(self, profile: Path):
        to_child, self._write = os.pipe()
        self._read, from_child = os.pipe()

        def fds():  # the child reads commands on fd 3 and writes replies on fd 4
            a, b = os.dup(to_child), os.dup(from_child)
            os.dup2(a, 3)
            os.dup2(b, 4)

        self.proc = subprocess.Popen([CHROMIUM, *FLAGS, f"--user-data-dir={profile}", "--remote-debugging-pipe",
                                      "about:blank"], preexec_fn=fds, close_fds=False,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(to_child)
        os.close(from_child)
        self._next = 0
        self._replies: dict[int, queue.Queue] = {}
        self.events: list[dict] = []
        self._lock = threading.Lock()
        threading.Thread(target=self._reader, daemon=True).start()
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]

    def _reader(self):
        buf = b""
        while True:
            chunk = os.read(self._read, 1 << 16)
            if not chunk:
                return
            buf += chunk
            while b"\0" in buf:
                raw, buf = buf.split(b"\0", 1)
                msg = json.loads(raw)
                if "id" in msg:
                    with self._lock:
                        box = self._replies.get(msg["id"])
                    if box is not None:
                        box.put(msg)
                else:
                    self.events.append(msg)

    def call(self, method: str, session: str | None = None, timeout: float = 60.0, **params):
        with self._lock:
            self._next += 1
            ident = self._next
            box = self._replies[ident] = queue.Queue()
        msg = {"id": ident, "method": method, "params": params}
        if session:
            msg["sessionId"] = session
        os.write(self._write, json.dumps(msg).encode() + b"\0")
        reply = box.get(timeout=timeout)
        if "error" in reply:
            raise RuntimeError(f"{method}: {reply['error']}")
        return reply.get("result", {})

    def page(self, method: str, **params):
        return self.call(method, session=self.session, **params)

    def evaluate(self, expression: str):
        out = self.page("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in out:
            raise RuntimeError(f"{expression}: {out['exceptionDetails']}")
        return out["result"].get("value")

    def goto(self, url: str, timeout: float = 60.0):
        self.page("Page.enable")
        self.page("Page.navigate", url=url)
        end = time.monotonic() + timeout
        while self.evaluate("location.href") != url or self.evaluate("document.readyState") != "complete":
            if time.monotonic() > end:
                raise TimeoutError(f"{url} did not load")
            time.sleep(0.2)
        time.sleep(1.0)  # module scripts run after parsing; give them a moment

    def close(self):
        try:
            self.call("Browser.close", timeout=10)
        except Exception:
            pass
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        os.close(self._write)


@pytest.fixture
def browser(tmp_path):
    b = Browser(tmp_path / "profile")
    yield b
    b.close()


# --------------------------------------------------------------------------- what the viewer drew
def series_pixels(png: bytes, tolerance: int = 12) -> dict[str, int]:
    """Pixels of the screenshot within ``tolerance`` of each series' colour, keyed by entity path."""
    import numpy as np
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    return {path: int((np.abs(img - np.array(colour)).max(axis=-1) <= tolerance).sum())
            for path, (_, _, colour) in SERIES.items()}


# Distinctive colours of the recording, one series per plot (grey and black ones, such as the desired
# series', are not used: the viewer's own interface is grey; the measured angle is not either: the
# true angle, drawn over it, hides most of it).
DRAWN = ("angle/true", "temperature/estimated", "input/v_in", "sensor/r_tpf")


def test_viewer_files_are_in_the_build(built):
    for name in ("widget.js", "widget.css", "re_viewer_bg.wasm", "rerun_viewer.js", RECORDING):
        path = STATIC / name
        assert path.is_file() and path.stat().st_size > 100, f"{path} is missing from the build"


def test_viewer_loads_the_recording_and_draws(built, browser):
    server = serve(built)
    try:
        url = f"http://127.0.0.1:{server.server_address[1]}/{PAGE}"
        browser.goto(url)
        assert browser.evaluate("!document.querySelector('.tpf-rerun-load').hidden"), \
            "served over HTTP, the page should offer the button"
        browser.evaluate("document.querySelector('.tpf-rerun-load').click()")
        end = time.monotonic() + LOAD_TIMEOUT_S
        counts: dict[str, int] = {}
        png = b""
        while time.monotonic() < end:
            time.sleep(5.0)
            state = browser.evaluate("document.querySelector('.tpf-rerun').dataset.state")
            assert state != "failed", browser.evaluate("document.querySelector('.tpf-rerun-status').textContent")
            # centred in the window, clear of the page's fixed header
            rect = browser.evaluate("(() => { const el = document.querySelector('.tpf-rerun-viewer');"
                                    " el.scrollIntoView({block: 'center'}); const r = el.getBoundingClientRect();"
                                    " return [r.x, r.y + scrollY, r.width, r.height]; })()")
            if rect[2] < 100 or rect[3] < 100:
                continue
            shot = browser.page("Page.captureScreenshot", format="png", captureBeyondViewport=True,
                                clip={"x": rect[0], "y": rect[1], "width": rect[2], "height": rect[3], "scale": 1})
            png = base64.b64decode(shot["data"])
            counts = series_pixels(png)
            if all(counts[k] >= 30 for k in DRAWN):
                time.sleep(5.0)  # let it settle, then keep the final picture
                shot = browser.page("Page.captureScreenshot", format="png", captureBeyondViewport=True,
                                    clip={"x": rect[0], "y": rect[1], "width": rect[2], "height": rect[3],
                                          "scale": 1})
                png = base64.b64decode(shot["data"])
                counts = series_pixels(png)
                break
        if png:
            SCREENSHOT.write_bytes(png)
        fetched = {path.split("?")[0].rsplit("/", 1)[-1]: status for method, path, status in server.requests}
        assert fetched.get("re_viewer_bg.wasm") == "200", f"the viewer's WebAssembly was not loaded: {fetched}"
        assert fetched.get(RECORDING) == "200", f"the recording was not fetched: {fetched}"
        assert all(counts.get(k, 0) >= 30 for k in DRAWN), \
            f"the viewer did not draw the recording's series within {LOAD_TIMEOUT_S} s: pixels {counts} " \
            f"(screenshot {SCREENSHOT})"
    finally:
        server.shutdown()
        server.server_close()


def test_from_a_file_it_says_how_to_serve(built, browser):
    browser.goto((built / PAGE).as_uri())
    assert browser.evaluate("document.querySelector('.tpf-rerun-load').hidden"), \
        "from file:// the viewer cannot load, so there should be no button"
    text = browser.evaluate("document.querySelector('.tpf-rerun').innerText")
    assert "python -m http.server -d book/_build/html" in text and "opened as a file" in text
