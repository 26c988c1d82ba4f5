"""env/venv.sh, which builds .venv for the Makefile: one-line reasons, and never a half-built venv.

The environment files here install nothing (pip, no network), so each build takes a few seconds.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def project(tmp_path):
    (tmp_path / "env").mkdir()
    shutil.copy2(REPO / "env" / "venv.sh", tmp_path / "env" / "venv.sh")
    (tmp_path / "pyproject.toml").write_text("[project]\nname = 'x'\n")
    (tmp_path / "environment.txt").write_text("# nothing to install\n")
    return tmp_path


def _venv_sh(project: Path, python: str = sys.executable):
    env = {**os.environ, "INSTALLER": "pip", "PIP_NO_INDEX": "1"}
    return subprocess.run(
        ["bash", "env/venv.sh", "venv", python], cwd=project, env=env, capture_output=True, text=True, timeout=300
    )


@pytest.mark.slow  # over ~10 s: not in the quick selection
def test_builds_once_then_rebuilds_with_a_reason(project):
    first = _venv_sh(project)
    assert first.returncode == 0, first.stderr
    assert first.stdout.splitlines()[0].startswith("creating venv with Python ")
    stamp = (project / "venv" / ".bbn-env").read_text()
    again = _venv_sh(project)
    assert again.returncode == 0 and again.stdout == ""  # current: nothing to do, nothing said
    (project / "environment.txt").write_text("# still nothing, but another file\n")
    changed = _venv_sh(project)
    assert changed.returncode == 0, changed.stderr
    assert changed.stdout.splitlines()[0] == "rebuilding venv: environment.txt changed"
    assert (project / "venv" / ".bbn-env").read_text() != stamp


@pytest.mark.slow  # over ~10 s: not in the quick selection
def test_a_failed_install_leaves_no_venv(project):
    assert _venv_sh(project).returncode == 0
    (project / "environment.txt").write_text("this is not a requirement ===\n")
    failed = _venv_sh(project)
    assert failed.returncode == 1
    assert "install failed: venv removed" in failed.stderr
    assert not (project / "venv").exists()  # nothing a later target could trust


def test_an_unsupported_or_missing_python_is_one_line(project, tmp_path):
    fake = tmp_path / "python3.10"
    fake.write_text("#!/bin/sh\necho 3.10.14 /usr/bin/python3.10 3.10\n")
    fake.chmod(0o755)
    res = _venv_sh(project, str(fake))
    assert res.returncode == 1 and res.stderr.strip().count("\n") == 0
    assert "supports Python 3.11 to 3.13" in res.stderr
    res = _venv_sh(project, str(tmp_path / "no-such-python"))
    assert res.returncode == 1 and "does not run" in res.stderr
    assert not (project / "venv").exists()
