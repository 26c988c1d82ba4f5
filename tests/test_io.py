"""Atomic writes: an interrupted write leaves neither a partial file nor a temporary one."""

import numpy as np
import pytest

from bbn import io


def test_interrupted_write_leaves_nothing(tmp_path, monkeypatch):
    target = tmp_path / "x.npz"

    def boom(fh, **arrays):
        fh.write(b"partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(KeyboardInterrupt):
        io.atomic_write_npz(target, a=np.zeros(3))
    assert list(tmp_path.iterdir()) == []


def test_interrupted_overwrite_keeps_the_old_file(tmp_path, monkeypatch):
    target = tmp_path / "x.txt"
    io.atomic_write_text(target, "old")
    monkeypatch.setattr(np, "savez_compressed", lambda fh, **a: (_ for _ in ()).throw(OSError("disk full")))
    with pytest.raises(OSError):
        io.atomic_write_npz(tmp_path / "x.txt", a=np.zeros(1))
    assert target.read_text() == "old" and len(list(tmp_path.iterdir())) == 1


def test_source_hash_is_stable():
    assert io.source_hash() == io.source_hash() and len(io.source_hash()) == 64
