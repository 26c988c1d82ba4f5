"""The engine hash: which package modules can change a number, and the SHA-256 of their source.

The rule is on layers, not on a list: every module below the package is hashed except the
report-only ones (`is_report_only`), so a module added later is hashed without a list to edit.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

#: What cannot change a number in a result file: the subpackage `bbn.report` (figures, tables,
#: benchmarks, the notebook executor) and the top modules that parse the command line into a
#: config (which is hashed itself).  Every *other* module of the package, present or future,
#: is part of the engine hash (`source_hash`): the rule is on layers, so it cannot drift.
REPORT_ONLY_PACKAGES = ("report",)
REPORT_ONLY_MODULES = ("__main__.py", "cli.py")


def is_report_only(rel: str) -> bool:
    """Whether the package file at relative POSIX path `rel` is outside the engine hash.

    >>> [is_report_only(r) for r in ("report/plots.py", "cli.py", "analysis/claims.py")]
    [True, True, False]
    """
    return rel in REPORT_ONLY_MODULES or rel.split("/", 1)[0] in REPORT_ONLY_PACKAGES



def engine_files(pkg: str | Path | None = None) -> list[Path]:
    """The package's modules that can change a number: every ``*.py`` below `pkg` (default:
    this package) except the report-only ones (`is_report_only`), in path order."""
    pkg = Path(__file__).resolve().parents[1] if pkg is None else Path(pkg)
    out = []
    for p in sorted(pkg.rglob("*.py")):
        rel = p.relative_to(pkg).as_posix()
        if "__pycache__" in p.parts or is_report_only(rel):
            continue
        out.append(p)
    return out


def source_hash(pkg: str | Path | None = None) -> str:
    """SHA-256 of the engine's source (`engine_files`): relative path and bytes of each file."""
    pkg = Path(__file__).resolve().parents[1] if pkg is None else Path(pkg)
    h = hashlib.sha256()
    for p in engine_files(pkg):
        h.update(p.relative_to(pkg).as_posix().encode() + b"\0")
        h.update(p.read_bytes())
        h.update(b"\0")
    return h.hexdigest()

