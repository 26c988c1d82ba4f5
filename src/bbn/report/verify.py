"""The reproduction check: regenerated results against the committed ones, by one stated rule.

``make verify`` regenerates everything as ``make figures`` does, into a scratch folder
(``make figures OUT=build/verify``: ``DIR/data``, ``DIR/figures``, ``DIR/notebooks`` and the
generated tables at ``DIR/<table>.md``), then runs::

    python -m bbn.report.verify --compare COMMITTED_ROOT SCRATCH_ROOT [--arrays]

which compares, without computing anything:

- every ``.npz`` under ``data/`` (``data/external/``, the inputs taken from elsewhere, is not
  regenerated and not compared), array by array by the rule of `bbn.report.compare`;
- the generated tables (`GENERATED_TABLES`, the files of ``paper/`` marked "do not edit by
  hand"), as text with their hash columns masked (`bbn.report.compare.mask_hashes`; no table
  carries a timing).  A tree's tables are read from ``ROOT/paper/`` when it has one (the
  repository), else from ``ROOT/`` (the layout of ``OUT=DIR``).

It prints one line per result (``identical``, ``within tolerance (max rel diff ...)``,
``DIFFERS: <what> (<how much>)``, ``missing`` or ``extra``) and a summary line, and exits with
status 0 only when every result agrees (1 otherwise; 2 on bad arguments).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from .compare import compare_npz, compare_text, file_verdict

__all__ = ["GENERATED_TABLES", "EXCLUDED", "Result", "data_files", "table_path", "compare_trees", "summary", "main"]

#: The tables the notebooks write (``paper/<name>`` in place, ``OUT/<name>`` with ``OUT=DIR``).
GENERATED_TABLES = ("claims.md", "sensitivity.md", "c_map.md", "crossval.md")
#: Folders of ``data/`` that hold inputs, not results: neither regenerated nor compared.
EXCLUDED = ("external",)


@dataclass(frozen=True)
class Result:
    """The verdict of one result file: `what` (its path under the tree), `status` (``identical``,
    ``within tolerance``, ``differs``, ``missing``, ``extra``), the phrase printed, and the
    per-array verdicts."""

    what: str
    status: str
    text: str
    arrays: tuple = ()

    @property
    def agrees(self) -> bool:
        return self.status in ("identical", "within tolerance")


def data_files(root: Path) -> dict[str, Path]:
    """``{path under data/: file}`` of every ``.npz`` result in ``root/data`` (not `EXCLUDED`)."""
    data = Path(root) / "data"
    return {
        p.relative_to(data).as_posix(): p
        for p in sorted(data.rglob("*.npz"))
        if p.relative_to(data).parts[0] not in EXCLUDED
    }


def table_path(root: Path, name: str) -> Path:
    """Where tree `root` keeps the generated table `name`: ``root/paper/name`` when ``root/paper``
    exists (the repository), else ``root/name`` (a ``make figures OUT=DIR`` folder)."""
    root = Path(root)
    return root / "paper" / name if (root / "paper").is_dir() else root / name


def compare_trees(committed: Path, regenerated: Path) -> list[Result]:
    """One `Result` per data file and generated table of either tree, data first, in path order."""
    old, new = data_files(committed), data_files(regenerated)
    out = []
    for rel in sorted(set(old) | set(new)):
        what = f"data/{rel}"
        if rel not in new:
            out.append(Result(what, "missing", "missing (committed, not regenerated)"))
        elif rel not in old:
            out.append(Result(what, "extra", "extra (regenerated, not committed)"))
        else:
            verdicts = compare_npz(old[rel], new[rel], rel)
            status, text = file_verdict(verdicts)
            out.append(Result(what, status, text, tuple(verdicts)))
    for name in GENERATED_TABLES:
        a, b = table_path(committed, name), table_path(regenerated, name)
        what = f"paper/{name}"
        if not a.is_file() and not b.is_file():
            continue
        if not b.is_file():
            out.append(Result(what, "missing", "missing (committed, not regenerated)"))
        elif not a.is_file():
            out.append(Result(what, "extra", "extra (regenerated, not committed)"))
        else:
            v = compare_text(name, a.read_text(), b.read_text())
            out.append(Result(what, v.status, v.text() if v.status == "identical" else f"DIFFERS: {v.detail}", (v,)))
    return out


def summary(results: Sequence[Result]) -> str:
    """``verify: 143 identical, 12 within tolerance, 0 differ`` (and the missing and extra files, if any)."""
    count = {
        s: sum(r.status == s for r in results) for s in ("identical", "within tolerance", "differs", "missing", "extra")
    }
    line = (
        f"verify: {count['identical']} identical, {count['within tolerance']} within tolerance, "
        f"{count['differs']} differ"
    )
    return line + "".join(f", {count[s]} {s}" for s in ("missing", "extra") if count[s])


def _made_on(root: Path) -> str:
    """The platform recorded by the tree's stationary experiment (or that none is recorded)."""
    try:
        meta = json.loads((Path(root) / "data" / "stationary.json").read_text())
    except (OSError, ValueError):
        return "no data/stationary.json"
    p = meta.get("platform")
    if not isinstance(p, dict):
        return "platform not recorded"
    blas = ", ".join(f"{b.get('internal_api')} {b.get('version')} {b.get('architecture')}" for b in p.get("blas") or [])
    return f"{p.get('cpu')} ({p.get('machine')}, {p.get('os')}; BLAS: {blas or 'unknown'})"


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m bbn.report.verify",
        description=(
            "Compare the results of two trees (a repository, or a `make figures OUT=DIR` folder): every .npz "
            "under data/ by the rule of bbn.report.compare, and the generated tables as text. `make verify` "
            "regenerates everything into build/verify first, then runs this."
        ),
    )
    ap.add_argument(
        "--compare",
        nargs=2,
        metavar=("COMMITTED_ROOT", "SCRATCH_ROOT"),
        required=True,
        help="the tree of the committed results (usually .) and the regenerated one",
    )
    ap.add_argument("--arrays", action="store_true", help="also print the verdict of every array")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    committed, regenerated = (Path(p) for p in args.compare)
    for p in (committed, regenerated):
        if not (p / "data").is_dir():
            print(f"python -m bbn.report.verify: `--compare` {p} has no data/ folder", file=sys.stderr)
            return 2
    t0 = time.perf_counter()
    print(f"# committed:   {committed} (made on {_made_on(committed)})")
    print(f"# regenerated: {regenerated} (made on {_made_on(regenerated)})")
    results = compare_trees(committed, regenerated)
    if not results:
        print(
            f"python -m bbn.report.verify: no result files under {committed}/data or {regenerated}/data",
            file=sys.stderr,
        )
        return 2
    for r in results:
        print(f"{r.what}: {r.text}")
        if args.arrays:
            for v in r.arrays:
                print(f"    {v.name}: {v.text()}" + (f"  [{v.rule.kind}: {v.rule.label}]" if v.rule else ""))
    print(f"{summary(results)} ({time.perf_counter() - t0:.1f} s)")
    return 0 if all(r.agrees for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
