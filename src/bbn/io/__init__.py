"""Files: atomic writes, verified result files, project paths, hashes, resources.

Every path the package writes by default is resolved, when it is used, from the project
root (`paths`, see `find_root`): the ``BBN_ROOT`` environment variable (or the CLI's
``--root``), else the repository holding the current directory, else the current
directory.  Never from where the package is installed (site-packages), and never frozen
at import: no module holds a path of its own.

A *result* is one ``.npz`` of arrays plus its JSON sidecar.  `write_result` records
a content hash of the arrays (`arrays_hash`) in the sidecar and writes the pair
under an exclusive lock of the folder (both temporary files first, then two
renames); `read_result` reads the pair under a shared lock and accepts it only when
the arrays reproduce that hash (and the sidecar carries the expected config and
engine hashes).  A damaged, truncated, replaced, half-written or hash-less result
is therefore never served: readers raise `DamagedResult` naming the file.

The subpackage has one module per concern: `files` (atomic writes, content hashes, the
one-line warning), `source` (the engine hash), `results` (verified result files) and
`resources` (memory, disk space, and the versions, platform and git state a sidecar records);
this module holds the project paths and re-exports every public name, so
``from bbn import io; io.write_result(...)`` is the one way to use them.
"""

from __future__ import annotations

import functools
import os
import shlex
import tempfile
from pathlib import Path
from typing import Mapping, NamedTuple

from .files import (
    ARRAYS_HASH_KEY,
    arrays_hash,
    atomic_write_bytes,
    atomic_write_npz,
    atomic_write_text,
    canonical_json,
    file_sha256,
    warn,
)
from .resources import (
    CODE_PATHS,
    available_memory,
    check_memory,
    check_room,
    code_state,
    format_bytes,
    package_versions,
    platform_info,
)
from .resources import provenance as _provenance
from .results import (
    CONTENT_HASH_KEY,
    EXTRA_HASH_KEY,
    DamagedResult,
    MissingResult,
    StaleResult,
    UnverifiedResult,
    content_hash,
    read_json_result,
    read_result,
    result_lock,
    verified,
    write_json_result,
    write_result,
)
from .source import import_closure, normalised_source, source_hash

__all__ = [
    "Paths",
    "paths",
    "ROOT_ENV",
    "find_root",
    "set_root",
    "atomic_write_npz",
    "atomic_write_bytes",
    "atomic_write_text",
    "source_hash",
    "import_closure",
    "normalised_source",
    "file_sha256",
    "arrays_hash",
    "ARRAYS_HASH_KEY",
    "EXTRA_HASH_KEY",
    "UnverifiedResult",
    "MissingResult",
    "StaleResult",
    "DamagedResult",
    "read_result",
    "verified",
    "write_result",
    "read_json_result",
    "write_json_result",
    "content_hash",
    "CONTENT_HASH_KEY",
    "result_lock",
    "warn",
    "available_memory",
    "check_memory",
    "check_room",
    "format_bytes",
    "git_commit",
    "code_state",
    "CODE_PATHS",
    "provenance",
    "platform_info",
    "package_versions",
    "check_writable",
    "nonempty_path",
    "canonical_json",
    "output_dirs",
]

#: The environment variable naming the project root explicitly.
ROOT_ENV = "BBN_ROOT"


def find_root(start: str | Path | None = None, environ: Mapping[str, str] | None = None) -> Path:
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


class Paths(NamedTuple):
    """The project's folders, all under `root`."""

    root: Path
    """The project root (`find_root`)."""
    data: Path
    """The committed data, ``root/data`` (only the data steps write it)."""
    figures: Path
    """The committed figures, ``root/figures``."""
    paper: Path
    """The generated tables, ``root/paper``."""
    build: Path
    """Everything else a run writes, ``root/build``."""
    quick: Path
    """The quick preset's data, figures and notebooks (`python -m bbn data --quick`), ``root/build/quick``."""


@functools.lru_cache(maxsize=None)
def _paths_at(root: Path) -> Paths:
    return Paths(root, root / "data", root / "figures", root / "paper", root / "build", root / "build" / "quick")


@functools.lru_cache(maxsize=None)
def _found(explicit: str, cwd: Path) -> Path:
    return find_root(cwd, environ={ROOT_ENV: explicit})


def paths(root: str | Path | None = None) -> Paths:
    """The project's folders (`Paths`), resolved now: under `root`, or by default under the root
    `find_root` gives for the current ``$BBN_ROOT`` and working directory (cached on both, so a
    change of either is seen; ``paths.cache_clear()`` forgets the cache).

    >>> paths("/srv/bbn").data.as_posix()
    '/srv/bbn/data'
    """
    if root is not None:
        return _paths_at(Path(root).expanduser().resolve())
    return _paths_at(_found(os.environ.get(ROOT_ENV, "").strip(), Path.cwd()))


def _cache_clear() -> None:
    _paths_at.cache_clear()
    _found.cache_clear()


paths.cache_clear = _cache_clear  # type: ignore[attr-defined]


def set_root(root: str | Path) -> Path:
    """Make `root` the project root of this process and of the processes it starts (notebook
    kernels inherit it): sets ``$BBN_ROOT``, which `paths` reads when it is called.  No module
    state changes, so nothing resolved earlier needs to be rebound.  Returns the resolved root."""
    resolved = Path(root).expanduser().resolve()
    os.environ[ROOT_ENV] = str(resolved)
    paths.cache_clear()  # type: ignore[attr-defined]  # set above
    return resolved


def git_commit(root: str | Path | None = None) -> str:
    """HEAD commit of the repository at `root` (default: the project root, `paths`);
    ``unknown`` when `root` is not the top folder of a git repository.  Whether the code differs
    from it is `code_state`'s ``code_dirty`` (a sidecar records both, `provenance`)."""
    return code_state(paths().root if root is None else root)["git_commit"] or "unknown"


def provenance(root: str | Path | None = None) -> dict:
    """What a sidecar records of the code and machine that made it (`bbn.io.resources.provenance`):
    ``versions``, ``git_commit`` and ``code_dirty`` of `root` (default: the project root; None outside a git
    checkout) and ``platform``."""
    return _provenance(paths().root if root is None else root)


def check_writable(directory: Path, option: str = "--out", *, named: str | None = None) -> Path:
    """Create `directory` if needed and check a file can be written there (ValueError naming
    `option`, or in the words `named` when no option gave the folder itself)."""
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=directory, prefix=".write-test-"):
            pass
    except OSError as exc:
        what = named or f"`{option}` directory"
        raise ValueError(f"{what} {shlex.quote(str(directory))} cannot be written ({exc.strerror or exc})") from None
    return directory


def nonempty_path(text: str, option: str = "--out") -> Path:
    """`text` as a Path; ValueError naming `option` when it is empty (``Path('')`` is the
    working directory, which nobody means)."""
    if not str(text).strip():
        raise ValueError(f"`{option}` must not be empty")
    return Path(text)


def output_dirs(out: str | Path | None = None) -> tuple[Path, Path]:
    """``(data_dir, figures_dir)``: the project's ``paths().data`` and ``paths().figures`` when `out`
    is None, else ``out/data`` and ``out/figures`` (quick runs and tests write there)."""
    if out is None:
        return paths().data, paths().figures
    out = Path(out)
    return out / "data", out / "figures"
