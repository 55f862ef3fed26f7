"""tools/execute_chapters.py, which `make book` runs before `jupyter-book build`.

It executes the chapters missing from Jupyter Book's jupyter-cache and stores them under the
hash that myst-nb looks up; a cell error fails it. Checked on a two-chapter book in a temporary
folder (two kernels), and on the book's own table of contents.
"""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path

import nbformat
import pytest

REPO = Path(__file__).resolve().parent.parent
pytest.importorskip("jupyter_cache")


def _load_tool():
    """The script as a module; importable by name, so that its worker processes (spawned) find it."""
    if str(REPO / "tools") not in sys.path:
        sys.path.insert(0, str(REPO / "tools"))
    return importlib.import_module("execute_chapters")


tool = _load_tool()


def _notebook(path: Path, *sources: str) -> None:
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.cells = [nbformat.v4.new_markdown_cell(f"# {path.stem}")] + [nbformat.v4.new_code_cell(s) for s in sources]
    nbformat.write(nb, path)


def _book(root: Path, chapters: dict[str, tuple[str, ...]]) -> Path:
    root.mkdir()
    (root / "index.md").write_text("# A book\n")
    (root / "_toc.yml").write_text("format: jb-book\nroot: index\nchapters:\n"
                                   + "".join(f"  - file: {name}\n" for name in chapters))
    (root / "_config.yml").write_text("execute:\n  execute_notebooks: cache\n  timeout: 60\n  allow_errors: false\n")
    for name, sources in chapters.items():
        _notebook(root / f"{name}.ipynb", *sources)
    return root


def test_the_books_table_of_contents_lists_every_chapter():
    book = REPO / "book"
    listed = {p.name for p in tool.toc_notebooks(book)}
    assert listed == {p.name for p in book.glob("*.ipynb")}
    assert tool.execute_config(book)[1] is False          # a cell error is an error


def test_executed_chapters_are_found_by_the_build(tmp_path, capsys):
    from jupyter_cache import get_cache

    book = _book(tmp_path / "book", {"one": ("x = 6 * 7", "print(x)"), "two": ("print('two')",)})
    cache = str(tmp_path / "cache")
    assert tool.main([str(book), "--jobs", "2", "--cache", cache]) == 0
    for name, text in (("one", "42\n"), ("two", "two\n")):
        source = nbformat.read(book / f"{name}.ipynb", as_version=4)   # as myst-nb reads the page
        record = get_cache(cache).match_cache_notebook(source)      # as myst-nb looks it up
        executed = get_cache(cache).get_cache_bundle(record.pk).nb
        assert executed.cells[-1].outputs[0]["text"] == text
        assert not source.cells[-1].outputs                          # the chapter file is not written
    assert tool.main([str(book), "--cache", cache]) == 0              # nothing to do the second time
    assert "every chapter is cached" in capsys.readouterr().out


def test_a_cell_error_fails_with_the_chapters_traceback(tmp_path, capsys):
    book = _book(tmp_path / "book", {"bad": ("x = 1", "1 / 0")})
    cache = str(tmp_path / "cache")
    assert tool.main([str(book), "--cache", cache]) == 1
    assert "FAILED bad.ipynb" in capsys.readouterr().out
    from jupyter_cache import get_cache

    with pytest.raises(KeyError):   # nothing cached for the failed chapter: the build would execute it again
        get_cache(cache).match_cache_notebook(nbformat.read(book / "bad.ipynb", as_version=4))


def test_chapters_start_longest_first(tmp_path):
    book = _book(tmp_path / "book", {"short": ("1",), "long": ("2",)})
    for name, seconds in (("short", 1), ("long", 30)):
        path = book / f"{name}.ipynb"
        nb = json.loads(path.read_text())
        nb["cells"][1]["metadata"]["execution"] = {"iopub.execute_input": "2026-01-01T00:00:00.000000Z",
                                                   "shell.execute_reply": f"2026-01-01T00:00:{seconds:02d}.000000Z"}
        path.write_text(json.dumps(nb))
    assert tool.recorded_seconds(book / "long.ipynb") == 30.0
    assert sorted(book.glob("*.ipynb"), key=tool.recorded_seconds, reverse=True)[0].name == "long.ipynb"
