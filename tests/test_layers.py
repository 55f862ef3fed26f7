"""tpf's layers and boundaries, checked on the source (no tpf import is executed, except to read ``__all__``).

Layers point down: errors/params/paper -> models/two_node -> rig, identify, selection, uncertainty -> control ->
loop/batch/record -> cli. Nothing imports the command line; no module imports tpf inside a function (which
would hide a cycle); no import circle, ``TYPE_CHECKING`` imports included; no module imports another's
``_private`` name; no heavy library at module level; the package stays within its line budget; the chapters
use only the public API.
"""

from __future__ import annotations

import ast
import importlib
import json
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
ROOT = REPO / "tpf"

#: layer of each module, by the longest matching prefix (see the README's layout)
LAYERS = {
    "tpf._version": 1, "tpf._startup": 1, "tpf.errors": 1, "tpf.params": 1, "tpf.paper": 1, "tpf.arrays": 1,
    "tpf.safeio": 1, "tpf.validate": 1, "tpf.progress": 1, "tpf._jit": 1,
    "tpf.models": 2, "tpf.two_node": 2, "tpf.data": 2, "tpf.rig.physics": 2,
    "tpf.rig": 3, "tpf.identify": 3, "tpf.identification": 3, "tpf.selection": 3, "tpf.uncertainty": 3,
    "tpf.experiments": 3,
    "tpf.control": 4,
    "tpf.loop": 5, "tpf.batch": 5, "tpf.record": 5,
    "tpf": 6,  # the package itself: the public names, loaded on first use
    "tpf.cli": 7, "tpf.__main__": 7,
}
#: modules of the new layout that must exist
EXPECTED = ("tpf.rig.faults", "tpf.rig.casadi", "tpf.two_node", "tpf.control.factory", "tpf.loop", "tpf.batch",
            "tpf.record", "tpf.cli")
#: libraries no tpf module may import at module level (import them in the function that needs them)
HEAVY = ("scipy", "casadi", "rerun", "tqdm", "filterpy", "matplotlib", "sympy")
#: most lines of ``tpf/**/*.py`` (``wc -l``: docstrings and blank lines included)
LINE_BUDGET = 7500
#: the subpackages a chapter may import from (names in their ``__all__``)
PUBLIC = ("models", "rig", "control", "data", "paper", "uncertainty")


def module_name(path: Path) -> str:
    parts = ("tpf",) + path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer(name: str) -> int:
    return LAYERS[max((p for p in LAYERS if name == p or name.startswith(p + ".")), key=len)]


MODULES = {module_name(p): p for p in sorted(ROOT.rglob("*.py"))}
TREES = {m: ast.parse(p.read_text(), str(p)) for m, p in MODULES.items()}


def _base(mod: str, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    pkg = mod.split(".") if MODULES[mod].name == "__init__.py" else mod.split(".")[:-1]
    return ".".join(pkg[:len(pkg) - node.level + 1] + ([node.module] if node.module else []))


def _walk(tree: ast.AST):
    """(node, inside a function, under TYPE_CHECKING) for every node."""
    def visit(node, fn, tc):
        for child in ast.iter_child_nodes(node):
            c_tc = tc or (isinstance(node, ast.If) and child in node.body and "TYPE_CHECKING" in ast.unparse(node.test))
            c_fn = fn or isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            yield child, c_fn, c_tc
            yield from visit(child, c_fn, c_tc)
    yield from visit(tree, False, False)


def imports(mod: str):
    """(module-level tpf imports, TYPE_CHECKING ones included; [(line, target)] inside functions;
    [(line, name)] of private names imported; [(line, library)] heavy libraries at module level)."""
    top, inner, private, heavy = set(), [], [], []
    for node, fn, tc in _walk(TREES[mod]):
        names: list[str] = []
        if isinstance(node, ast.ImportFrom):
            base = _base(mod, node)
            if base.split(".")[0] in HEAVY and not fn and not tc:
                heavy.append((node.lineno, base))
            if base.startswith("tpf"):
                for a in node.names:
                    sub = f"{base}.{a.name}"
                    names.append(sub if sub in MODULES else base)
                    if a.name.startswith("_") and not a.name.startswith("__") and sub not in MODULES and base != mod:
                        private.append((node.lineno, sub))
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] in HEAVY and not fn and not tc:
                    heavy.append((node.lineno, a.name))
            names = [a.name for a in node.names if a.name.startswith("tpf")]
        for n in names:
            (inner.append((node.lineno, n)) if fn else top.add(n))
    return top, inner, private, heavy


GRAPH = {m: imports(m) for m in MODULES}


def test_the_new_layout():
    missing = [m for m in EXPECTED if m not in MODULES]
    assert not missing, f"missing modules of the new layout: {missing}"
    assert not any(m.startswith("tpf.analysis") for m in MODULES), "tpf.analysis moved to book/tpfbook"


@pytest.mark.parametrize("mod", sorted(MODULES))
def test_lower_layers_never_import_higher_ones(mod):
    top, inner, _, _ = GRAPH[mod]
    up = sorted(t for t in top | {n for _, n in inner} if layer(t) > layer(mod))
    assert not up, f"{mod} (layer {layer(mod)}) imports {up} from higher layers"


def test_nothing_imports_the_command_line():
    users = sorted(m for m, (top, inner, _, _) in GRAPH.items()
                   if m not in ("tpf.cli", "tpf.__main__") and "tpf.cli" in top | {n for _, n in inner})
    assert not users, f"{users} import tpf.cli"


