"""Files: atomic writes, verified result files, project paths, hashes, resources.

Every path the package writes by default is resolved from the project root
(`ROOT`, see `find_root`): the ``BBN_ROOT`` environment variable (or the CLI's
``--root``), else the repository holding the current directory, else the current
directory.  Never from where the package is installed (site-packages).

A *result* is one ``.npz`` of arrays plus its JSON sidecar.  `write_result` records
a content hash of the arrays (`arrays_hash`) in the sidecar and writes the pair
under an exclusive lock of the folder (both temporary files first, then two
renames); `read_result` reads the pair under a shared lock and accepts it only when
the arrays reproduce that hash (and the sidecar carries the expected config and
engine hashes).  A damaged, truncated, replaced, half-written or hash-less result
is therefore never served: readers raise `DamagedResult` naming the file.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Mapping

try:  # POSIX advisory locks; elsewhere the array hash alone guards the pairs
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None  # type: ignore[assignment]

import numpy as np
from . import __version__

__all__ = [
    "ROOT",
    "DATA_DIR",
    "FIGURES_DIR",
    "PAPER_DIR",
    "ROOT_ENV",
    "find_root",
    "set_root",
    "atomic_write_npz",
    "atomic_write_bytes",
    "atomic_write_text",
    "source_hash",
    "engine_files",
    "REPORT_ONLY_MODULES",
    "REPORT_ONLY_PACKAGES",
    "is_report_only",
    "QUICK_ROOT",
    "file_sha256",
    "arrays_hash",
    "ARRAYS_HASH_KEY",
    "UnverifiedResult",
    "MissingResult",
    "StaleResult",
    "DamagedResult",
    "read_result",
    "verified",
    "write_result",
    "result_lock",
    "warn",
    "available_memory",
    "check_memory",
    "check_room",
    "format_bytes",
    "git_commit",
    "package_versions",
    "check_writable",
    "nonempty_path",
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

#: The folder of the quick preset's data, figures and notebooks (`python -m bbn data --quick`).
QUICK_ROOT = ROOT / "build" / "quick"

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


def _tmp_write(path: Path, write) -> Path:
    """`write(fh)` into a new temporary file beside `path` (flushed to disk, the umask's
    permissions): the first half of every atomic write here; the caller renames it."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 would surprise other readers
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return Path(tmp)


def _atomic(path: Path, write) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_write(path, write)
    try:
        os.replace(tmp, path)  # atomic on POSIX: readers see the old file or the new one
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_npz(path: Path, **arrays: np.ndarray) -> None:
    """``np.savez_compressed`` to a temporary file, then rename: never a partial file."""
    _atomic(Path(path), lambda fh: np.savez_compressed(fh, **arrays))


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write `data` atomically (temporary file, fsync, rename): never a partial file."""
    _atomic(Path(path), lambda fh: fh.write(data))


def atomic_write_text(path: Path, text: str) -> None:
    """Write `text` (UTF-8) atomically."""
    _atomic(Path(path), lambda fh: fh.write(text.encode()))


def canonical_json(obj: Any) -> str:
    """Sorted, compact JSON (the input of config hashes)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def engine_files(pkg: str | Path | None = None) -> list[Path]:
    """The package's modules that can change a number: every ``*.py`` below `pkg` (default:
    this package) except the report-only ones (`is_report_only`), in path order."""
    pkg = Path(__file__).resolve().parent if pkg is None else Path(pkg)
    out = []
    for p in sorted(pkg.rglob("*.py")):
        rel = p.relative_to(pkg).as_posix()
        if "__pycache__" in p.parts or is_report_only(rel):
            continue
        out.append(p)
    return out


