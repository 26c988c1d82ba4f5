"""What a sidecar records of where it came from: the HEAD commit, whether the code differs from
it (outputs do not count), and the platform (CPU, BLAS library and kernel, operating system)."""

import json
import os
import platform
import subprocess

import numpy as np
import pytest

from bbn import io
from bbn.engine.config import ExperimentConfig
from bbn.engine.experiments import run
from bbn.pipeline.cache import step_meta

GIT_ENV = {
    "GIT_AUTHOR_NAME": "t",
    "GIT_AUTHOR_EMAIL": "t@example.org",
    "GIT_COMMITTER_NAME": "t",
    "GIT_COMMITTER_EMAIL": "t@example.org",
    "GIT_CONFIG_GLOBAL": os.devnull,
    "GIT_CONFIG_SYSTEM": os.devnull,
}


def _git(repo, *args):
    return subprocess.run(
        ["git", "-C", str(repo), *args], env={**os.environ, **GIT_ENV}, check=True, capture_output=True, text=True
    ).stdout.strip()


@pytest.fixture
def repo(tmp_path):
    """A git repository laid out as this one: code (src/, notebooks/, environment.txt,
    pyproject.toml) and outputs (data/, figures/, paper/), all committed."""
    repo = tmp_path / "checkout"
    for rel in (
        "src/bbn/x.py",
        "notebooks/00_world.ipynb",
        "environment.txt",
        "pyproject.toml",
        "data/stationary.json",
        "figures/fig.png",
        "paper/claims.md",
    ):
        (repo / rel).parent.mkdir(parents=True, exist_ok=True)
        (repo / rel).write_text(f"{rel}\n")
    (repo / ".gitignore").write_text("__pycache__/\n")
    _git(repo, "init", "-q")
    _git(repo, "add", "-A")
    _git(repo, "commit", "-q", "-m", "first")
    return repo


def test_a_clean_checkout_records_its_commit_and_not_dirty(repo):
    assert io.code_state(repo) == {"git_commit": _git(repo, "rev-parse", "HEAD"), "code_dirty": False}
    assert io.git_commit(repo) == _git(repo, "rev-parse", "HEAD")  # no "-dirty" suffix any more


def test_regenerated_outputs_do_not_make_the_code_dirty(repo):
    for rel in ("data/stationary.json", "figures/fig.png", "paper/claims.md"):
        (repo / rel).write_text("regenerated\n")
    (repo / "data" / "new.npz").write_text("new\n")
    (repo / "src" / "bbn" / "__pycache__").mkdir()
    (repo / "src" / "bbn" / "__pycache__" / "x.pyc").write_text("ignored\n")
    state = io.code_state(repo)
    assert state["code_dirty"] is False and state["git_commit"] == _git(repo, "rev-parse", "HEAD")


@pytest.mark.parametrize(
    "change",
    ["edit src", "edit notebook", "stage environment.txt", "edit pyproject.toml", "new module", "delete module"],
)
def test_a_change_of_the_code_makes_it_dirty(repo, change):
    if change == "edit src":
        (repo / "src" / "bbn" / "x.py").write_text("changed\n")
    elif change == "edit notebook":
        (repo / "notebooks" / "00_world.ipynb").write_text("changed\n")
    elif change == "stage environment.txt":
        (repo / "environment.txt").write_text("changed\n")
        _git(repo, "add", "environment.txt")
    elif change == "edit pyproject.toml":
        (repo / "pyproject.toml").write_text("changed\n")
    elif change == "new module":  # untracked, not ignored: it would be part of the engine
        (repo / "src" / "bbn" / "y.py").write_text("new\n")
    else:
        (repo / "src" / "bbn" / "x.py").unlink()
    assert io.code_state(repo)["code_dirty"] is True


def test_outside_a_git_checkout_both_are_none(repo, tmp_path):
    assert io.code_state(tmp_path) == {"git_commit": None, "code_dirty": None}
    assert io.code_state(repo / "src") == {"git_commit": None, "code_dirty": None}  # inside, not the top
    assert io.provenance(tmp_path)["git_commit"] is None and io.provenance(tmp_path)["code_dirty"] is None


def test_platform_names_the_cpu_blas_and_system():
    info = io.platform_info()
    assert info["machine"] == platform.machine() and info["numpy"] == np.__version__
    assert info["os"].startswith(platform.system())
    if platform.system() == "Linux" and platform.machine() == "x86_64":
        model = [line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")][0]
        assert info["cpu"] == model
    assert info["blas"], "numpy's BLAS is loaded in every process that imports numpy"
    numpy_blas = info["blas"][0]
    assert set(numpy_blas) == {"library", "internal_api", "version", "architecture", "threading_layer", "num_threads"}
    assert numpy_blas["internal_api"] and numpy_blas["version"] and numpy_blas["num_threads"] >= 1
    json.dumps(info)  # plain JSON


def test_the_cpu_falls_back_without_proc_cpuinfo(monkeypatch):
    real = io.resources.Path.read_text

    def no_cpuinfo(self, *a, **k):
        if str(self) == "/proc/cpuinfo":
            raise FileNotFoundError(self)
        return real(self, *a, **k)

    monkeypatch.setattr(io.resources.Path, "read_text", no_cpuinfo)
    monkeypatch.setattr(io.resources.platform, "system", lambda: "Linux")
    monkeypatch.setattr(io.resources.platform, "processor", lambda: "fallback-cpu")
    assert io.resources.cpu_model() == "fallback-cpu"
    monkeypatch.setattr(io.resources.platform, "processor", lambda: "")
    assert io.resources.cpu_model() is None


def _expected_code_state():
    return io.code_state(io.paths().root)


def test_experiment_sidecars_record_platform_and_code_state(tmp_path):
    cfg = ExperimentConfig("stationary", agents=("bbn",), n_runs=2, n_steps=20)
    run(cfg, tmp_path, progress=False)
    meta = json.loads((tmp_path / "stationary.json").read_text())
    assert meta["versions"] == io.package_versions()
    assert {k: meta[k] for k in ("git_commit", "code_dirty")} == _expected_code_state()
    assert meta["git_commit"] is None or "-" not in meta["git_commit"]
    assert meta["platform"]["machine"] == platform.machine() and meta["platform"]["blas"]


def test_pipeline_sidecars_record_platform_and_code_state():
    cfg = ExperimentConfig("stationary", agents=("bbn",), n_runs=2, n_steps=20)
    meta = step_meta(cfg, 1.0)
    assert {k: meta[k] for k in ("git_commit", "code_dirty")} == _expected_code_state()
    assert meta["versions"] == io.package_versions() and meta["platform"] == io.platform_info()