def test_no_tpf_import_inside_a_function():
    """Only the command line loads its commands lazily (nothing imports it, so no cycle can hide there)."""
    found = [f"{m}:{line} imports {n}" for m, (_, inner, _, _) in GRAPH.items() if m != "tpf.cli"
             for line, n in inner]
    assert not found, "\n".join(found)


def test_no_module_imports_a_private_name_of_another():
    """Private modules (``tpf._jit``) are the package's own; a ``_name`` inside another module is not."""
    found = [f"{m}:{line} imports {n}" for m, (_, _, private, _) in GRAPH.items() for line, n in private]
    assert not found, "\n".join(found)


def test_no_heavy_library_at_module_level():
    found = [f"{m}:{line} imports {lib}" for m, (_, _, _, heavy) in GRAPH.items() for line, lib in heavy]
    assert not found, "import these inside the function that needs them:\n" + "\n".join(found)


def test_no_import_cycles_type_checking_included():
    state: dict[str, int] = {}
    stack: list[str] = []

    def dfs(m):
        state[m] = 1
        stack.append(m)
        for t in sorted(GRAPH[m][0]):
            if t not in MODULES:
                continue
            if state.get(t) == 1:
                pytest.fail("import cycle: " + " -> ".join(stack[stack.index(t):] + [t]))
            if t not in state:
                dfs(t)
        stack.pop()
        state[m] = 2

    for m in sorted(MODULES):
        if m not in state:
            dfs(m)


def test_every_module_has_a_layer():
    assert all(layer(m) for m in MODULES)
    assert layer("tpf.rig.physics") < layer("tpf.rig.core")


def test_controllers_see_only_the_rig_interface():
    """Controllers get readings, never the rig's state: ``tpf.control`` imports only ``tpf.rig.interface`` of the rig."""
    seen = sorted((m, t) for m, (top, _, _, _) in GRAPH.items() if m.startswith("tpf.control")
                  for t in top if t.startswith("tpf.rig") and t != "tpf.rig.interface")
    assert not seen, seen


def test_the_package_is_within_its_line_budget():
    lines = {p.relative_to(REPO).as_posix(): len(p.read_bytes().splitlines()) for p in ROOT.rglob("*.py")}
    total = sum(lines.values())
    biggest = ", ".join(f"{n} {k}" for k, n in sorted(lines.items(), key=lambda kv: -kv[1])[:5])
    assert total <= LINE_BUDGET, f"tpf/**/*.py: {total:,} lines, more than {LINE_BUDGET:,} (largest: {biggest})"


# --------------------------------------------------------------------------- the chapters
def _code_cells(path: Path):
    for i, cell in enumerate(json.loads(path.read_text())["cells"]):
        if cell["cell_type"] != "code":
            continue
        src = "".join(cell["source"]) if isinstance(cell["source"], list) else cell["source"]
        # IPython magics and shell escapes are not Python
        src = "\n".join("pass" if line.lstrip().startswith(("%", "!")) else line for line in src.splitlines())
        yield i, ast.parse(src, f"{path.name} cell {i}")


def _public_names(sub: str | None) -> set[str]:
    return set(importlib.import_module("tpf" if sub is None else f"tpf.{sub}").__all__)


def _private(attr: str) -> bool:
    return attr.startswith("_") and not (attr.startswith("__") and attr.endswith("__"))


def chapter_problems(path: Path) -> list[str]:
    bad = []
    for i, tree in _code_cells(path):
        where = f"{path.name} cell {i}"
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").split(".")[0] == "tpf":
                parts = node.module.split(".")
                if len(parts) > 2 or (len(parts) == 2 and parts[1] not in PUBLIC):
                    bad.append(f"{where}: from {node.module} import ... (not a public subpackage: {PUBLIC})")
                    continue
                allowed = _public_names(parts[1] if len(parts) == 2 else None)
                if len(parts) == 1:
                    allowed |= set(PUBLIC)
                bad += [f"{where}: from {node.module} import {a.name} (not in its __all__)"
                        for a in node.names if a.name not in allowed]
            elif isinstance(node, ast.Import):
                for a in node.names:
                    parts = a.name.split(".")
                    if parts[0] == "tpf" and len(parts) > 1 and (len(parts) > 2 or parts[1] not in PUBLIC):
                        bad.append(f"{where}: import {a.name} (not a public subpackage: {PUBLIC})")
            elif isinstance(node, ast.Attribute):
                chain, cur = [], node
                while isinstance(cur, ast.Attribute):
                    chain.append(cur.attr)
                    cur = cur.value
                if isinstance(cur, ast.Name) and cur.id == "tpf" and any(_private(a) for a in chain):
                    bad.append(f"{where}: tpf.{'.'.join(reversed(chain))} (a private name)")
    return sorted(set(bad))


CHAPTERS = sorted((REPO / "book").glob("*.ipynb"))


@pytest.mark.parametrize("chapter", CHAPTERS, ids=[p.name for p in CHAPTERS])
def test_chapters_use_only_the_public_api(chapter):
    bad = chapter_problems(chapter)
    assert not bad, "\n".join(bad)


def test_the_chapter_check_catches_what_it_should(tmp_path):
    cells = ["from tpf.rig.core import step", "import tpf.analysis", "from tpf.rig import NotThere",
             "tpf.loop._trace_of", "from tpf.control.factory import CONTROLLERS",
             "from tpf import tracking_run, rig\nimport tpf.rig\nx = tpf.__version__\n%matplotlib inline"]
    nb = {"cells": [{"cell_type": "code", "source": c} for c in cells]}
    path = tmp_path / "x.ipynb"
    path.write_text(json.dumps(nb))
    bad = chapter_problems(path)
    assert [b.split(":")[0] for b in bad] == [f"x.ipynb cell {i}" for i in range(5)], bad
