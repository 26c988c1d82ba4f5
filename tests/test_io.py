"""Atomic writes: an interrupted write leaves neither a partial file nor a temporary one;
verified results: arrays and sidecar are one unit (see also tests/test_faults.py)."""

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
    engine = ["bbn.engine.experiments"]
    assert io.source_hash(engine) == io.source_hash(engine) and len(io.source_hash(engine)) == 64


def test_arrays_hash_sees_names_dtypes_shapes_and_values():
    a = {"x": np.arange(6.0)}
    h = io.arrays_hash(a)
    assert h == io.arrays_hash({"x": np.arange(6.0)})
    for other in (
        {"y": np.arange(6.0)},
        {"x": np.arange(6)},
        {"x": np.arange(6.0).reshape(2, 3)},
        {"x": np.r_[np.arange(5.0), 6.0]},
        {"x": np.arange(6.0), "z": np.zeros(0)},
    ):
        assert io.arrays_hash(other) != h


def test_write_then_read_result_round_trips(tmp_path):
    arrays = {"a": np.arange(4.0), "names": np.array(["u", "v"])}
    digest = io.write_result(tmp_path / "r.npz", tmp_path / "r.json", arrays, {"config_hash": "c"})
    got, meta = io.read_result(tmp_path / "r.npz", tmp_path / "r.json", expect={"config_hash": "c"})
    assert meta[io.ARRAYS_HASH_KEY] == digest and all(np.array_equal(got[k], arrays[k]) for k in arrays)
    with pytest.raises(io.StaleResult, match="config hash"):
        io.read_result(tmp_path / "r.npz", tmp_path / "r.json", expect={"config_hash": "other"})
    with pytest.raises(io.MissingResult):
        io.read_result(tmp_path / "nope.npz", tmp_path / "nope.json")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json", "r.npz"]
