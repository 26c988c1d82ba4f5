"""A non-editable install (the built wheel) reads and writes where the user is, never in site-packages.

The wheel is built from a copy of the sources with this environment's pinned setuptools
(no build isolation, so no download), then installed with this environment's pip into a
new virtual environment that has no pip and no bbn of its own.  The dependencies (numpy,
scipy, ...) come from this environment through one ``.pth`` line naming its
site-packages: a directory added that way joins ``sys.path``, but the ``.pth`` files in it
(among them the one of the editable bbn in this environment) are not read, and the test
checks that the bbn that runs is the wheel's.  So the test needs no network and takes a
few seconds; `make test-matrix` runs it under every supported Python.
"""

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _run(args, **kw):
    proc = subprocess.run(args, capture_output=True, text=True, timeout=300, **kw)
    assert proc.returncode == 0, f"{args}: exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    return proc.stdout


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(python, bbn script, clean environment) of a venv holding the wheel of this checkout."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src-copy"  # building writes build/ and *.egg-info next to the sources: not in the checkout
    shutil.copytree(REPO / "src", src / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(REPO / name, src / name)
    dist = tmp / "dist"
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--quiet",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            "--wheel-dir",
            str(dist),
            str(src),
        ]
    )
    (wheel,) = dist.glob("bbn-*.whl")

    target = tmp / "venv"
    venv.create(target, with_pip=False)
    python = target / "bin" / "python"
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(python),
            "install",
            "--quiet",
            "--no-deps",
            "--no-index",
            str(wheel),
        ]
    )
    site = Path(_run([str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"]).strip())
    (site / "zz_dependencies.pth").write_text(sysconfig.get_path("purelib") + "\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "BBN_ROOT", "VIRTUAL_ENV")}
    return python, target / "bin" / "bbn", site, env


def test_the_wheel_runs_not_the_checkout(installed, tmp_path):
    python, _, site, env = installed
    out = _run(
        [str(python), "-c", "import bbn, bbn.io as io; print(bbn.__file__); print(io.paths().root)"],
        cwd=tmp_path,
        env=env,
    ).splitlines()
    assert Path(out[0]).is_relative_to(site), out[0]  # the installed package, not src/
    assert Path(out[1]) == tmp_path.resolve()  # not a repository: the current directory
    assert "site-packages" not in Path(out[1]).parts


def test_a_run_from_any_directory_writes_under_it(installed, tmp_path):
    _, bbn, site, env = installed
    work = tmp_path / "anywhere"
    work.mkdir()
    _run(
        [str(bbn), "run", "stationary", "--quick", "--agents", "bbn", "--runs", "2", "--steps", "40", "--quiet"],
        cwd=work,
        env=env,
    )
    (npz,) = (work / "build" / "runs").glob("stationary-*/stationary.npz")  # a non-default config: not data/
    meta = json.loads(npz.with_suffix(".json").read_text())
    assert meta["git_commit"] is None and meta["code_dirty"] is None  # no repository, none guessed from the install
    assert not list(site.glob("data")) and not list(site.parent.glob("data"))


def test_a_run_inside_a_repository_writes_under_its_root(installed, tmp_path):
    _, bbn, _, env = installed
    repo = tmp_path / "checkout"
    (repo / "data").mkdir(parents=True)
    (repo / "pyproject.toml").write_text("[project]\nname = 'x'\n")
    (repo / "notebooks").mkdir()
    _run([str(bbn), "run", "stationary", "--quick", "--quiet"], cwd=repo / "notebooks", env=env)
    assert (repo / "build" / "quick" / "data" / "stationary.npz").is_file()  # the quick preset's folder
    assert not any((repo / "data").iterdir())  # the committed data/ are the data steps' alone
    assert not (repo / "notebooks" / "data").exists() and not (repo / "notebooks" / "build").exists()
