"""`make figures` in quick mode from an empty folder: the data steps, then every notebook top to bottom,
writing only into a scratch folder."""

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest

from bbn import io
from bbn.report import notebooks

NOTEBOOKS = sorted((io.paths().root / "notebooks").glob("[0-9][0-9]_*.ipynb"))

#: The figures each notebook must write (notebooks not listed: no error is enough).
FIGURES = {
    "00_world": ["fig1a_world"],
    "01_stationary": ["fig1b_cumulative_reward", "fig1c_transition_error", "fig1_companion", "fig1_policy_value_error"],
    "02_single_change": ["fig2_top_single_change", "fig2_top_companion", "fig2_top_policy_value_error"],
    "03_periodic_change": ["fig2_bottom_periodic_change", "fig2_bottom_companion", "fig2_bottom_policy_value_error"],
}
FIGURES.update(
    {
        "04_statistics": ["claims_forest", "claims_stability"],
        "05_kl_ucb": ["kl_ucb_stationary", "kl_ucb_single-change", "kl_ucb_periodic-change"],
        "06_sensitivity": ["sweep_bbn", "sweep_bbn-ns", "sweep_zeta-rmax", "sweep_zeta-eb"],
        "07_scaling": ["scaling"],
        "08_interpretations": ["sensitivity_verdicts", "c_verdict_map"],
        "09_cross_validation": ["crossval"],
    }
)
DATA = {
    "00_world": ["world_census.json"],
    "01_stationary": ["stationary.npz"],
    "02_single_change": ["single-change.npz"],
    "03_periodic_change": ["periodic-change.npz"],
    "07_scaling": ["scaling.npz"],
}


def _state(path):
    return (path.stat().st_size, path.stat().st_mtime_ns) if path.exists() else None


def _project_files(path):
    """The notebook and the project files it would write without `out` (none may change)."""
    return [
        path,
        *(io.paths().data / n for n in DATA.get(path.stem, [])),
        *(io.paths().figures / f"{s}.{e}" for s in FIGURES.get(path.stem, []) for e in ("png", "pdf")),
    ]


def _make_figures(root):
    """``make figures`` in quick mode into `root`, through the same targets as the main job."""
    cmd = [
        "make",
        "--no-print-directory",
        "-C",
        str(io.paths().root),
        "figures",
        "QUICK=1",
        f"OUT={root}",
        "NO_VENV=1",
        f"PY={sys.executable}",
        "JOBS=2",
    ]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=900)


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    """`make figures` once in quick mode from an empty folder (its path has a space, as a user's may):
    `make data`, then every notebook."""
    root = tmp_path_factory.mktemp("figures") / "a folder"
    before = {p: _state(p) for path in NOTEBOOKS for p in _project_files(path)}
    proc = _make_figures(root)
    error = None if proc.returncode == 0 else f"make figures failed ({proc.returncode}): {proc.stderr[-2000:]}"
    return root, before, proc, error


@pytest.mark.slow
def test_make_figures_runs_data_steps_first_and_then_does_nothing_when_up_to_date(executed):
    root, _, proc, error = executed
    if error:
        pytest.fail(error, pytrace=False)
    out = proc.stdout
    assert out.index("-m bbn data") < out.index("-m bbn.report.notebooks")  # the data steps run before any notebook
    for step in ("census", "experiments", "kl-ucb", "sweeps", "scaling", "sensitivity", "stability"):
        assert f"[{step}]" in out, step
    again = _make_figures(root)
    assert again.returncode == 0, again.stderr
    computed_now = re.findall(r"\((\d+) computed now\)", again.stdout)
    assert computed_now and set(computed_now) == {"0"} and "wrote" not in again.stdout  # every step: cached
    assert "bbn.report.notebooks" not in again.stdout  # and no notebook ran again


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_in_quick_mode(path, executed):
    tmp_path, before, proc, error = executed
    if error is not None:
        pytest.fail(error, pytrace=False)
    assert f"{path.relative_to(io.paths().root).as_posix()}:" in proc.stdout  # executed, with its wall time
    nb = nbformat.read(tmp_path / "notebooks" / path.name, as_version=4)
    assert not [o for c in nb.cells for o in c.get("outputs", []) if o.output_type == "error"]
    written = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file())
    for stem in FIGURES.get(path.stem, []):
        assert f"figures/{stem}.png" in written and f"figures/{stem}.pdf" in written, stem
    for name in DATA.get(path.stem, []):
        assert f"data/{name}" in written
    # the project's files (the notebook itself, its committed data and figures) are untouched
    for p in _project_files(path):
        assert _state(p) == before[p], p
    # the executed copy records the injected parameters and no timestamps
    executed = nbformat.read(tmp_path / "notebooks" / path.name, as_version=4)
    injected = [c for c in executed.cells if notebooks.INJECTED_TAG in c.metadata.get("tags", [])]
    assert len(injected) == 1 and "QUICK = True" in injected[0].source and repr(str(tmp_path)) in injected[0].source
    assert not [c for c in executed.cells if "execution" in c.metadata]


