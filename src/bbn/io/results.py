"""Verified results: one ``.npz`` of arrays plus its JSON sidecar, written and read under a lock.

`write_result` records the arrays' content hash (`arrays_hash`) in the sidecar and writes the
pair under an exclusive lock of the folder (all temporary files first, then the renames);
`read_result` reads the pair under a shared lock and accepts it only when the arrays reproduce
that hash (and the sidecar carries the expected config and engine hashes).  A small result can
also be one JSON file alone that carries the hash of its own content (`write_json_result`,
`read_json_result`).  `verified` is the one cache check of both kinds.
"""

from __future__ import annotations

import hashlib
import json
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Mapping, cast

try:  # POSIX advisory locks; elsewhere the array hash alone guards the pairs
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None  # type: ignore[assignment]

import numpy as np

from .files import ARRAYS_HASH_KEY, arrays_hash, atomic_write_text, canonical_json, tmp_write, warn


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
        raise DamagedResult(
            npz,
            f"cannot be verified: its sidecar {side.name} records no array hash (written by an older version of bbn)",
        )
    if arrays_hash(arrays) != recorded:
        raise DamagedResult(
            npz, f"does not match the array hash in its sidecar {side.name} (damaged, replaced or half-written)"
        )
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


def verified(
    npz: str | Path | None, side: str | Path, expect: Mapping[str, Any], *, warn_damaged: bool = True
) -> tuple[dict[str, np.ndarray], dict[str, Any]] | None:
    """The one cache check: `read_result`'s arrays and sidecar when they are a verified result
    matching `expect`; None when missing or stale, and when damaged (then a one-line warning
    naming the file, unless `warn_damaged` is false): the caller recomputes it.

    `npz` None: the result is the JSON file `side` alone (`read_json_result`); the arrays are then
    ``{}``."""
    try:
        if npz is None:
            return {}, read_json_result(side, expect=expect)
        return read_result(npz, side, expect=expect)
    except (MissingResult, StaleResult):
        return None
    except DamagedResult as exc:
        if warn_damaged:
            warn(f"{exc}: recomputing it")
        return None


#: Key of a JSON result's SHA-256 of its own content (`write_json_result`).
CONTENT_HASH_KEY = "content_sha256"


def content_hash(obj: Mapping[str, Any]) -> str:
    """SHA-256 of the canonical JSON of `obj` without its `CONTENT_HASH_KEY`."""
    body = {k: v for k, v in obj.items() if k != CONTENT_HASH_KEY}
    return hashlib.sha256(canonical_json(body).encode()).hexdigest()


def read_json_result(side: str | Path, expect: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The content of a JSON result written by `write_json_result`.

    Raises `MissingResult` (no file), `DamagedResult` (not readable JSON, or its content does
    not reproduce its recorded `CONTENT_HASH_KEY`) or `StaleResult` (a value differs from
    `expect`); all name the file.
    """
    side = Path(side)
    try:
        meta = json.loads(side.read_text())
    except FileNotFoundError:
        raise MissingResult(side, "does not exist") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        raise DamagedResult(side, "is not readable JSON") from None
    if not isinstance(meta, dict) or meta.get(CONTENT_HASH_KEY) != content_hash(meta):
        raise DamagedResult(side, "does not match its content hash (damaged or edited)")
    for key, want in (expect or {}).items():
        if meta.get(key) != want:
            raise StaleResult(side, f"was made with another {key.replace('_', ' ')} ({meta.get(key)!r})")
    return meta


def write_json_result(path: str | Path, obj: Mapping[str, Any]) -> None:
    """Write a JSON result with the SHA-256 of its own content (checked by `read_json_result`)."""
    obj = json.loads(json.dumps(obj, default=str))  # the values as they will be read back
    atomic_write_text(
        Path(path), json.dumps({**obj, CONTENT_HASH_KEY: content_hash(obj)}, indent=2, sort_keys=True) + "\n"
    )


def write_result(
    npz: str | Path,
    side: str | Path,
    arrays: Mapping[str, np.ndarray],
    meta: Mapping[str, Any],
    extra: Mapping[str, Mapping[str, np.ndarray]] | None = None,
) -> str:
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
                tmps.append(tmp_write(npz.parent / name, lambda fh, a=a: np.savez_compressed(fh, **a)))
            tmps.append(tmp_write(npz, lambda fh: np.savez_compressed(fh, **cast(dict[str, Any], arrays))))
            tmps.append(tmp_write(side, lambda fh: fh.write(text.encode())))
            for tmp, target in zip(tmps, targets):  # a reader holds the shared lock: it sees old or new
                os.replace(tmp, target)
    except OSError as exc:
        raise ValueError(
            f"cannot write {npz}: {exc.strerror or exc} (nothing was written; any previous result there is unchanged)"
        ) from None
    finally:
        for t in tmps:
            t.unlink(missing_ok=True)
    return digest
