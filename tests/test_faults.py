"""Fault injection: a result is never silently wrong, and every bad input or fault gets one line.

Each class of fault is simulated on tiny runs (2 runs x 20 steps of one agent):

- a damaged cache (truncated, bit-flipped, foreign, hash-less data files);
- a world file rewritten in place;
- an engine edit (every engine module, in a copy of the package);
- a kill between the writes of a result, and inside the writer;
- two concurrent writer processes;
- every non-finite, out-of-range and wrong-type value of every registered agent's fields;
- a full disk (a writer raising ``OSError(ENOSPC)``), and too little room before the work;
- a too-large request (memory estimated before anything is allocated);
- bad notebook input and unwritable notebook output;
- Ctrl-C (exit 130, one line) and a closed output pipe.

Each test checks the message (one line), the exit status, and what is left on disk.
"""

import errno
import json
import math
import multiprocessing as mp
import os
import shutil
import signal
import subprocess
import sys
import time
import typing
from dataclasses import fields
from pathlib import Path

import nbformat
import numpy as np
import pytest

from bbn import cli, io
from bbn.agents import REGISTRY, make_config
from bbn.agents.base import field_ranges, parse_range
from bbn.analysis import sweep_files, sweeps
from bbn.engine import experiments
from bbn.engine.config import ExperimentConfig
from bbn.report import notebooks

TINY = ("--runs", "2", "--steps", "20", "--agents", "bbn")
SRC = Path(io.__file__).resolve().parents[2]


def bbn(capsys, *argv):
    """``python -m bbn`` in-process: (exit status, stdout, stderr)."""
    rc = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def one_line(err: str, prefix: str = "bbn: error:") -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(prefix), err
    return lines[0]


def files(d: Path) -> list[str]:
    return sorted(p.name for p in Path(d).rglob("*") if p.is_file())


def run_tiny(capsys, out, *extra):
    return bbn(capsys, "run", "stationary", *TINY, "--out", out, *extra)


def arrays_of(npz):
    with np.load(npz) as f:
        return {k: f[k] for k in f.files}


def same_arrays(a, b):
    return sorted(a) == sorted(b) and all(np.array_equal(a[k], b[k]) for k in a)


def subprocess_env():
    return {**os.environ, "PYTHONPATH": str(SRC), "MPLBACKEND": "Agg"}


# --- a damaged cache -------------------------------------------------------------------------------
@pytest.fixture
def good_result(tmp_path, capsys):
    rc, out, _ = run_tiny(capsys, tmp_path)
    assert rc == 0 and "wrote" in out
    npz = tmp_path / "stationary.npz"
    return tmp_path, npz, arrays_of(npz)


