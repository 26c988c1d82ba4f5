"""The package type-checks: mypy, pinned in environment.txt, configured in pyproject.toml ([tool.mypy])."""

import subprocess
import sys
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_mypy_config_checks_the_package():
    config = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["mypy"]
    assert config["files"] == ["src/bbn"]
    assert config["python_version"] == "3.11"  # the reference Python
    assert not config.get("ignore_missing_imports", False)  # only per module, for packages without types
    assert config["cache_dir"].startswith("build/")  # ignored by git


def test_mypy_passes():
    # the project's own config (pyproject.toml, found from the repository root); about 8 s of CPU
    # with an empty cache, 1 s with the cache in build/mypy
    proc = subprocess.run([sys.executable, "-m", "mypy"], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"mypy found errors:\n{proc.stdout}{proc.stderr}"
    assert "Success: no issues found" in proc.stdout, proc.stdout
