"""The linter and the formatter (ruff, pinned in environment.txt, configured in pyproject.toml) pass."""

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _ruff(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ruff", *args], cwd=REPO, capture_output=True, text=True)


def test_ruff_finds_nothing():
    done = _ruff("check", "--no-cache", "src", "tests")
    assert done.returncode == 0, done.stdout + done.stderr


def test_the_code_is_formatted():
    done = _ruff("format", "--check", "--no-cache", "src", "tests")
    assert done.returncode == 0, "run `.venv/bin/ruff format src tests`:\n" + done.stdout + done.stderr


def test_the_linter_can_fail(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("import os\nfrom bbn.agents.base import _private\n")
    done = _ruff("check", "--no-cache", "--config", str(REPO / "pyproject.toml"), str(bad))
    assert done.returncode == 1 and "unused-import" in done.stdout and "import-private-name" in done.stdout
