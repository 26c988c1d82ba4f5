"""The engine hash: the SHA-256 of the code that computes a result, and of nothing else.

A result records `source_hash` of the modules that compute it.  The hash covers their static
import closure inside the package (`import_closure`: every ``import`` statement, at module
level or in a function, followed; the parent packages too, as importing a module runs them),
plus the module of every class or function the config names from outside that closure (an
agent class or a bandit index registered from another package).  Each module enters in a
normalised form (`normalised_source`): its syntax tree without docstrings, so an edit of a
docstring, a comment or the layout leaves every cached result valid, and any other edit of a
module the computation can reach invalidates it.  A module the computation cannot reach (a
figure, a table, the command line) is not hashed at all.

Parsing and normalising the closure's modules takes about half a second, at the start of every
process that checks a cache.  So each module's digest is also kept on disk, under the SHA-256 of
its exact bytes (and of this module's own code, which defines the normalisation): ``build/source-hash``
of the source checkout, else ``$XDG_CACHE_HOME/bbn/source-hash``.  The same bytes always give the
same digest, so a kept digest can only be the one parsing would give; an unreadable or malformed
entry is computed again, and a folder that cannot be written is simply not used.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Iterable

#: The package whose imports `import_closure` follows (imports of other packages are not hashed).
PACKAGE = "bbn"


def normalised_source(text: str) -> str:
    """`text`, a module's source, as what can change what it computes: its syntax tree (without
    positions) with every statement that is a bare string removed (docstrings of the module,
    classes, functions and attributes).  Comments and layout are gone with parsing.

    The tree is written by `_stable_dump`, not ``ast.dump``, whose text depends on the Python
    version (3.12 adds fields such as ``type_params``, 3.13 omits empty ones): the same source
    hashes the same under Python 3.11, 3.12 and 3.13 (``tests/test_engine_hash.py`` pins it).

    >>> normalised_source("'Doc.'\\nX = 1  # why\\n") == normalised_source("X = (\\n    1)\\n")
    True
    >>> normalised_source("X = 1\\n") == normalised_source("X = 2\\n")
    False
    """
    tree = ast.parse(text)
    for node in ast.walk(tree):
        for name in ("body", "orelse", "finalbody"):
            block = getattr(node, name, None)
            if isinstance(block, list):
                setattr(node, name, [s for s in block if not _is_bare_string(s)])
    return _stable_dump(tree)


def _stable_dump(node: object) -> str:
    """A syntax tree as text, the same under every supported Python: each node as its type and its
    named fields, leaving out the fields that are None or empty (the ones versions add or drop)."""
    if isinstance(node, ast.AST):
        fields = [
            f"{name}={_stable_dump(value)}"
            for name, value in ast.iter_fields(node)
            if value is not None and value != []
        ]
        return f"{type(node).__name__}({', '.join(fields)})"
    if isinstance(node, list):
        return "[" + ", ".join(_stable_dump(v) for v in node) + "]"
    return repr(node)


def _is_bare_string(stmt: ast.stmt) -> bool:
    return isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant) and isinstance(stmt.value.value, str)


def _package_dir(pkg: str | Path | None) -> Path:
    return Path(__file__).resolve().parents[1] if pkg is None else Path(pkg)


def _module_file(name: str, pkg: Path) -> Path | None:
    """The source file of module `name`: under `pkg` for the package's own modules, else the
    file of the imported module (None: no source file, e.g. a notebook's ``__main__``)."""
    path: str | Path | None
    if name == PACKAGE or name.startswith(PACKAGE + "."):
        rel = Path(*name.split(".")[1:])
        for path in (pkg / rel / "__init__.py", (pkg / rel).with_suffix(".py")):
            if path.is_file():
                return path
        return None
    module = sys.modules.get(name)
    path = getattr(module, "__file__", None)
    return Path(path) if path and str(path).endswith(".py") and Path(path).is_file() else None


def digest_cache_dir() -> Path:
    """Where the modules' digests are kept: ``build/source-hash`` of the source checkout holding
    this module, else the user's cache folder (``$XDG_CACHE_HOME/bbn/source-hash``)."""
    repo = Path(__file__).resolve().parents[3]
    if (repo / "pyproject.toml").is_file() and (repo / "src" / "bbn").is_dir():
        return repo / "build" / "source-hash"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "bbn" / "source-hash"


#: This module's code, part of every kept digest's key: a change of the normalisation renews them all.
_NORMALISATION = hashlib.sha256(Path(__file__).read_bytes()).digest()


@functools.lru_cache(maxsize=256)
def _parsed(name: str, is_package: bool, source: bytes) -> tuple[bytes, frozenset[str]]:
    """(SHA-256 of the normalised source, names every import statement may load) of module `name`:
    kept on disk under the SHA-256 of the exact inputs (`digest_cache_dir`), computed on a miss."""
    key = hashlib.sha256(b"\0".join([_NORMALISATION, name.encode(), b"%d" % is_package, source])).hexdigest()
    entry = digest_cache_dir() / f"{key}.json"
    try:
        kept = json.loads(entry.read_text())
        return bytes.fromhex(kept["digest"]), frozenset(kept["imports"])
    except (OSError, ValueError, KeyError, TypeError):  # no entry, or an unusable one: compute it
        pass
    digest, imported = _parse(name, is_package, source)
    try:
        entry.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile("w", dir=entry.parent, suffix=".tmp", delete=False) as f:
            json.dump({"module": name, "digest": digest.hex(), "imports": sorted(imported)}, f)
        os.replace(f.name, entry)  # whole or not at all
    except OSError:  # a read-only or missing folder: no cache
        pass
    return digest, imported


def _parse(name: str, is_package: bool, source: bytes) -> tuple[bytes, frozenset[str]]:
    """`_parsed` computed: parse, normalise, hash, and collect the import statements."""
    tree_text = normalised_source(source.decode("utf-8"))
    package = name if is_package else name.rpartition(".")[0]
    imported: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            imported.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            imported.add(module)
            imported.update(f"{module}.{a.name}" for a in node.names)  # `from pkg import module`
    return hashlib.sha256(tree_text.encode()).digest(), frozenset(imported)


def _read(name: str, pkg: Path) -> tuple[bytes, frozenset[str]] | None:
    path = _module_file(name, pkg)
    if path is None:
        return None
    return _parsed(name, path.name == "__init__.py", path.read_bytes())


def import_closure(modules: Iterable[str], pkg: str | Path | None = None) -> list[str]:
    """The modules `modules` can run, sorted: themselves, and every module of the package reached
    by following import statements (in functions too) and parent packages.  A name of `modules`
    outside the package is kept, its imports into the package followed.  `pkg`: the package's
    folder (default: this package; a copy in tests).

    >>> import_closure(["bbn.io.files"])
    ['bbn', 'bbn.io', 'bbn.io.files', 'bbn.io.resources', 'bbn.io.results', 'bbn.io.source']
    """
    pkg = _package_dir(pkg)
    seen: set[str] = set()
    todo = list(modules)
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        parts = name.split(".")
        todo.extend(".".join(parts[:i]) for i in range(1, len(parts)))  # importing a.b.c runs a and a.b
        parsed = _read(name, pkg)
        if parsed is not None:
            todo.extend(m for m in parsed[1] if m == PACKAGE or m.startswith(PACKAGE + "."))
    inside = [m for m in seen if m == PACKAGE or m.startswith(PACKAGE + ".")]
    return sorted(m for m in seen if _module_file(m, pkg) is not None or m not in inside)


def source_hash(modules: Iterable[str], objects: Iterable[object] = (), pkg: str | Path | None = None) -> str:
    """SHA-256 of the code that computes a result: the normalised source (`normalised_source`) of
    every module of ``import_closure(modules + the modules objects are defined in)``.

    `modules`: the modules that compute the result (``bbn.engine.experiments`` for an experiment);
    `objects`: the classes and functions its config names (the agent classes, config classes and
    bandit indices of its agents), registered in the package or outside it.  An object whose
    module has no source file (a class typed into a notebook) enters by its identity, so its
    results are reused within the process only.  `pkg`: the package's folder (default: this
    package; a copy in tests).
    """
    pkg = _package_dir(pkg)
    objects = list(objects)
    names = [*modules, *(o.__module__ for o in objects)]
    h = hashlib.sha256()
    for name in import_closure(names, pkg):
        parsed = _read(name, pkg)
        if parsed is not None:
            h.update(name.encode() + b"\0" + parsed[0])
    for o in objects:
        if _module_file(o.__module__, pkg) is None:
            h.update(f"{o.__module__}.{getattr(o, '__qualname__', o)} without source, object {id(o)}".encode())
    return h.hexdigest()