def _truncate(npz):
    data = npz.read_bytes()
    npz.write_bytes(data[: len(data) // 2])


def _flip(npz):
    data = bytearray(npz.read_bytes())
    data[len(data) // 2] ^= 0x10
    npz.write_bytes(bytes(data))


def _drop_hash(npz):
    side = npz.with_suffix(".json")
    meta = json.loads(side.read_text())
    del meta[io.ARRAYS_HASH_KEY]  # as the sidecars written before results were verified
    side.write_text(json.dumps(meta))


@pytest.mark.parametrize("damage", [_truncate, _flip, _drop_hash], ids=["truncated", "bit-flipped", "no-hash"])
def test_a_damaged_result_is_recomputed_with_a_warning(good_result, capsys, damage):
    out_dir, npz, original = good_result
    damage(npz)
    with pytest.raises(ValueError, match=r"stationary\.npz.*recompute it with `python -m bbn run stationary"):
        experiments.load("stationary", out_dir)
    rc, out, err = run_tiny(capsys, out_dir)
    line = one_line(err, "bbn: warning:")
    assert rc == 0 and "wrote" in out and "up to date" not in out
    assert str(npz) in line and "recomputing" in line
    assert same_arrays(experiments.load("stationary", out_dir)[0], original)  # the right numbers again
    rc, out, err = run_tiny(capsys, out_dir)
    assert rc == 0 and "up to date" in out and err == ""
    assert files(out_dir) == ["stationary.json", "stationary.npz", "stationary.world.npz"]


def test_a_foreign_npz_beside_the_sidecar_is_not_reused(tmp_path, capsys):
    other = tmp_path / "seed1"
    assert run_tiny(capsys, other, "--seed", "1")[0] == 0
    assert run_tiny(capsys, tmp_path)[0] == 0
    original = arrays_of(tmp_path / "stationary.npz")
    shutil.copy(other / "stationary.npz", tmp_path / "stationary.npz")  # seed-1 arrays, seed-0 sidecar
    rc, out, err = run_tiny(capsys, tmp_path)
    assert rc == 0 and "wrote" in out and "does not match the array hash" in one_line(err, "bbn: warning:")
    assert same_arrays(arrays_of(tmp_path / "stationary.npz"), original)


def test_a_damaged_sweep_file_is_recomputed_and_not_loaded(tmp_path, capsys):
    sw = sweeps.Sweep("stationary", "bbn", {"C": (5.0,)}, n_runs=2, n_steps=20)
    first = sweeps.run_sweeps([sw], tmp_path, progress=False)[0]
    npz, side = sweep_files.sweep_paths(sw.name, tmp_path)
    assert io.ARRAYS_HASH_KEY in json.loads(side.read_text())
    _flip(npz)
    with pytest.raises(ValueError, match=str(npz)):
        sweeps.load_sweep_file(npz)
    with pytest.raises(ValueError, match="no up-to-date data"):
        sweep_files.load_sweep(sw, tmp_path)
    capsys.readouterr()
    again = sweeps.run_sweeps([sw], tmp_path, progress=False)[0]
    assert again.computed and str(npz) in one_line(capsys.readouterr().err, "bbn: warning:")
    assert np.array_equal(again.mean("cum_reward_final"), first.mean("cum_reward_final"))
    assert not sweeps.run_sweeps([sw], tmp_path, progress=False)[0].computed


# --- a changed world file ---------------------------------------------------------------------------
def test_a_world_rewritten_in_place_is_not_reused(tmp_path, capsys):
    world = tmp_path / "w.npz"
    assert bbn(capsys, "world", "--seed", "4", "--out", world)[0] == 0
    args = ("run", "stationary", *TINY, "--world", world, "--out", tmp_path / "d")
    assert bbn(capsys, *args)[0] == 0
    h1 = json.loads((tmp_path / "d" / "stationary.json").read_text())["config_hash"]
    assert "up to date" in bbn(capsys, *args)[1]
    assert bbn(capsys, "world", "--seed", "5", "--out", world)[0] == 0  # same path, other content
    rc, out, _ = bbn(capsys, *args)
    meta = json.loads((tmp_path / "d" / "stationary.json").read_text())
    assert rc == 0 and "wrote" in out and meta["config_hash"] != h1
    assert meta["world_sha256"] == io.file_sha256(world)


# --- an engine edit (which edits change the engine hash: tests/test_engine_hash.py) ------------------
def test_an_engine_edit_invalidates_the_cache(good_result, capsys, monkeypatch):
    out_dir, _, _ = good_result
    monkeypatch.setattr(io, "source_hash", lambda *args, **kwargs: "edited")
    rc, out, err = run_tiny(capsys, out_dir)
    assert rc == 0 and "wrote" in out and err == ""  # stale, not damaged: recomputed silently


# --- a kill between writes, and inside the writer ---------------------------------------------------
def test_a_kill_between_the_two_renames_is_caught_on_reuse(tmp_path, capsys, monkeypatch):
    assert run_tiny(capsys, tmp_path, "--seed", "1")[0] == 0
    seed1 = arrays_of(tmp_path / "stationary.npz")
    real, calls = os.replace, []

    def replace(src, dst):
        calls.append(dst)
        if len(calls) == 3:  # the world file and the npz are renamed, the sidecar not yet
            raise KeyboardInterrupt
        real(src, dst)

    monkeypatch.setattr(io.os, "replace", replace)
    rc, _, err = run_tiny(capsys, tmp_path)  # seed 0: interrupted between the renames
    assert rc == 130 and one_line(err, "bbn: interrupted")
    monkeypatch.setattr(io.os, "replace", real)
    assert files(tmp_path) == ["stationary.json", "stationary.npz", "stationary.world.npz"]  # no temporary file left
    assert not same_arrays(arrays_of(tmp_path / "stationary.npz"), seed1)  # a mixed pair on disk ...
    rc, out, err = run_tiny(capsys, tmp_path, "--seed", "1")
    assert rc == 0 and "wrote" in out and "recomputing" in one_line(err, "bbn: warning:")  # ... never reused
    assert same_arrays(arrays_of(tmp_path / "stationary.npz"), seed1)


@pytest.mark.parametrize(
    "exc", [KeyboardInterrupt, OSError(errno.ENOSPC, "No space left on device")], ids=["interrupt", "enospc"]
)
@pytest.mark.parametrize("which", [1, 2], ids=["npz", "sidecar"])
def test_a_failure_inside_the_writer_keeps_the_old_pair(good_result, capsys, monkeypatch, exc, which):
    out_dir, npz, original = good_result
    before = {p: p.read_bytes() for p in (npz, npz.with_suffix(".json"))}
    real, calls = io.results.tmp_write, []

    def tmp_write(path, write):
        calls.append(path)
        if len(calls) == which:

            def failing(fh):
                fh.write(b"partial")
                raise exc

            return real(path, failing)
        return real(path, write)

    monkeypatch.setattr(io.results, "tmp_write", tmp_write)  # what write_result calls
    rc, out, err = run_tiny(capsys, out_dir, "--seed", "3")
    if isinstance(exc, OSError):
        line = one_line(err)
        assert rc == 2 and "No space left on device" in line and "nothing was written" in line
    else:
        assert rc == 130 and one_line(err, "bbn: interrupted")
    assert {p: p.read_bytes() for p in before} == before  # the previous result, untouched
    assert files(out_dir) == ["stationary.json", "stationary.npz", "stationary.world.npz"]
    assert same_arrays(experiments.load("stationary", out_dir)[0], original)


def test_interrupt_during_the_computation_leaves_nothing(tmp_path, capsys, monkeypatch):
    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(experiments, "run_experiment", interrupted)
    rc, _, err = run_tiny(capsys, tmp_path)
    assert rc == 130 and one_line(err, "bbn: interrupted") and files(tmp_path) == []


# --- concurrent writers -----------------------------------------------------------------------------
def _writer(directory: str, tag: int, n: int) -> None:
    real = os.replace

    def slow_replace(src, dst):  # widen the window between the two renames
        real(src, dst)
        time.sleep(0.003)

    io.os.replace = slow_replace
    d = Path(directory)
    for i in range(n):
        arrays = {"x": np.full(1000, tag * 1000 + i, dtype=float)}
        io.write_result(d / "r.npz", d / "r.json", arrays, {"tag": tag, "i": i})


def _reader(directory: str, done, q) -> None:
    d, bad = Path(directory), 0
    while not done.is_set():  # read as long as the writers write
        try:
            arrays, meta = io.read_result(d / "r.npz", d / "r.json")
            bad += arrays["x"][0] != meta["tag"] * 1000 + meta["i"]
        except io.MissingResult:
            pass
        except io.DamagedResult:
            bad += 1
    q.put(bad)


@pytest.mark.slow  # over ~10 s: not in the quick selection
def test_two_concurrent_writer_processes_never_leave_a_mixed_pair(tmp_path):
    ctx = mp.get_context("forkserver")  # not fork: the test process may be multi-threaded (Python >= 3.12 warns)
    q = ctx.Queue()
    done = ctx.Event()
    writers = [ctx.Process(target=_writer, args=(str(tmp_path), tag, 30)) for tag in (1, 2)]
    reader = ctx.Process(target=_reader, args=(str(tmp_path), done, q))
    for p in (*writers, reader):
        p.start()
    for p in writers:
        p.join(60)
        assert p.exitcode == 0
    done.set()
    reader.join(60)
    assert reader.exitcode == 0
    assert q.get(timeout=10) == 0  # no reader ever saw arrays and sidecar of different writes
    arrays, meta = io.read_result(tmp_path / "r.npz", tmp_path / "r.json")
    assert arrays["x"][0] == meta["tag"] * 1000 + meta["i"] and meta["i"] == 29
    assert files(tmp_path) == ["r.json", "r.npz"]


@pytest.mark.slow  # over ~10 s: not in the quick selection
def test_two_concurrent_cli_runs_leave_a_verified_result(tmp_path):
    cmd = [sys.executable, "-m", "bbn", "run", "stationary", *TINY, "--out", str(tmp_path), "--quiet"]
    procs = [
        subprocess.Popen([*cmd, "--seed", s], env=subprocess_env(), stderr=subprocess.PIPE, text=True)
        for s in ("0", "1")
    ]
    for p in procs:
        assert p.wait(120) == 0, p.stderr.read()
    arrays, meta = experiments.load("stationary", tmp_path)  # verified: arrays and sidecar of one run
    cfg = ExperimentConfig("stationary", agents=("bbn",), n_runs=2, n_steps=20, seed=meta["root_seed"])
    assert meta["config_hash"] == cfg.hash()
    assert files(tmp_path) == ["stationary.json", "stationary.npz", "stationary.world.npz"]


# --- every non-finite, out-of-range and wrong-type value --------------------------------------------
def _numeric_fields():
    for name, spec in REGISTRY.items():
        hints = typing.get_type_hints(spec.config_cls)
        ranges = field_ranges(spec.config_cls)
        for f in fields(spec.config_cls):
            if hints[f.name] in (int, float):
                yield name, f.name, hints[f.name], ranges.get(f.name)


NUMERIC = list(_numeric_fields())


def test_every_numeric_field_documents_its_range():
    assert NUMERIC and all(r is not None for *_, r in NUMERIC), [x for x in NUMERIC if x[-1] is None]


def _bad_values(kind, interval):
    lo, hi, lo_in, hi_in = parse_range(interval)
    bad = [math.nan, math.inf, -math.inf, float("1e400"), np.float64("nan"), "1", True, None, 1j]
    bad += [[[1.0]], [], ["1"], [True], [math.nan]]  # per-run values: 1-D, non-empty, numbers, finite
    bad += [10**400] if kind is float else [2.5, np.float64(3.0)]  # an int field takes integers only
    if math.isfinite(lo):
        bad.append(lo if not lo_in else lo - 1)
    if math.isfinite(hi):
        bad.append(hi if not hi_in else hi + 1)
    return bad


@pytest.mark.parametrize("agent,param,kind,interval", NUMERIC, ids=[f"{a}.{p}" for a, p, *_ in NUMERIC])
def test_every_bad_numeric_value_is_rejected_in_one_line(agent, param, kind, interval):
    for value in _bad_values(kind, interval):
        with pytest.raises(ValueError) as info:
            make_config(agent, **{param: value})
        msg = str(info.value)
        assert f"`{param}`" in msg and "\n" not in msg, (value, msg)
    make_config(agent, **{param: getattr(make_config(agent), param)})  # the default itself passes


@pytest.mark.parametrize("agent", list(REGISTRY))
def test_string_fields_reject_wrong_types_and_values(agent):
    hints = typing.get_type_hints(REGISTRY[agent].config_cls)
    for f in fields(REGISTRY[agent].config_cls):
        if hints[f.name] in (int, float):
            continue
        optional_number = hints[f.name] in (float | None, int | None)  # 5 is a valid value of these
        for value in ("no-such-choice",) if optional_number else (5, "no-such-choice"):
            with pytest.raises(ValueError, match=f"`{f.name}`"):
                make_config(agent, **{f.name: value})


@pytest.mark.parametrize(
    "setting",
    [
        "bbn.C=inf",
        "bbn.C=1e400",
        "beb.beta=inf",
        "bbn.q_untried=nan",
        "rmax.m=nan",
        "zeta-rmax.zeta_floor=-1",
        "zeta-eb.zeta_initial=-0.5",
    ],
)
def test_cli_rejects_non_finite_and_negative_settings(tmp_path, capsys, setting):
    agent = setting.split(".")[0]
    rc, _, err = bbn(
        capsys,
        "run",
        "stationary",
        "--runs",
        "2",
        "--steps",
        "20",
        "--agents",
        agent,
        "--set",
        setting,
        "--out",
        tmp_path / "o",
    )
    assert rc == 2 and f"`{setting.split('.')[1].split('=')[0]}`" in one_line(err)
    assert not (tmp_path / "o").exists() or files(tmp_path / "o") == []


@pytest.mark.parametrize(
    "argv,needle",
    [
        (("--red", "6,7,6"), "`--red` lists a cell twice"),
        (("--out", ""), "`--out` must not be empty"),
        (("--seed", "-1"), "`--seed` must be a non-negative integer"),
        (("--world", ""), "`--world` must not be empty"),
    ],
)
def test_cli_rejects_bad_options(tmp_path, capsys, monkeypatch, argv, needle):
    monkeypatch.chdir(tmp_path)  # `--out ''` would mean the working directory
    if "--out" not in argv:
        argv = [*argv, "--out", str(tmp_path / "o")]
    rc, _, err = bbn(capsys, "run", "single-change", *TINY, *argv)
    assert rc == 2 and needle in one_line(err) and files(tmp_path) == []


def _world(tmp_path, **change):
    from bbn.world.gridworld import make_gridworld

    mdp, _ = make_gridworld(0)
    arrays = {"P": mdp.P, "R": mdp.R, "start": np.int64(0), "horizon": np.int64(30), **change}
    path = tmp_path / "bad_world.npz"
    np.savez(path, **arrays)
    return path


@pytest.mark.parametrize(
    "change,needle",
    [
        ({"start": np.float64(1.5)}, "`start` must be an integer scalar"),
        ({"horizon": np.float64(1.5)}, "`horizon` must be an integer scalar"),
        ({"start": np.array([0, 1])}, "`start` must be an integer scalar"),
        ("complex", "`P` must be a real array"),
    ],
)
def test_malformed_worlds_are_rejected_in_one_line(tmp_path, capsys, change, needle):
    if change == "complex":
        from bbn.world.gridworld import make_gridworld

        change = {"P": make_gridworld(0)[0].P.astype(complex)}
    world = _world(tmp_path, **change)
    rc, _, err = bbn(capsys, "run", "stationary", *TINY, "--world", world, "--out", tmp_path / "o")
    line = one_line(err)
    assert rc == 2 and needle in line and str(world) in line and not (tmp_path / "o").exists()


def test_world_out_pointing_at_a_directory(tmp_path, capsys):
    rc, _, err = bbn(capsys, "world", "--out", tmp_path)
    assert rc == 2 and "is a directory" in one_line(err) and files(tmp_path) == []


# --- a full disk, and resources checked before work -------------------------------------------------
def test_a_full_disk_at_write_time_gives_one_line_and_no_file(tmp_path, capsys, monkeypatch):
    def full(fh, **arrays):
        fh.write(b"some bytes")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savez_compressed", full)
    rc, _, err = run_tiny(capsys, tmp_path)
    line = one_line(err)
    assert rc == 2 and "No space left on device" in line and "stationary.npz" in line
    assert files(tmp_path) == []


def test_too_little_room_is_found_before_the_work(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(shutil, "disk_usage", lambda p: shutil._ntuple_diskusage(10**9, 10**9 - 100, 100))
    monkeypatch.setattr(experiments, "run_experiment", lambda *a, **k: pytest.fail("computed anyway"))
    rc, _, err = run_tiny(capsys, tmp_path)
    assert rc == 2 and "`--out`" in one_line(err) and "free" in err and files(tmp_path) == []


@pytest.mark.parametrize("argv", [("--steps", str(10**12)), ("--runs", "100000")], ids=["steps-1e12", "runs-1e5"])
def test_a_too_large_request_is_refused_before_allocating(tmp_path, capsys, monkeypatch, argv):
    monkeypatch.setattr(io.resources, "available_memory", lambda: 8 * 10**9)  # the same verdict on any machine
    monkeypatch.setattr(experiments, "run_experiment", lambda *a, **k: pytest.fail("allocated anyway"))
    t0 = time.perf_counter()
    rc, _, err = bbn(capsys, "run", "stationary", *argv, "--out", tmp_path / "new")
    line = one_line(err)
    assert rc == 2 and "needs about" in line and "of memory but 8.0 GB are available" in line
    assert time.perf_counter() - t0 < 5 and not (tmp_path / "new").exists()  # not even the folder


def test_the_memory_estimate_grows_with_runs_states_and_actions():
    small = ExperimentConfig("stationary", agents=("bbn",), n_runs=2, n_steps=20)
    big = ExperimentConfig("stationary", agents=("bbn",), n_runs=200, n_steps=20)
    assert experiments.estimate_memory(big) > 90 * experiments.estimate_memory(small) / 2
    assert experiments.estimate_memory(small, 100, 5) > experiments.estimate_memory(small, 25, 5)


# --- bad notebook input -----------------------------------------------------------------------------
def _good_notebook(path):
    nb = nbformat.v4.new_notebook()
    cell = nbformat.v4.new_code_cell("QUICK = False\nOUT = None")
    cell.metadata["tags"] = ["parameters"]
    nb.cells = [cell, nbformat.v4.new_code_cell("x = 1")]
    nbformat.write(nb, path)
    return path


@pytest.mark.parametrize(
    "content,needle",
    [
        ("not a notebook", "is not a Jupyter notebook"),
        ("{}", "is not a Jupyter notebook"),
        (None, "no cell tagged `parameters`"),
    ],
    ids=["text", "empty-json", "untagged"],
)
def test_bad_notebooks_are_refused_before_running(tmp_path, capsys, monkeypatch, content, needle):
    bad = tmp_path / "bad.ipynb"
    if content is None:
        nbformat.write(nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("x = 1")]), bad)
    else:
        bad.write_text(content)
    good = _good_notebook(tmp_path / "good.ipynb")
    monkeypatch.setattr(notebooks, "execute", lambda *a, **k: pytest.fail("a notebook ran"))
    rc = notebooks.main([str(good), str(bad), "--out", str(tmp_path / "out")])
    line = one_line(capsys.readouterr().err, "bbn.report.notebooks: error:")
    assert rc == 2 and needle in line and str(bad) in line and not (tmp_path / "out").exists()


@pytest.mark.parametrize("out", ["file", ""], ids=["unwritable", "empty"])
def test_unwritable_notebook_output_is_refused_before_running(tmp_path, capsys, monkeypatch, out):
    good = _good_notebook(tmp_path / "good.ipynb")
    if out == "file":
        (tmp_path / "taken").write_text("a file, not a folder")
        out = str(tmp_path / "taken")
    monkeypatch.setattr(notebooks, "execute", lambda *a, **k: pytest.fail("a notebook ran"))
    rc = notebooks.main([str(good), "--out", out])
    line = one_line(capsys.readouterr().err, "bbn.report.notebooks: error:")
    assert rc == 2 and "`--out`" in line


def test_ctrl_c_in_the_notebook_runner_exits_130(tmp_path, capsys, monkeypatch):
    good = _good_notebook(tmp_path / "good.ipynb")

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(notebooks, "execute", interrupted)
    rc = notebooks.main([str(good), "--out", str(tmp_path / "out")])
    assert rc == 130 and one_line(capsys.readouterr().err, "bbn.report.notebooks: interrupted")
    assert files(tmp_path / "out") == []


# --- interrupts and pipes, as a user meets them -----------------------------------------------------
_LONG_RUN = ["run", "stationary", "--runs", "2", "--steps", "100000", "--agents", "bbn"]


@pytest.mark.parametrize(
    "module,argv,delay,empty_kernel_cache",
    [
        ("bbn", _LONG_RUN, 0.3, False),  # loading
        ("bbn", _LONG_RUN, 1.5, False),  # computing
        # numba compiling the kernels into an empty cache, as on a fresh clone: its compiler's callbacks
        # would swallow the KeyboardInterrupt
        pytest.param("bbn", _LONG_RUN, 1.5, True, marks=pytest.mark.slow),
        ("bbn.analysis.sweeps", ["--jobs", "2", "--quiet"], 2.5, False),  # the full sweeps: joblib workers busy
    ],
    ids=["bbn-loading", "bbn-computing", "bbn-compiling", "bbn.analysis.sweeps-joblib"],
)
def test_sigint_exits_130_with_one_line_and_no_partial_file(tmp_path, module, argv, delay, empty_kernel_cache):
    out = tmp_path / "out"
    env = subprocess_env()
    if empty_kernel_cache:
        env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba")
    p = subprocess.Popen(
        [sys.executable, "-m", module, *argv, "--out", str(out)],
        env=env,
        preexec_fn=_default_sigint,  # Python installs its Ctrl-C handler only if SIGINT is not ignored
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    # 130, or killed by SIGINT after its message (a shell reports that as 130 too): under heavy load the
    # signal can land while the interpreter itself is still starting the module
    assert p.returncode in (130, -signal.SIGINT), err
    assert len(err.strip().splitlines()) == 1 and "interrupted" in err, err
    for npz in (
        sorted(p for p in out.rglob("*.npz") if not p.name.endswith(".world.npz")) if out.exists() else []
    ):  # only finished results (a sweep
        io.read_result(npz, npz.with_suffix(".json"))  # done before the interrupt), each one verified
    assert not out.exists() or not [f for f in files(out) if f.endswith(".tmp")]
    if empty_kernel_cache:  # the interrupt waited for the compilation: every kernel is in the cache
        from bbn.world import kernels

        made = {p.name.split(".")[1].rsplit("-", 1)[0] for p in (tmp_path / "numba").rglob("*.nbi")}
        assert made >= set(_dispatchers(kernels.compiled())), sorted(made)


def _default_sigint():
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _dispatchers(module):
    import numba

    return [name for name, v in vars(module).items() if isinstance(v, numba.core.registry.CPUDispatcher)]


def test_a_closed_pipe_ends_quietly():
    p = subprocess.Popen(
        [sys.executable, "-m", "bbn", "agents"], env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    p.stdout.close()  # as `| head -0`: the reader is gone before the first line
    err = p.stderr.read().decode()
    assert p.wait(60) in (0, 141) and err == ""
