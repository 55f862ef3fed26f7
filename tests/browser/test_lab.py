"""The tracking chapter in JupyterLab, as `make lab` opens it: it runs top to bottom, and the rerun widget draws.

A JupyterLab server is started as `make lab` starts it (``RERUN_NOTEBOOK_ASSET=serve-local``,
root ``book/``), on 127.0.0.1 with a token and ``--expose-app-in-browser``. Headless
``chromium`` opens ``06_tracking.ipynb``, runs every cell with JupyterLab's own command
(``notebook:run-all-cells``, in the chapter's kernel) and waits for the kernel to finish. Then:

* no cell shows an error;
* the last code cells produced the inline rerun viewer, and a screenshot of it holds the colours
  of the recording's series (as the book's viewer test checks). It is kept as
  ``book/_build/lab-viewer-screenshot.png``.

The chapter is not saved (the server runs on a copy of ``book/``). Skipped when JupyterLab
(``make lab``) or chromium is missing. It takes a few minutes.
"""

from __future__ import annotations

import base64
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from test_rerun_viewer import CHROMIUM, DRAWN, Browser, series_pixels

ROOT = Path(__file__).resolve().parents[2]
BOOK = ROOT / "book"
CHAPTER = "06_tracking.ipynb"
SCREENSHOT = BOOK / "_build" / "lab-viewer-screenshot.png"
JUPYTER = Path(sys.executable).with_name("jupyter")
RUN_TIMEOUT_S = 900
TOKEN = "tpf-browser-test"


def lab_installed() -> bool:
    return subprocess.run([str(JUPYTER), "lab", "--version"], capture_output=True).returncode == 0


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    if CHROMIUM is None:
        pytest.skip("chromium is not installed (Debian: apt-get install chromium)")
    if not JUPYTER.exists() or not lab_installed():
        pytest.skip("JupyterLab is not installed here (make lab installs it)")
    root = tmp_path_factory.mktemp("lab") / "book"
    shutil.copytree(BOOK, root, ignore=shutil.ignore_patterns("_build", "recordings", ".ipynb_checkpoints"))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {**os.environ, "RERUN_NOTEBOOK_ASSET": "serve-local"}
    env.pop("MPLBACKEND", None)  # as in a user's session
    log = open(root.parent / "lab.log", "w")
    proc = subprocess.Popen([str(JUPYTER), "lab", "--no-browser", f"--ServerApp.root_dir={root}", "--ServerApp.ip=127.0.0.1",
                             f"--ServerApp.port={port}", f"--IdentityProvider.token={TOKEN}",
                             "--expose-app-in-browser", *(["--allow-root"] if os.geteuid() == 0 else [])], env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        end = time.monotonic() + 120
        while time.monotonic() < end:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(1)
        yield f"http://127.0.0.1:{port}"
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


def test_chapter_runs_in_lab_and_the_viewer_draws(lab, tmp_path):
    browser = Browser(tmp_path / "profile")
    try:
        url = f"{lab}/lab/tree/{CHAPTER}?token={TOKEN}"
        browser.page("Page.enable")
        browser.page("Emulation.setDeviceMetricsOverride", width=1400, height=1400, deviceScaleFactor=1, mobile=False)
        browser.page("Page.navigate", url=url)
        end = time.monotonic() + 180
        while time.monotonic() < end:  # the notebook is open and its kernel is up
            time.sleep(2)
            ready = browser.evaluate("""(() => { const app = window.jupyterapp; if (!app) return false;
                const w = app.shell.currentWidget; return !!(w && w.sessionContext && w.sessionContext.session
                && w.sessionContext.session.kernel && w.sessionContext.session.kernel.status === 'idle'); })()""")
            if ready:
                break
        assert ready, "JupyterLab did not open the chapter with an idle kernel"
        browser.evaluate("window.jupyterapp.commands.execute('notebook:run-all-cells')")
        end = time.monotonic() + RUN_TIMEOUT_S
        while time.monotonic() < end:
            time.sleep(5)
            state = browser.evaluate("""(() => { const w = window.jupyterapp.shell.currentWidget;
                const cells = w.content.widgets.filter(c => c.model.type === 'code');
                const pending = cells.filter(c => c.promptNode && /\\[\\*\\]|\\[ \\]/.test(c.promptNode.textContent)).length;
                return {status: w.sessionContext.session.kernel.status, pending,
                        counted: cells.filter(c => c.model.executionCount !== null).length, total: cells.length}; })()""")
            if state["status"] == "idle" and state["counted"] == state["total"] and state["pending"] == 0:
                break
        assert state["counted"] == state["total"], f"not every cell ran within {RUN_TIMEOUT_S} s: {state}"
        errors = browser.evaluate("""window.jupyterapp.shell.currentWidget.content.widgets
            .filter(c => c.model.type === 'code').flatMap(c => c.model.outputs.toJSON())
            .filter(o => o.output_type === 'error').map(o => o.ename + ': ' + o.evalue)""")
        assert not errors, f"cells failed in JupyterLab: {errors}"
        # the inline viewer: scroll to its cell, wait until it has drawn the recording
        where = browser.evaluate("""(() => { const w = window.jupyterapp.shell.currentWidget;
            const i = w.content.widgets.findIndex(c => c.model.sharedModel.getSource().includes('notebook_viewer('));
            w.content.activeCellIndex = i; w.content.scrollToItem(i, 'center');
            return [i, w.content.widgets[i].model.outputs.toJSON().map(o => Object.keys(o.data || {}).join('+')
                    || o.output_type)]; })()""")
        end = time.monotonic() + 240
        counts, png = {}, b""
        while time.monotonic() < end:
            time.sleep(5)
            rect = browser.evaluate("""(() => { const el = document.querySelector('.rerun_notebook');
                if (!el) return null; el.scrollIntoView({block: 'center'}); const r = el.getBoundingClientRect();
                return [r.x, r.y, r.width, r.height]; })()""")
            if not rect or rect[2] < 100 or rect[3] < 100:
                continue
            time.sleep(1)
            rect = browser.evaluate("""(() => { const r = document.querySelector('.rerun_notebook').getBoundingClientRect();
                return [r.x, r.y, r.width, r.height]; })()""")
            shot = browser.page("Page.captureScreenshot", format="png",
                                clip={"x": rect[0], "y": rect[1], "width": rect[2], "height": rect[3], "scale": 1})
            png = base64.b64decode(shot["data"])
            counts = series_pixels(png)
            if all(counts[k] >= 30 for k in DRAWN):
                break
        if png:
            SCREENSHOT.parent.mkdir(parents=True, exist_ok=True)
            SCREENSHOT.write_bytes(png)
        assert png, f"the chapter shows no inline rerun viewer (cell {where[0]}, outputs {where[1]})"
        assert all(counts.get(k, 0) >= 30 for k in DRAWN), \
            f"the inline viewer did not draw the recording's series: pixels {counts} (screenshot {SCREENSHOT})"
    finally:
        browser.close()
