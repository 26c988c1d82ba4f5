"""Sweeps on a Dask cluster: joblib's Dask backend on a local cluster of two worker processes gives
the arrays of a one-job run bit for bit (needs the `cluster` extra; skipped without it)."""

import re
import tomllib
from pathlib import Path

import joblib
import numpy as np
import pytest

from bbn.analysis.sweep_grid import default_sweeps
from bbn.analysis.sweeps import run_sweeps

REPO = Path(__file__).resolve().parents[2]


def _pins(path: Path) -> dict[str, str]:
    """name -> version of the exact pins of a requirements file (markers dropped)."""
    out = {}
    for line in path.read_text().splitlines():
        line = line.split(";")[0].strip()
        if line and not line.startswith(("#", "-")):
            name, sep, version = line.partition("==")
            assert sep, f"{path.name}: {line!r} is not an exact pin"
            out[re.sub(r"[-_.]+", "-", name).lower()] = version
    return out


def test_the_cluster_extra_is_pinned_beside_the_environment():
    """The extra's lower bound is below its pins, and the pins add to environment.txt without
    repeating any of its packages (so they cannot disagree with it)."""
    extra = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["optional-dependencies"]["cluster"]
    pins, env = _pins(REPO / "env" / "cluster.txt"), _pins(REPO / "environment.txt")
    assert not pins.keys() & env.keys(), sorted(pins.keys() & env.keys())
    for dep in extra:
        m = re.fullmatch(r"([A-Za-z0-9_.-]+)(?:\[[a-z,]+\])?>=([0-9.]+)", dep)
        assert m, f"{dep!r}: needs a lower bound (name>=version)"
        pinned = tuple(int(x) for x in pins[m.group(1).lower()].split(".")[:2])
        assert pinned >= tuple(int(x) for x in m.group(2).split(".")[:2]), dep
    assert {"dask", "distributed"} <= pins.keys()


def test_a_sweep_on_a_local_dask_cluster_equals_the_one_job_run_bit_for_bit(tmp_path):
    distributed = pytest.importorskip("distributed")
    import dask  # comes with distributed

    sweeps = default_sweeps(quick=True)[::3]  # the four agents, the three settings: about 1 s in one job
    serial = run_sweeps(sweeps, tmp_path / "jobs1", jobs=1, progress=False)
    with (
        dask.config.set({"temporary-directory": str(tmp_path)}),  # the scratch space of each process
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None, host="127.0.0.1"
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        with distributed.get_task_stream(client) as stream, joblib.parallel_config(backend="dask"):
            on_cluster = run_sweeps(sweeps, tmp_path / "dask", jobs=2, progress=False)
        workers = set(client.scheduler_info()["workers"])
    assert cluster.status.name == "closed"
    # the batches ran in the cluster's worker processes, not in this one
    ran = {task["worker"] for task in stream.data}
    assert stream.data and ran <= workers, (ran, workers)
    for a, b in zip(serial, on_cluster):
        assert a.computed and b.computed and a.sweep == b.sweep
        got, want = b.arrays(), a.arrays()
        assert got.keys() == want.keys()
        for k in want.keys() - {"cell_wall_time_s"}:  # a wall time is not a result
            assert np.array_equal(got[k], want[k]) and got[k].dtype == want[k].dtype, (a.sweep.name, k)
