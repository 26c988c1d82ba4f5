"""The dependency rule of the package, read from the source with `ast`.

Layers, bottom up: io <- world <- agents <- engine <- analysis <- report <- (pipeline, cli,
__main__).  A module imports only its own layer and the layers below; the import graph has
no cycle; an import inside a function is kept only for an optional dependency or for a
reason listed in `LAZY`.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "src" / "bbn"

#: Rank of each layer (a module may import ranks <= its own).
LAYERS = {
    "io": 0,
    "world": 1,
    "agents": 2,
    "engine": 3,
    "analysis": 4,
    "report": 5,
    "pipeline": 6,
    "cli": 6,
    "__main__": 6,
    "": 6,
}

#: Dependencies the package does not require: imported where used (none at present).
OPTIONAL: frozenset[str] = frozenset()

#: Function-level imports kept on purpose: (module, imported) -> reason.
LAZY = {
    ("bbn.io.resources", "scipy"): "only the environment record needs scipy's version; io loads at CLI start",
    ("bbn.engine.runner", "tqdm.auto"): "progress bars only when asked for, in a try (the run loop runs without)",
    ("bbn.agents.slots", "scipy.sparse"): "only the slot zeta-R-Max planner needs sparse matrices",
    ("bbn.world.kernels", "bbn.world.compiled"): "numba and the compiled kernels load (about 1 s) only when a "
    "planner is built or a stack is multiplied; a missing or broken numba is then one ImportError naming the fix",
    ("bbn.report.figures", "matplotlib.pyplot"): "pyplot chooses a backend at import; only one figure uses it",
    ("bbn.report.notebooks", "nbformat"): "notebooks import this module for paths: no Jupyter at kernel start",
    ("bbn.report.notebooks", "jupyter_client"): "as nbformat: Jupyter loads only to execute notebooks",
    ("bbn.report.notebooks", "jupyter_client.kernelspec"): "as nbformat",
    ("bbn.report.notebooks", "zmq"): "as nbformat",
    ("bbn.report.notebooks", "nbclient"): "as nbformat",
}
#: Top modules that load a layer only for the command or data step that needs it (CLI start).
LAZY_TOP = {
    "bbn.cli",
    "bbn.pipeline",
    "bbn.pipeline.cache",
    "bbn.pipeline.steps",
    "bbn.pipeline.census",
    "bbn.pipeline.exploration",
    "bbn.pipeline.scaling",
    "bbn.__main__",
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> list[tuple[str, bool, int]]:
    """(imported module, inside a function?, line) of every import in `path`, relative ones resolved."""
    tree = ast.parse(path.read_text())
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                out.extend((a.name, in_function, child.lineno) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = package.split(".")[: len(package.split(".")) - child.level + 1]
                    mod = ".".join(base + ([child.module] if child.module else []))
                else:
                    mod = child.module or ""
                if mod == "__future__":
                    continue
                subs = [
                    f"{mod}.{a.name}"
                    for a in child.names
                    if (PKG.parent / f"{mod}.{a.name}".replace(".", "/")).with_suffix(".py").is_file()
                    or (PKG.parent / f"{mod}.{a.name}".replace(".", "/") / "__init__.py").is_file()
                ]
                out.extend((m, in_function, child.lineno) for m in (subs or [mod]))
            visit(child, inner)

    visit(tree, False)
    return out


MODULES = {_module_name(p): p for p in sorted(PKG.rglob("*.py")) if "__pycache__" not in p.parts}


def _layer(module: str) -> int:
    parts = module.split(".")
    return LAYERS[parts[1] if len(parts) > 1 else ""]


def test_every_module_has_a_layer():
    assert all(m.split(".")[1] in LAYERS for m in MODULES if m != "bbn"), sorted(MODULES)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_flow_one_way_down(module):
    up = [
        (m, line)
        for m, _, line in _imports(MODULES[module])
        if m.startswith("bbn.") and m in MODULES and _layer(m) > _layer(module)
    ]
    assert not up, f"{module} imports a higher layer: {up}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_function_level_imports_are_optional_or_explained(module):
    lazy = [
        (m, line)
        for m, inner, line in _imports(MODULES[module])
        if inner
        and not (module in LAZY_TOP and m.startswith("bbn"))
        and m.split(".")[0] not in OPTIONAL
        and (module, m) not in LAZY
    ]
    assert not lazy, f"{module}: move these imports to module level or explain them in LAZY: {lazy}"


def test_the_import_graph_has_no_cycle():
    graph = {m: {i for i, _, _ in _imports(p) if i in MODULES and i != m} for m, p in MODULES.items()}
    for m in graph:  # a package's __init__ is not a dependency of its own modules in this check
        graph[m] = {i for i in graph[m] if not (i != "bbn" and m.startswith(i + ".") and i in graph)} - {"bbn"}
    state: dict[str, int] = {}

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                raise AssertionError("import cycle: " + " -> ".join(path[path.index(n) :] + [n]))
            if n not in state:
                visit(n, path + [n])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])


def test_lazy_allowlist_has_no_stale_entries():
    used = {(module, m) for module, p in MODULES.items() for m, inner, _ in _imports(p) if inner}
    assert set(LAZY) <= used, sorted(set(LAZY) - used)


#: Packages whose ``__init__`` is the public API of the package (it lists `__all__`).
API_PACKAGES = ("bbn.agents", "bbn.io", "bbn.pipeline")


def _from_imports(path: Path) -> list[tuple[str, str, int]]:
    """(module, imported name, line) of every ``from ... import name`` in `path`, relative ones resolved."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.extend((mod, a.name, node.lineno) for a in node.names)
    return out


