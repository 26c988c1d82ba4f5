"""Files: atomic writes, data files with JSON sidecars, project paths, hashes.

Every path the package writes by default is resolved from the project root
(`ROOT`, see `find_root`): the ``BBN_ROOT`` environment variable (or the CLI's
``--root``), else the repository holding the current directory, else the current
directory.  Never from where the package is installed (site-packages).
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "ROOT",
    "DATA_DIR",
    "FIGURES_DIR",
    "PAPER_DIR",
    "ROOT_ENV",
    "find_root",
    "set_root",
    "atomic_write_npz",
    "atomic_write_text",
    "source_hash",
    "git_commit",
    "package_versions",
    "check_writable",
    "canonical_json",
    "output_dirs",
]

#: The environment variable naming the project root explicitly.
ROOT_ENV = "BBN_ROOT"


def find_root(start: str | Path | None = None, environ: dict[str, str] | None = None) -> Path:
    """The project root: ``$BBN_ROOT`` if set; else the nearest folder at or above
    `start` (default: the current directory) holding both ``pyproject.toml`` and
    ``data/`` (a checkout of this repository); else `start` itself.

    >>> find_root("/", environ={"BBN_ROOT": "/srv/bbn"}).as_posix()
    '/srv/bbn'
    """
    environ = os.environ if environ is None else environ
    explicit = environ.get(ROOT_ENV, "").strip()
    if explicit:
        return Path(explicit).expanduser().resolve()
    here = Path.cwd() if start is None else Path(start)
    here = here.resolve()
    for folder in (here, *here.parents):
        if (folder / "pyproject.toml").is_file() and (folder / "data").is_dir():
            return folder
    return here


def set_root(root: str | Path) -> Path:
    """Make `root` the project root: `ROOT`, `DATA_DIR`, `FIGURES_DIR`, `PAPER_DIR` and
    ``$BBN_ROOT`` (so notebook kernels started from here inherit it).  Code that read
    the old values at import (default arguments) keeps them: pass paths explicitly there."""
    global ROOT, DATA_DIR, FIGURES_DIR, PAPER_DIR
    ROOT = Path(root).expanduser().resolve()
    DATA_DIR, FIGURES_DIR, PAPER_DIR = ROOT / "data", ROOT / "figures", ROOT / "paper"
    os.environ[ROOT_ENV] = str(ROOT)
    return ROOT


#: The project root, resolved once at import by `find_root` (`set_root` changes it).
ROOT = find_root()
DATA_DIR = ROOT / "data"
FIGURES_DIR = ROOT / "figures"
PAPER_DIR = ROOT / "paper"

#: Modules whose code decides the numbers in data files (a change invalidates the cache).
ENGINE_MODULES = ("mdp.py", "gridworld.py", "schedules.py", "equations.py", "runner.py", "klucb.py", "sparse.py", "agents")


def _atomic(path: Path, write) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 would surprise other readers
        os.replace(tmp, path)  # atomic on POSIX: readers see the old file or the new one
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_npz(path: Path, **arrays: np.ndarray) -> None:
    """``np.savez_compressed`` to a temporary file, then rename: never a partial file."""
    _atomic(Path(path), lambda fh: np.savez_compressed(fh, **arrays))


def atomic_write_text(path: Path, text: str) -> None:
    """Write `text` (UTF-8) atomically."""
    _atomic(Path(path), lambda fh: fh.write(text.encode()))


def canonical_json(obj: Any) -> str:
    """Sorted, compact JSON (the input of config hashes)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def source_hash() -> str:
    """SHA-256 of the engine's source files (`ENGINE_MODULES`), in path order."""
    pkg = Path(__file__).resolve().parent
    h = hashlib.sha256()
    files: list[Path] = []
    for name in ENGINE_MODULES:
        p = pkg / name
        files.extend(sorted(p.rglob("*.py")) if p.is_dir() else [p])
    for p in files:
        if p.exists():
            h.update(p.relative_to(pkg).as_posix().encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def git_commit(root: str | Path | None = None) -> str:
    """HEAD commit of the repository at `root` (default `ROOT`, the project root resolved
    above), with ``-dirty`` when its tree has changes; ``unknown`` when `root` is not the top
    folder of a git repository (a folder inside someone else's repository is not this one)."""
    root = str(Path(ROOT if root is None else root).resolve())
    try:
        top = subprocess.run(
            ["git", "-C", root, "rev-parse", "--show-toplevel"], capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()
        if Path(top).resolve() != Path(root):
            return "unknown"
        head = subprocess.run(
            ["git", "-C", root, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", root, "status", "--porcelain", "--untracked-files=no"],
            capture_output=True, text=True, timeout=10,
        ).stdout.strip()
        return head + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def package_versions() -> dict[str, str]:
    """Versions of Python and the numerical packages the results depend on."""
    import scipy

    from . import __version__

    return {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__, "bbn": __version__}


def check_writable(directory: Path, option: str = "--out") -> Path:
    """Create `directory` if needed and check a file can be written there (ValueError naming `option`)."""
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=directory, prefix=".write-test-"):
            pass
    except OSError as exc:
        raise ValueError(f"`{option}` directory {directory} cannot be written ({exc.strerror or exc})") from None
    return directory


def output_dirs(out: str | Path | None = None) -> tuple[Path, Path]:
    """``(data_dir, figures_dir)``: the project's `DATA_DIR` and `FIGURES_DIR` when `out` is None,
    else ``out/data`` and ``out/figures`` (quick runs and tests write there)."""
    if out is None:
        return DATA_DIR, FIGURES_DIR
    out = Path(out)
    return out / "data", out / "figures"
