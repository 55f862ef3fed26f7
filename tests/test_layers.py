"""The dependency rule of tpf's layers, checked on the source (no import is executed).

Lower layers never import higher ones; nothing imports the command line; no
module imports tpf inside a function (which would hide a cycle instead of
removing it); and the module-level imports have no cycle at all.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent / "tpf"

#: layer of each module, by the longest matching prefix (see the table in the README)
LAYERS = {
    "tpf.errors": 1, "tpf.params": 1, "tpf.paper": 1, "tpf.arrays": 1, "tpf._compat": 1,
    "tpf.safeio": 1, "tpf.validate": 1, "tpf.progress": 1, "tpf._version": 1, "tpf.workers": 1, "tpf._jit": 1,
    "tpf._startup": 1,
    "tpf.models": 2, "tpf.two_node": 2, "tpf.data": 2, "tpf.rig.physics": 2,
    "tpf.rig": 3, "tpf.identify": 3, "tpf.selection": 3, "tpf.uncertainty": 3, "tpf.experiments": 3,
    "tpf.control": 4,
    "tpf.loop": 5, "tpf.batch": 5, "tpf.record": 5,
    "tpf.analysis": 6,
    "tpf": 7,  # the package itself: re-exports the public API
    "tpf.cli": 8, "tpf.__main__": 8,
}


def module_name(path: Path) -> str:
    parts = ("tpf",) + path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer(name: str) -> int:
    best = max((p for p in LAYERS if name == p or name.startswith(p + ".")), key=len)
    return LAYERS[best]


MODULES = {module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def _resolve(mod: str, path: Path, node: ast.ImportFrom) -> list[str]:
    """Absolute names of the tpf modules an ``import from`` statement reads."""
    if node.level:
        pkg = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
        base = ".".join(pkg[:len(pkg) - node.level + 1] + ([node.module] if node.module else []))
    else:
        base = node.module or ""
    if not base.startswith("tpf"):
        return []
    out = []
    for alias in node.names:
        sub = f"{base}.{alias.name}"
        out.append(sub if sub in MODULES else base)
    return out


def _type_checking(node: ast.AST) -> bool:
    return isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)


def imports(mod: str) -> tuple[set[str], list[tuple[int, str]]]:
    """(module-level tpf imports, [(line, target)] of tpf imports inside functions)."""
    path = MODULES[mod]
    tree = ast.parse(path.read_text(), str(path))
    top, inner = set(), []

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            if _type_checking(child):
                continue  # annotations only, never executed
            fn = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            names = []
            if isinstance(child, ast.ImportFrom):
                names = _resolve(mod, path, child)
            elif isinstance(child, ast.Import):
                names = [a.name for a in child.names if a.name.startswith("tpf")]
            for n in names:
                (inner.append((child.lineno, n)) if in_function else top.add(n))
            visit(child, fn)

    visit(tree, False)
    return top, inner


GRAPH = {m: imports(m) for m in MODULES}


@pytest.mark.parametrize("mod", sorted(MODULES))
def test_lower_layers_never_import_higher_ones(mod):
    up = sorted(t for t in GRAPH[mod][0] | {n for _, n in GRAPH[mod][1]} if layer(t) > layer(mod))
    assert not up, f"{mod} (layer {layer(mod)}) imports {up} from higher layers"


def test_nothing_imports_the_command_line():
    users = sorted(m for m, (top, inner) in GRAPH.items()
                   if m not in ("tpf.cli", "tpf.__main__") and "tpf.cli" in top | {n for _, n in inner})
    assert not users, f"{users} import tpf.cli"


def test_no_tpf_import_inside_a_function():
    """Only the command line loads its commands lazily (nothing imports it, so no cycle can hide there)."""
    found = [f"{m}:{line} imports {n}" for m, (_, inner) in GRAPH.items() if m != "tpf.cli" for line, n in inner]
    assert not found, "\n".join(found)


def test_no_import_cycles():
    state: dict[str, int] = {}
    stack: list[str] = []

    def dfs(m):
        state[m] = 1
        stack.append(m)
        for t in sorted(GRAPH[m][0]):
            if t not in MODULES or t == "tpf":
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
    assert "tpf.rig.physics" in MODULES and layer("tpf.rig.physics") < layer("tpf.rig.core")


def test_controllers_see_only_the_rig_interface():
    """Controllers get readings, never the rig's state: ``tpf.control`` imports only ``tpf.rig.interface`` of the rig."""
    seen = sorted((m, t) for m, (top, _) in GRAPH.items() if m.startswith("tpf.control")
                  for t in top if t.startswith("tpf.rig") and t != "tpf.rig.interface")
    assert not seen, seen
