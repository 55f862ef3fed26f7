"""A Sphinx extension of the tpf book: the rerun web viewer on a page, loaded on demand.

In a chapter (a Markdown cell), the directive

.. code-block:: md

    ```{rerun-viewer} recordings/tracking_proposed_0.06Hz.rrd
    ```

puts a button on the page that opens the recording in rerun's web viewer. The
viewer is the one the ``rerun-notebook`` package ships (``widget.js``,
``widget.css``, ``re_viewer_bg.wasm``): when the HTML build finishes, this
extension copies those files, its own loader (``rerun_viewer.js``) and every
recording named by a directive into ``_static/rerun/`` of the build. Nothing is
fetched from the network and nothing of it is committed: the recording is the
one the chapter wrote while the build executed it.

ES modules and ``fetch`` do not work from ``file://``, so the page must be
served (``python -m http.server -d book/_build/html``); opened from a file, the
page says so.
"""

from __future__ import annotations

import html
import shutil
from pathlib import Path

from docutils import nodes
from sphinx.application import Sphinx
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective

logger = logging.getLogger(__name__)

STATIC = "_static/rerun"
LOADER = Path(__file__).with_name("rerun_viewer.js")
VIEWER_FILES = ("widget.js", "widget.css", "re_viewer_bg.wasm")


def viewer_dir() -> Path:
    """The installed ``rerun-notebook`` package's viewer files."""
    import rerun_notebook

    return Path(rerun_notebook.__file__).resolve().parent / "static"


class RerunViewer(SphinxDirective):
    """``{rerun-viewer} PATH``: a button that opens the recording PATH (relative to the page's source)."""

    required_arguments = 1
    has_content = False
    option_spec = {"height": int}

    def run(self) -> list[nodes.Node]:
        source = Path(self.env.srcdir) / Path(self.env.docname).parent / self.arguments[0]
        recordings = getattr(self.env, "tpf_rerun_recordings", {})
        recordings[source.name] = str(source)
        self.env.tpf_rerun_recordings = recordings
        up = "../" * self.env.docname.count("/")
        base = f"{up}{STATIC}/"
        height = int(self.options.get("height", 640))
        serve = "python -m http.server -d book/_build/html"
        block = f"""
<div class="tpf-rerun" data-rrd="{html.escape(base + source.name)}" data-height="{height}">
  <p class="tpf-rerun-note">The viewer runs in the browser (WebAssembly, about 67 MB, loaded only when you
  press the button). It needs this page to be <strong>served</strong> over HTTP, not opened as a file:
  from the repository, <code>{serve}</code>, then open
  <code>http://localhost:8000/{html.escape(self.env.docname)}.html</code>.</p>
  <p class="tpf-rerun-status" role="status">This page was opened as a file, or its scripts are off, so the
  viewer cannot load here; serve the book as above.</p>
  <button type="button" class="tpf-rerun-load btn btn-primary" hidden>Open {html.escape(source.name)} in the
  rerun viewer</button>
  <div class="tpf-rerun-viewer"></div>
</div>
<script type="module" src="{html.escape(base)}rerun_viewer.js"></script>
"""
        return [nodes.raw("", block, format="html")]


def merge_env(app, env, docnames, other) -> None:
    env.tpf_rerun_recordings = {**getattr(env, "tpf_rerun_recordings", {}),
                                **getattr(other, "tpf_rerun_recordings", {})}


def copy_viewer(app: Sphinx, exception: Exception | None) -> None:
    """Copy the viewer, the loader and the recordings into the HTML build."""
    if exception is not None or app.builder.format != "html":
        return
    recordings = getattr(app.env, "tpf_rerun_recordings", {})
    if not recordings:
        return
    out = Path(app.outdir) / STATIC
    out.mkdir(parents=True, exist_ok=True)
    try:
        files = [viewer_dir() / name for name in VIEWER_FILES]
    except ImportError:
        logger.warning("rerun-viewer: rerun-notebook is not installed, so the book has no rerun viewer")
        return
    for path in [*files, LOADER, *map(Path, recordings.values())]:
        if not path.is_file():
            logger.warning(f"rerun-viewer: {path} is missing")
            continue
        shutil.copyfile(path, out / path.name)
    logger.info(f"rerun-viewer: copied the viewer and {len(recordings)} recording(s) into {out}")


def setup(app: Sphinx) -> dict:
    app.add_directive("rerun-viewer", RerunViewer)
    app.connect("env-merge-info", merge_env)
    app.connect("build-finished", copy_viewer)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