#: Lines per code cell at most: a notebook is parameters + calls + display; logic lives in bbn.
MAX_CELL_LINES = 12


def test_notebooks_are_thin_and_have_a_parameters_cell():
    for path in NOTEBOOKS:
        nb = nbformat.read(path, as_version=4)
        params = [c for c in nb.cells if notebooks.PARAMETERS_TAG in c.metadata.get("tags", [])]
        assert len(params) == 1, path.name
        assert "QUICK = False" in params[0].source and "OUT = None" in params[0].source, path.name
        assert nb.cells[0].cell_type == "markdown" and nb.cells[0].source.startswith("# "), path.name
        assert not [c for c in nb.cells if notebooks.INJECTED_TAG in c.metadata.get("tags", [])], path.name
        for cell in nb.cells:
            if cell.cell_type == "code":
                assert "\ndef " not in "\n" + cell.source and "\nclass " not in "\n" + cell.source, path.name
                assert len(cell.source.splitlines()) <= MAX_CELL_LINES, (path.name, cell.source[:60])


def _notebook(*sources, tagged=0):
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_markdown_cell("# t")] + [nbformat.v4.new_code_cell(s) for s in sources]
    if tagged is not None:
        nb.cells[1 + tagged].metadata["tags"] = ["parameters"]
    return nb


def test_inject_parameters_goes_after_the_parameters_cell():
    nb = _notebook("QUICK = False\nOUT = None", "print(QUICK)")
    once = notebooks.inject_parameters(nb, True, "/x")
    assert [c.source.splitlines()[-1] for c in once.cells[1:]] == ["OUT = None", "OUT = '/x'", "print(QUICK)"]
    assert once.cells[2].id == notebooks.INJECTED_TAG and len(nb.cells) == 3  # the input is not changed
    twice = notebooks.inject_parameters(once, False, None)  # an earlier injection is replaced
    injected = [c.source for c in twice.cells if notebooks.INJECTED_TAG in c.metadata.get("tags", [])]
    assert (
        injected == ["# Parameters injected by bbn.report.notebooks\nQUICK = False\nOUT = None"]
        and len(twice.cells) == 4
    )
    with pytest.raises(ValueError, match="`parameters`"):
        notebooks.inject_parameters(_notebook("x = 1", tagged=None), False, None)


def test_a_relative_out_reaches_the_kernel_as_an_absolute_folder(tmp_path, monkeypatch):
    """The kernel runs in the notebook's folder: a relative `out` (make's `OUT=build/verify`) must
    not be read against it."""
    nb_dir = tmp_path / "notebooks"
    nb_dir.mkdir()
    nb = _notebook("QUICK = False\nOUT = None", "import pathlib\npathlib.Path(OUT, 'seen.txt').write_text(str(OUT))")
    nbformat.write(nb, nb_dir / "t.ipynb")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "rel").mkdir()
    notebooks.execute(nb_dir / "t.ipynb", out="rel")
    seen = (tmp_path / "rel" / "seen.txt").read_text()
    assert seen == str((tmp_path / "rel").resolve())


def test_stable_drops_timestamps_and_the_injected_cell():
    nb = notebooks.inject_parameters(_notebook("QUICK = False\nOUT = None", "1"), False, None)
    for k, cell in enumerate(c for c in nb.cells if c.cell_type == "code"):
        cell.execution_count = k + 1
        cell.metadata["execution"] = {"iopub.status.busy": "2026-01-01T00:00:00Z"}
        cell.outputs = [nbformat.v4.new_output("execute_result", {"text/plain": "1"}, execution_count=k + 1)]
    out = notebooks._stable(nb)
    assert [c.execution_count for c in out.cells[1:]] == [1, 2]
    assert out.cells[2].outputs[0].execution_count == 2
    assert "execution" not in json.dumps([c.metadata for c in out.cells])


