"""The Makefile as a stranger uses it: `make help` documents every variable, paths with spaces reach
the commands quoted, `make test QUICK=1` runs the quick selection (the tests not marked slow)."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
MAKEFILE = (REPO / "Makefile").read_text()


def _make(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["make", "--no-print-directory", "-C", str(REPO), *args], capture_output=True, text=True, timeout=120
    )


def _dry(*args: str) -> str:
    """The commands `make -n` would run (no environment check: NO_VENV=1, this interpreter)."""
    proc = _make("-n", *args, "NO_VENV=1", f"PY={sys.executable}")
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_help_lists_every_target_and_every_variable():
    out = _make("help").stdout
    targets = re.findall(r"^([a-z][\w-]*):.*## ", MAKEFILE, flags=re.M)
    assert targets and all(f"make {t} " in out for t in targets)
    settable = set(re.findall(r"^([A-Z][A-Z_]*) \?=", MAKEFILE, flags=re.M)) | {"PYTHON", "NO_VENV", "PY"}
    assert {"QUICK", "OUT", "JOBS", "TEST_JOBS", "INSTALLER"} <= settable
    listed = set(re.findall(r"^  ([A-Z][A-Z_]*)=", out, flags=re.M)) | set(re.findall(r" ([A-Z][A-Z_]*)=", out))
    assert settable <= listed, sorted(settable - listed)


def test_paths_with_spaces_reach_every_command_quoted():
    out = _dry("figures", "QUICK=1", "OUT=my dir/q")
    assert '--out "my dir/q/data"' in out  # make data
    assert '--quick --out "my dir/q" --jobs 2 notebooks/00_world.ipynb' in out  # the notebooks
    assert 'touch "my dir/q/.notebooks.executed"' in out
    assert "No rule to make target" not in out
    assert '--out "data"' in _dry("data")  # and the defaults still work


def test_an_out_make_cannot_name_is_refused_in_one_line():
    proc = _make("-n", "figures", "OUT=a:b", "NO_VENV=1")
    assert proc.returncode != 0
    assert "OUT must not contain ':' or '#'" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_quick_tests_are_the_tests_not_marked_slow():
    assert '-m "not slow"' in _dry("test", "QUICK=1")
    assert "not slow" not in _dry("test")  # the full suite
    assert "--ignore" not in MAKEFILE  # one selection, by marker, everywhere
    assert re.search(r"^test-matrix:.*\n\t.*\$\(QUICK_TESTS\)", MAKEFILE, flags=re.M)
    assert 'QUICK_TESTS := -m "not slow"' in MAKEFILE


def test_the_slow_marker_is_registered_and_marks_the_notebooks_and_the_regeneration():
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-p",
            "no:xdist",
            "--collect-only",
            "-m",
            "slow",
            "--strict-markers",
            "tests/report/test_notebooks.py",
            "tests/test_regeneration.py",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    ids = [line for line in proc.stdout.splitlines() if "::" in line]
    assert any("test_notebook_runs_in_quick_mode[00_world]" in i for i in ids)
    assert any(i.startswith("tests/test_regeneration.py::") for i in ids)
    assert not any("test_inject_parameters" in i for i in ids)  # the cheap tests of the same file stay quick


@pytest.mark.parametrize(
    "target", ["venv", "figures", "data", "test", "bench", "bench-figures", "bench-test", "lab", "kernel"]
)
def test_every_target_dry_runs_with_a_path_with_spaces(target):
    proc = _make("-n", target, "QUICK=1", "OUT=my dir/q", "NO_VENV=1", f"PY={sys.executable}")
    assert proc.returncode == 0 and "No rule to make target" not in proc.stderr, proc.stderr