def source_hash(pkg: str | Path | None = None) -> str:
    """SHA-256 of the engine's source (`engine_files`): relative path and bytes of each file."""
    pkg = Path(__file__).resolve().parent if pkg is None else Path(pkg)
    h = hashlib.sha256()
    for p in engine_files(pkg):
        h.update(p.relative_to(pkg).as_posix().encode() + b"\0")
        h.update(p.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def file_sha256(path: str | Path, option: str = "--world") -> str:
    """SHA-256 of a file's bytes (ValueError naming `option` if it cannot be read)."""
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError as exc:
        raise ValueError(f"`{option}` file {path} cannot be read ({exc.strerror or exc})") from None


# -- verified results -----------------------------------------------------------------------------
#: Sidecar key of the arrays' content hash.
ARRAYS_HASH_KEY = "arrays_sha256"


def arrays_hash(arrays: Mapping[str, np.ndarray]) -> str:
    """SHA-256 of arrays by content: name, dtype, shape and C-order bytes of each, in name order."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}\0{a.dtype.str}\0{a.shape}\0".encode())
        h.update(a.tobytes())
    return h.hexdigest()


class UnverifiedResult(ValueError):
    """A result file that cannot be used as it is; ``path`` names it, ``reason`` says why."""

    def __init__(self, path: Path, reason: str) -> None:
        self.path, self.reason = Path(path), reason
        super().__init__(f"{path} {reason}")


class MissingResult(UnverifiedResult):
    """The data file or its sidecar does not exist."""


class StaleResult(UnverifiedResult):
    """An intact result made from another config or another engine (a normal cache miss)."""


class DamagedResult(UnverifiedResult):
    """A result whose arrays do not reproduce the hash in its sidecar (or cannot be read)."""


@contextmanager
def result_lock(directory: Path, *, shared: bool = False) -> Iterator[None]:
    """An advisory lock (``flock``) on `directory`: shared to read a result, exclusive to write one.

    No lock file is created.  Where locks are unavailable (no ``fcntl``, a file system
    without ``flock``, a folder that cannot be opened) the body runs unlocked: the array
    hash still rejects any mixed pair, at the cost of a recomputation.
    """
    fd = None
    if fcntl is not None:
        try:
            fd = os.open(directory, os.O_RDONLY)
            fcntl.flock(fd, fcntl.LOCK_SH if shared else fcntl.LOCK_EX)
        except OSError:
            if fd is not None:
                os.close(fd)
            fd = None
    try:
        yield
    finally:
        if fd is not None:
            os.close(fd)  # closing the descriptor releases the lock


#: Sidecar key of the array hashes of a result's other files (`write_result`'s `extra`).
EXTRA_HASH_KEY = "extra_arrays_sha256"


def _read_pair(npz: Path, side: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    if not npz.is_file():
        raise MissingResult(npz, "does not exist")
    if not side.is_file():
        raise MissingResult(npz, f"has no sidecar {side.name}")
    try:
        meta = json.loads(side.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DamagedResult(side, f"is not a readable JSON sidecar ({type(exc).__name__})") from None
    if not isinstance(meta, dict):
        raise DamagedResult(side, "is not a JSON object")
    try:
        with np.load(npz, allow_pickle=False) as f:
            arrays = {k: f[k] for k in f.files}
    except Exception as exc:  # BadZipFile, zlib.error, EOFError, ValueError, OSError ...
        raise DamagedResult(npz, f"cannot be read ({type(exc).__name__}): it is truncated or damaged") from None
    return arrays, meta


def read_result(
    npz: str | Path, side: str | Path, expect: Mapping[str, Any] | None = None
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """``(arrays, sidecar)`` of a verified result.

    Raises `MissingResult` (a file is absent), `StaleResult` (the sidecar's values differ
    from `expect`, e.g. ``{"config_hash": ..., "source_hash": ...}``) or `DamagedResult`
    (unreadable, or the arrays do not reproduce the sidecar's `ARRAYS_HASH_KEY`, or the
    sidecar has none).  All are ValueErrors whose message names the file.
    """
    npz, side = Path(npz), Path(side)
    with result_lock(npz.parent, shared=True):
        arrays, meta = _read_pair(npz, side)
    for key, want in (expect or {}).items():
        if meta.get(key) != want:
            raise StaleResult(npz, f"was made with another {key.replace('_', ' ')} ({meta.get(key)!r} in {side.name})")
    recorded = meta.get(ARRAYS_HASH_KEY)
    if recorded is None:
        raise DamagedResult(npz, f"cannot be verified: its sidecar {side.name} records no array hash "
                                 "(written by an older version of bbn)")
    if arrays_hash(arrays) != recorded:
        raise DamagedResult(npz, f"does not match the array hash in its sidecar {side.name} "
                                 "(damaged, replaced or half-written)")
    for name, want in (meta.get(EXTRA_HASH_KEY) or {}).items():  # the other files of the result
        other = npz.parent / name
        try:
            with np.load(other, allow_pickle=False) as f:
                got = arrays_hash({k: f[k] for k in f.files})
        except FileNotFoundError:
            raise MissingResult(npz, f"lacks its file {name}") from None
        except Exception as exc:
            raise DamagedResult(other, f"cannot be read ({type(exc).__name__})") from None
        if got != want:
            raise DamagedResult(other, f"does not match its hash in {side.name} (damaged or replaced)")
    return arrays, meta


def verified(npz: str | Path, side: str | Path, expect: Mapping[str, Any], *,
             warn_damaged: bool = True) -> tuple[dict[str, np.ndarray], dict[str, Any]] | None:
    """The one cache check: `read_result`'s arrays and sidecar when they are a verified result
    matching `expect`; None when missing or stale, and when damaged (then a one-line warning
    naming the file, unless `warn_damaged` is false): the caller recomputes it."""
    try:
        return read_result(npz, side, expect=expect)
    except (MissingResult, StaleResult):
        return None
    except DamagedResult as exc:
        if warn_damaged:
            warn(f"{exc}: recomputing it")
        return None


def write_result(npz: str | Path, side: str | Path, arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any],
                 extra: Mapping[str, Mapping[str, np.ndarray]] | None = None) -> str:
    """Write a result: `arrays` to `npz`, `meta` plus their `arrays_hash` to the JSON `side`.

    `extra`: more ``.npz`` files of the same result, ``{file name in npz's folder: arrays}`` (e.g.
    the world it ran on); the sidecar records each one's array hash (`EXTRA_HASH_KEY`), and
    `read_result` checks them too.  All files are written to temporary files in the folder first
    and renamed only when all are complete (the sidecar last), under an exclusive `result_lock`:
    a failure (ENOSPC, Ctrl-C) leaves the previous result as it was and no temporary file;
    concurrent writers cannot interleave.  An `OSError` is re-raised as a one-line ValueError
    naming the file.  Returns the hash.
    """
    npz, side = Path(npz), Path(side)
    arrays = {k: np.asarray(v) for k, v in arrays.items()}
    digest = arrays_hash(arrays)
    extra = {str(name): {k: np.asarray(v) for k, v in a.items()} for name, a in (extra or {}).items()}
    record = {**meta, ARRAYS_HASH_KEY: digest}
    if extra:
        record[EXTRA_HASH_KEY] = {name: arrays_hash(a) for name, a in extra.items()}
    text = json.dumps(record, indent=2, sort_keys=True, default=str) + "\n"
    tmps: list[Path] = []
    try:
        npz.parent.mkdir(parents=True, exist_ok=True)
        with result_lock(npz.parent):
            targets = [npz.parent / name for name in extra] + [npz, side]
            for name, a in extra.items():
                tmps.append(_tmp_write(npz.parent / name, lambda fh, a=a: np.savez_compressed(fh, **a)))
            tmps.append(_tmp_write(npz, lambda fh: np.savez_compressed(fh, **arrays)))
            tmps.append(_tmp_write(side, lambda fh: fh.write(text.encode())))
            for tmp, target in zip(tmps, targets):  # a reader holds the shared lock: it sees old or new
                os.replace(tmp, target)
    except OSError as exc:
        raise ValueError(f"cannot write {npz}: {exc.strerror or exc} (nothing was written; "
                         "any previous result there is unchanged)") from None
    finally:
        for t in tmps:
            t.unlink(missing_ok=True)
    return digest


def warn(message: str) -> None:
    """One line on stderr: ``bbn: warning: <message>``."""
    print(f"bbn: warning: {message}", file=sys.stderr, flush=True)


# -- resources ------------------------------------------------------------------------------------
def format_bytes(n: float) -> str:
    """``1.5 GB``-style size (powers of 1000)."""
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if abs(n) < 1000 or unit == "PB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} PB"  # pragma: no cover


def available_memory() -> int:
    """Bytes of memory available to this process: ``MemAvailable`` of ``/proc/meminfo`` (else
    the physical memory), capped by a cgroup v2 ``memory.max`` limit when there is one."""
    avail = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                avail = int(line.split()[1]) * 1024
                break
    except (OSError, ValueError, IndexError):
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):  # pragma: no cover
            return 1 << 62
    try:
        limit = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        if limit.isdigit():
            avail = min(avail, int(limit))
    except OSError:
        pass
    return int(avail)


def check_memory(needed: float, what: str, remedy: str) -> None:
    """ValueError (one line, with the estimate) when `needed` bytes exceed `available_memory`."""
    have = available_memory()
    if needed > have:
        raise ValueError(f"{what} needs about {format_bytes(needed)} of memory but {format_bytes(have)} "
                         f"are available: {remedy}")


def check_room(directory: Path, needed: float, option: str = "--out") -> None:
    """ValueError naming `option` when `directory` has less than `needed` bytes free."""
    try:
        free = shutil.disk_usage(directory).free
    except OSError:
        return
    if needed > free:
        raise ValueError(f"`{option}` {directory} has {format_bytes(free)} free but the result needs up to "
                         f"{format_bytes(needed)}")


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


def nonempty_path(text: str, option: str = "--out") -> Path:
    """`text` as a Path; ValueError naming `option` when it is empty (``Path('')`` is the
    working directory, which nobody means)."""
    if not str(text).strip():
        raise ValueError(f"`{option}` must not be empty")
    return Path(text)


def output_dirs(out: str | Path | None = None) -> tuple[Path, Path]:
    """``(data_dir, figures_dir)``: the project's `DATA_DIR` and `FIGURES_DIR` when `out` is None,
    else ``out/data`` and ``out/figures`` (quick runs and tests write there)."""
    if out is None:
        return DATA_DIR, FIGURES_DIR
    out = Path(out)
    return out / "data", out / "figures"