def test_stable_merges_the_stream_outputs_the_kernel_split():
    """Two prints may reach the notebook as one stream output or two (a timing matter): the same file."""
    nb = _notebook("QUICK = False\nOUT = None", "print(1); print(2)")
    cell = nb.cells[1]
    cell.outputs = [
        nbformat.v4.new_output("stream", name="stdout", text="1\n"),
        nbformat.v4.new_output("stream", name="stdout", text=["2\n"]),
        nbformat.v4.new_output("stream", name="stderr", text="w\n"),
        nbformat.v4.new_output("execute_result", {"text/plain": "3"}, execution_count=1),
        nbformat.v4.new_output("stream", name="stdout", text="4\n"),
    ]
    out = notebooks._stable(nb).cells[1].outputs
    assert [(o.output_type, o.get("name"), o.get("text")) for o in out] == [
        ("stream", "stdout", "1\n2\n"),
        ("stream", "stderr", "w\n"),
        ("execute_result", None, None),
        ("stream", "stdout", "4\n"),
    ]


def test_quick_runs_never_default_to_the_project_folders():
    assert notebooks.output_dirs(True, None) == io.output_dirs(io.paths().quick)
    assert notebooks.output_dirs(False, None) == (io.paths().data, io.paths().figures)


def test_cli_reports_the_failing_cell_in_one_line(tmp_path, capsys):
    path = tmp_path / "99_broken.ipynb"
    nbformat.write(_notebook("QUICK = False\nOUT = None", "x = 1", "raise ValueError('no luck\\nsecond line')"), path)
    assert notebooks.main([str(path), "--quick", "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert str(path) in err and "cell 4" in err and "ValueError: no luck" in err
    assert (tmp_path / "out" / "notebooks" / path.name).is_file()  # the partial notebook, for debugging


def test_cli_rejects_a_missing_notebook(tmp_path, capsys):
    assert notebooks.main([str(tmp_path / "nope.ipynb")]) == 2
    assert "nope.ipynb does not exist" in capsys.readouterr().err


def test_each_kernel_has_its_own_socket_folder(tmp_path):
    zmq = pytest.importorskip("zmq")
    a, b = (notebooks._kernel_manager(tmp_path / k) for k in ("a", "b"))
    if not zmq.has("ipc"):
        pytest.skip("this zmq has no IPC transport: TCP ports as before")
    assert (a.transport, b.transport) == ("ipc", "ipc")
    assert a.ip == str(tmp_path / "a" / "kernel") and b.ip == str(tmp_path / "b" / "kernel")
    assert notebooks._kernel_manager(tmp_path / ("x" * 100)).transport == "tcp"  # too long for a socket path
    assert notebooks._kernel_manager().transport == "tcp"


@pytest.mark.slow  # over ~10 s: not in the quick selection
def test_concurrent_executions_do_not_collide(tmp_path):
    """Two processes, each running two notebooks at once: every kernel talks over socket files of its
    own (no TCP port to contend for), and the folders are removed afterwards."""
    import tempfile

    probe = "import json, ipykernel\nprint(json.loads(ipykernel.get_connection_info())['transport'])"
    paths = []
    for i in range(2):
        paths.append(tmp_path / f"0{i}_probe.ipynb")
        nbformat.write(_notebook("QUICK = False\nOUT = None", probe), paths[-1])
    short_tmp = Path(tempfile.mkdtemp(prefix="bbnt"))  # socket paths must stay short
    try:
        env = {**os.environ, "TMPDIR": str(short_tmp)}
        procs = [
            subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "bbn.report.notebooks",
                    "--out",
                    str(tmp_path / f"o{k}"),
                    "--jobs",
                    "2",
                    *map(str, paths),
                ],
                env=env,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            for k in range(2)
        ]
        results = [p.communicate(timeout=300) + (p.returncode,) for p in procs]
        left = list(short_tmp.iterdir())
    finally:
        shutil.rmtree(short_tmp, ignore_errors=True)
    for out, err, rc in results:
        assert rc == 0 and "Address already in use" not in err and "Traceback" not in err, err[-2000:]
    assert left == []  # every kernel's socket folder removed
    zmq = pytest.importorskip("zmq")
    for k in range(2):
        for path in paths:
            nb = nbformat.read(tmp_path / f"o{k}" / "notebooks" / path.name, as_version=4)
            printed = nb.cells[-1].outputs[0]["text"].strip()
            assert printed == ("ipc" if zmq.has("ipc") else "tcp")


def test_nbclient_records_its_interrupt_where_execute_notebook_looks():
    """`execute_notebook` learns that nbclient's own SIGINT handler shut the kernel down from the
    private attribute that handler sets (no public API says so): pinned to the installed nbclient."""
    import inspect

    from nbclient import NotebookClient

    assert "self._async_cleanup_kernel_future = " in inspect.getsource(NotebookClient.async_setup_kernel)
    client = NotebookClient(nbformat.v4.new_notebook())
    assert getattr(client, "_async_cleanup_kernel_future", None) is None  # not set before a signal
