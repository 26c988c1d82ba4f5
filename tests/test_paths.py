"""Where the package reads and writes: the project root follows the user, never the install."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from bbn import cli, io

REPO = Path(__file__).resolve().parents[1]


def _fake_repo(tmp_path: Path) -> Path:
    repo = tmp_path / "checkout"
    (repo / "data").mkdir(parents=True)
    (repo / "pyproject.toml").write_text("[project]\nname = 'x'\n")
    (repo / "notebooks" / "deep").mkdir(parents=True)
    return repo


def test_root_is_the_repository_holding_the_current_directory(tmp_path):
    repo = _fake_repo(tmp_path)
    assert io.find_root(repo / "notebooks" / "deep", environ={}) == repo.resolve()
    assert io.find_root(repo, environ={}) == repo.resolve()


def test_root_needs_both_pyproject_and_data(tmp_path):
    (tmp_path / "only-pyproject").mkdir()
    (tmp_path / "only-pyproject" / "pyproject.toml").write_text("")
    assert io.find_root(tmp_path / "only-pyproject", environ={}) == (tmp_path / "only-pyproject").resolve()


def test_root_falls_back_to_the_current_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert io.find_root(environ={}) == tmp_path.resolve()


def test_bbn_root_wins(tmp_path):
    repo = _fake_repo(tmp_path)
    elsewhere = tmp_path / "elsewhere"
    assert io.find_root(repo, environ={"BBN_ROOT": str(elsewhere)}) == elsewhere.resolve()
    assert io.find_root(repo, environ={"BBN_ROOT": "  "}) == repo.resolve()  # blank: not set


@pytest.mark.skipif(bool(os.environ.get("BBN_ROOT", "").strip()), reason="BBN_ROOT names another root")
def test_this_checkout_resolves_to_itself():
    """The test suite runs from the repository, so the module-level paths point into it."""
    p = io.paths()
    assert p.root == REPO
    assert (p.data, p.figures, p.paper, p.build) == (REPO / "data", REPO / "figures", REPO / "paper", REPO / "build")
    assert p.quick == REPO / "build" / "quick"
    assert "site-packages" not in p.root.parts


def test_paths_are_resolved_when_used_not_at_import(tmp_path, monkeypatch):
    one, two = _fake_repo(tmp_path / "one"), _fake_repo(tmp_path / "two")
    monkeypatch.setenv("BBN_ROOT", str(one))
    assert io.paths().root == one.resolve() and io.paths().data == one.resolve() / "data"
    monkeypatch.setenv("BBN_ROOT", str(two))  # the same process, the module already imported
    assert io.paths().root == two.resolve()
    io.paths.cache_clear()
    assert io.paths().root == two.resolve()
    monkeypatch.delenv("BBN_ROOT")
    monkeypatch.chdir(one / "notebooks" / "deep")  # found from the working directory of the call
    assert io.paths().root == one.resolve()
    assert io.paths(two).paper == two.resolve() / "paper"  # an explicit root wins
    assert not {"ROOT", "DATA_DIR", "FIGURES_DIR", "PAPER_DIR", "QUICK_ROOT"} & set(vars(io))  # no module state


def test_set_root_sets_the_variable_and_nothing_else(tmp_path, monkeypatch):
    monkeypatch.setenv("BBN_ROOT", str(io.paths().root))
    before = dict(vars(io))
    assert io.set_root(tmp_path / "x") == (tmp_path / "x").resolve()
    assert os.environ["BBN_ROOT"] == str((tmp_path / "x").resolve()) and io.paths().root == (tmp_path / "x").resolve()
    assert {k for k in vars(io) if vars(io)[k] is not before.get(k)} == set()  # no global rebound


def test_paths_are_computed_from_the_rule(tmp_path):
    repo = _fake_repo(tmp_path)
    env = {k: v for k, v in os.environ.items() if k != "BBN_ROOT"}
    code = "from bbn import io; print(io.paths().root); print(io.paths().data); print(io.git_commit())"
    lines = subprocess.run(
        [sys.executable, "-c", code], cwd=repo / "notebooks", env=env, capture_output=True, text=True, check=True
    ).stdout.splitlines()
    assert lines == [str(repo.resolve()), str(repo.resolve() / "data"), "unknown"]  # no git repository there
    env["BBN_ROOT"] = str(tmp_path / "chosen")
    lines = subprocess.run(
        [sys.executable, "-c", code], cwd=repo, env=env, capture_output=True, text=True, check=True
    ).stdout.splitlines()
    assert lines[:2] == [str(tmp_path / "chosen"), str(tmp_path / "chosen" / "data")]


def test_git_commit_reads_the_resolved_repository(tmp_path):
    commit = io.git_commit(REPO)
    assert commit == "unknown" or len(commit.split("-")[0]) == 40
    if commit != "unknown":  # a folder inside the repository is not a repository of its own
        assert io.git_commit(REPO / "src") == "unknown"
    assert io.git_commit(tmp_path) == "unknown"


def test_cli_root_flag_writes_under_root(tmp_path, monkeypatch):
    monkeypatch.setenv("BBN_ROOT", str(io.paths().root))  # --root sets it: restored after the test
    root = tmp_path / "project"
    rc = cli.main(
        [
            "run",
            "stationary",
            "--quick",
            "--agents",
            "bbn",
            "--runs",
            "2",
            "--steps",
            "30",
            "--quiet",
            "--root",
            str(root),
        ]
    )
    assert rc == 0
    (npz,) = (root / "build" / "runs").glob("stationary-*/stationary.npz")  # not the committed data/
    assert not (root / "data").exists()
    meta = json.loads(npz.with_suffix(".json").read_text())
    assert meta["git_commit"] is None and meta["code_dirty"] is None  # tmp_path is no git repository
    assert os.environ["BBN_ROOT"] == str(root.resolve())


def test_cli_root_unwritable_names_the_flag(tmp_path, monkeypatch, capsys):
    if os.geteuid() == 0:
        pytest.skip("root can write anywhere")
    monkeypatch.setenv("BBN_ROOT", str(io.paths().root))  # --root sets it: restored after the test
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    assert cli.main(["run", "stationary", "--quick", "--root", str(locked)]) == 2
    assert "`--root`" in capsys.readouterr().err