def test_no_module_imports_a_private_name_of_another():
    """One public path per name.  A name another module of the package needs is public (no
    leading underscore) and imported from the one module that defines it: no module re-exports
    a name of another.  The one exception is a package whose ``__init__`` is its public API
    (`API_PACKAGES`: ``bbn.agents``, ``bbn.io``, ``bbn.pipeline``, each with an ``__all__``):
    outside the package, the names of its ``__all__`` are imported from the package, never from
    the submodule that defines them; inside it, modules import from the defining submodule.
    (``import bbn.x as m; m._y`` is not an import of ``_y`` and is not checked here.)"""
    private = [
        f"{_module_name(p)}:{line} imports {mod}.{name}"
        for p in MODULES.values()
        for mod, name, line in _from_imports(p)
        if mod.split(".")[0] == "bbn" and name.startswith("_") and name != "__version__"
    ]
    assert not private, "\n".join(private)


def test_names_of_a_package_api_are_imported_from_the_package():
    import importlib

    api = {pkg: set(importlib.import_module(pkg).__all__) for pkg in API_PACKAGES}
    tests = Path(__file__).resolve().parent
    found = []
    for p in [*MODULES.values(), *sorted(tests.rglob("*.py"))]:
        me = _module_name(p) if PKG in p.parents else "tests"
        for mod, name, line in _from_imports(p) if PKG in p.parents else _test_imports(p):
            for pkg, names in api.items():
                if mod.startswith(pkg + ".") and name in names and not (me == pkg or me.startswith(pkg + ".")):
                    found.append(f"{p.name}:{line} imports {name} from {mod}, not from {pkg}")
    assert not found, "\n".join(found)


def _test_imports(path: Path) -> list[tuple[str, str, int]]:
    return [
        (n.module or "", a.name, n.lineno)
        for n in ast.walk(ast.parse(path.read_text()))
        if isinstance(n, ast.ImportFrom) and n.level == 0
        for a in n.names
    ]


def test_no_unused_import_is_silenced_without_a_reason():
    """``noqa: F401`` keeps an unused import; a re-export has no place (see above), so every one
    left must say why in its comment."""
    bare = [
        f"{_module_name(p)}:{i}"
        for p in MODULES.values()
        for i, line in enumerate(p.read_text().splitlines(), 1)
        if "noqa: F401" in line and not line.split("noqa: F401", 1)[1].strip(" ()")
    ]
    silenced = [
        f"{_module_name(p)}:{i}: {line.strip()}"
        for p in MODULES.values()
        for i, line in enumerate(p.read_text().splitlines(), 1)
        if "noqa: F401" in line
    ]
    assert not bare, "\n".join(bare)
    assert not silenced, "\n".join(silenced)  # none is needed today
