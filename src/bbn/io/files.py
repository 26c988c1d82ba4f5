"""Atomic writes, the canonical JSON of config hashes, content hashes of files and arrays,
and the one-line warning: the file primitives every other part of `bbn.io` builds on."""

from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any, Mapping, cast

import numpy as np


def tmp_write(path: Path, write) -> Path:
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
    tmp = tmp_write(path, write)
    try:
        os.replace(tmp, path)  # atomic on POSIX: readers see the old file or the new one
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_npz(path: Path, **arrays: np.ndarray) -> None:
    """``np.savez_compressed`` to a temporary file, then rename: never a partial file."""
    _atomic(Path(path), lambda fh: np.savez_compressed(fh, **cast(dict[str, Any], arrays)))  # no `allow_pickle` key


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write `data` atomically (temporary file, fsync, rename): never a partial file."""
    _atomic(Path(path), lambda fh: fh.write(data))


def atomic_write_text(path: Path, text: str) -> None:
    """Write `text` (UTF-8) atomically."""
    _atomic(Path(path), lambda fh: fh.write(text.encode()))


def canonical_json(obj: Any) -> str:
    """Sorted, compact JSON (the input of config hashes)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def file_sha256(path: str | Path, option: str = "--world") -> str:
    """SHA-256 of a file's bytes (ValueError naming `option` if it cannot be read)."""
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError as exc:
        raise ValueError(f"`{option}` file {path} cannot be read ({exc.strerror or exc})") from None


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


def warn(message: str) -> None:
    """One line on stderr: ``bbn: warning: <message>``."""
    print(f"bbn: warning: {message}", file=sys.stderr, flush=True)
