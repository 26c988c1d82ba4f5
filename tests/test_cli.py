"""The command line: happy paths and every bad input (one line, exit 2, no file)."""

import json
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bbn.cli import main


def run_main(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_run_writes_npz_and_sidecar_then_reuses_the_cache(tmp_path, capsys):
    args = ("run", "single-change", "--quick", "--agents", "bbn", "zeta-eb", "--out", str(tmp_path), "--quiet")
    assert main(list(args)) == 0
    with np.load(tmp_path / "single-change.npz") as f:
        assert list(f["agents"]) == ["bbn", "zeta-eb"]
        assert f["reward_ext"].shape == (2, 3, 300)
        assert list(f["change_steps"]) == [150]
    meta = json.loads((tmp_path / "single-change.json").read_text())
    for key in ("config", "config_hash", "root_seed", "versions", "git_commit", "wall_time_s", "world"):
        assert key in meta
    assert meta["config"]["agent_configs"]["bbn"]["C"] == 5.0
    mtime = (tmp_path / "single-change.npz").stat().st_mtime_ns
    rc, out, _ = run_main(capsys, *args[:-1])
    assert rc == 0 and "up to date" in out
    assert (tmp_path / "single-change.npz").stat().st_mtime_ns == mtime
    rc, out, _ = run_main(capsys, *args[:-1], "--force")
    assert "wrote" in out


def test_set_overrides_change_the_config_hash(tmp_path, capsys):
    base = ("run", "stationary", "--quick", "--agents", "zeta-rmax", "--out", str(tmp_path))
    main([*base, "--quiet"])
    h1 = json.loads((tmp_path / "stationary.json").read_text())["config_hash"]
    rc, out, _ = run_main(capsys, *base, "--set", "zeta-rmax.m=2")
    meta = json.loads((tmp_path / "stationary.json").read_text())
    assert rc == 0 and "wrote" in out and meta["config_hash"] != h1
    assert meta["config"]["agent_configs"]["zeta-rmax"]["m"] == 2.0


def test_world_command_and_running_on_a_world_file(tmp_path, capsys):
    world = tmp_path / "w.npz"
    rc, out, _ = run_main(capsys, "world", "--seed", "4", "--out", str(world))
    assert rc == 0 and "V*(start)" in out
    with np.load(world) as f:
        assert {"P", "R", "start", "horizon", "V_star"} <= set(f.files)
    rc, _, err = run_main(
        capsys,
        "run",
        "periodic-change",
        "--quick",
        "--agents",
        "bbn",
        "--world",
        str(world),
        "--out",
        str(tmp_path / "d"),
        "--quiet",
    )
    assert rc == 0, err


def test_agents_lists_parameters(capsys):
    rc, out, _ = run_main(capsys, "agents")
    assert rc == 0
    for name in ("bbn", "bbn-ns", "zeta-rmax", "zeta-eb", "epsilon-greedy", "rmax", "beb"):
        assert f"{name}:" in out
    assert "C = 5.0" in out and "delta = 0.98" in out and "m = 0.9" in out


def _bad_worlds(tmp_path):
    P = np.full((3, 2, 3), 1 / 3)
    (tmp_path / "text.npz").write_text("not a zip")
    np.savez(tmp_path / "noP.npz", R=np.zeros(3))
    np.savez(tmp_path / "shape.npz", P=np.ones((3, 3)))
    np.savez(tmp_path / "neg.npz", P=-P)
    nan = P.copy()
    nan[0, 0, 0] = np.nan
    np.savez(tmp_path / "nan.npz", P=nan)
    np.savez(tmp_path / "rows.npz", P=P * 1.1)
    return {
        "missing.npz": "not found",
        "text.npz": "not a readable .npz",
        "noP.npz": "lacks the array `P`",
        "shape.npz": "shape (S, A, S)",
        "neg.npz": "non-negative",
        "nan.npz": "finite",
        "rows.npz": "sum to 1",
    }


BAD = [
    (("run", "nonsense"), "`experiment`"),
    (("run", "stationary", "--agents", "bbn", "nope"), "`--agents`"),
    (("run", "stationary", "--runs", "0"), "`--runs`"),
    (("run", "stationary", "--runs", "2.5"), "`--runs`"),
    (("run", "stationary", "--steps", "-5"), "`--steps`"),
    (("run", "stationary", "--steps", "abc"), "`--steps`"),
    (("run", "stationary", "--set", "bbn.C=-1"), "`C`"),
    (("run", "stationary", "--set", "bbn.gamma=1"), "`gamma`"),
    (("run", "stationary", "--set", "bbn-ns.delta=0"), "`delta`"),
    (("run", "stationary", "--set", "bbn-ns.delta=1.5"), "`delta`"),
    (("run", "stationary", "--set", "bbn.nope=1"), "`--set bbn.nope`"),
    (("run", "stationary", "--set", "bbn.C=high"), "`--set bbn.C`"),
    (("run", "stationary", "--set", "bbnC=1"), "`--set`"),
    (("run", "stationary", "--set", "ghost.C=1"), "`--set ghost.C`"),
    (("run", "stationary", "--set", "bbn.backup=sideways"), "`backup`"),
    (("run", "stationary", "--agents", "bbn", "--set", "rmax.m=3"), "`--set rmax.m`"),
]


@pytest.mark.parametrize("argv, needle", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_input_is_one_line_exit_2_nothing_written(tmp_path, capsys, argv, needle):
    out_dir = tmp_path / "out"
    rc, _, err = run_main(capsys, *argv, "--quick", "--out", str(out_dir))
    assert rc == 2
    assert len(err.strip().splitlines()) == 1 and needle in err, err
    assert not out_dir.exists() or not any(out_dir.iterdir())


def test_malformed_world_files(tmp_path, capsys):
    for name, needle in _bad_worlds(tmp_path).items():
        out_dir = tmp_path / f"out-{name}"
        rc, _, err = run_main(
            capsys, "run", "stationary", "--quick", "--world", str(tmp_path / name), "--out", str(out_dir)
        )
        assert rc == 2, name
        assert len(err.strip().splitlines()) == 1 and needle in err and "`--world`" in err, (name, err)
        assert not out_dir.exists() or not any(out_dir.iterdir())


def test_unwritable_output_directory(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc, _, err = run_main(capsys, "run", "stationary", "--quick", "--out", str(blocker / "sub"))
    assert rc == 2 and "`--out`" in err


def test_no_traceback_through_the_real_entry_point(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "bbn", "run", "stationary", "--steps", "0"], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


# --- `agents` shows what each registered agent starts from ------------------------------------------
def _agent_block(out: str, name: str) -> str:
    lines = out.splitlines()
    start = lines.index(next(line for line in lines if line.startswith(f"{name}:")))
    end = next((i for i in range(start + 1, len(lines)) if not lines[i].startswith(" ")), len(lines))
    return "\n".join(lines[start:end])


def test_agents_shows_the_defaults_an_agent_is_registered_with(capsys, monkeypatch):
    from bbn.agents import REGISTRY, AgentSpec, BBNAgent, BBNConfig

    spec = AgentSpec(
        BBNConfig, BBNAgent, "BBN at C = 2 with the KL-UCB index", defaults=(("C", 2.0), ("index", "kl-ucb"))
    )
    monkeypatch.setitem(REGISTRY, "bbn-c2", spec)
    rc, out, _ = run_main(capsys, "agents")
    block = _agent_block(out, "bbn-c2")
    assert rc == 0 and "    C = 2.0  " in block and "    index = 'kl-ucb'  " in block, block
    assert "C = 5.0" not in block and "index = 'ucb'" not in block
    assert "    C = 5.0  " in _agent_block(out, "bbn")  # the class defaults stay for the others


# --- `run` without --out never writes the committed data/ -------------------------------------------
REPO = Path(__file__).resolve().parents[1]


def _tree(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture
def project(tmp_path, monkeypatch):
    """A project root holding copies of committed data files; `io`'s folders restored after the test."""
    from bbn import io

    monkeypatch.setenv("BBN_ROOT", str(io.paths().root))  # --root sets it: restored after the test
    root = tmp_path / "project"
    (root / "data").mkdir(parents=True)
    for name in ("stationary.npz", "stationary.json", "stationary.world.npz", "world_census.json"):
        shutil.copy2(REPO / "data" / name, root / "data" / name)
    return root


def test_a_quick_run_leaves_the_committed_data_byte_identical(project, capsys):
    before = _tree(project / "data")
    rc, out, err = run_main(capsys, "run", "stationary", "--quick", "--root", str(project))
    assert rc == 0, err
    written = project / "build" / "quick" / "data" / "stationary.npz"
    assert written.is_file() and f"wrote {written}" in out  # says where
    assert _tree(project / "data") == before


def test_another_config_goes_to_its_own_build_folder(project, capsys):
    before = _tree(project / "data")
    rc, out, err = run_main(
        capsys, "run", "stationary", "--runs", "2", "--steps", "20", "--agents", "bbn", "--root", str(project)
    )
    assert rc == 0, err
    (npz,) = (project / "build" / "runs").glob("stationary-*/stationary.npz")
    meta = json.loads(npz.with_suffix(".json").read_text())
    assert npz.parent.name == f"stationary-{meta['config_hash']}" and str(npz) in out
    assert _tree(project / "data") == before


def test_a_result_of_the_same_config_in_data_is_reused_not_rewritten(project, capsys):
    quick = ("run", "stationary", "--quick", "--root", str(project), "--quiet")
    assert main([*quick, "--out", str(project / "data")]) == 0  # as the data steps would write it
    before = _tree(project / "data")
    rc, out, _ = run_main(capsys, *quick[:-1])
    assert rc == 0 and out.strip() == f"up to date (same config hash): {project / 'data' / 'stationary.npz'}"
    assert not (project / "build").exists()
    rc, out, _ = run_main(capsys, *quick[:-1], "--force")  # recomputed, into build/, not over data/
    assert rc == 0 and str(project / "build" / "quick" / "data" / "stationary.npz") in out
    assert _tree(project / "data") == before


# --- a relative --world, and what the errors name -----------------------------------------------------
def test_a_relative_world_is_read_from_the_working_directory_not_from_root(tmp_path, capsys, monkeypatch):
    from bbn import io

    monkeypatch.setenv("BBN_ROOT", str(io.paths().root))  # --root sets it: restored after the test
    old_root, root, here = tmp_path / "old", tmp_path / "given", tmp_path / "here"
    for seed, folder in enumerate((old_root, root, here), start=4):
        assert main(["world", "--seed", str(seed), "--out", str(folder / "w.npz")]) == 0
    capsys.readouterr()
    monkeypatch.setenv("BBN_ROOT", str(old_root))  # the root before --root is applied holds a w.npz too
    run = (
        "run",
        "stationary",
        "--runs",
        "2",
        "--steps",
        "20",
        "--agents",
        "bbn",
        "--world",
        "w.npz",
        "--root",
        str(root),
        "--quiet",
    )
    monkeypatch.chdir(here)
    assert run_main(capsys, *run)[0] == 0
    (side,) = (root / "build" / "runs").glob("stationary-*/stationary.json")
    assert json.loads(side.read_text())["world_sha256"] == io.file_sha256(here / "w.npz")
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.chdir(empty)  # neither w.npz of a root is used: the working directory has none
    shutil.rmtree(root / "build")
    rc, _, err = run_main(capsys, *run)
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert "`--world` file not found: w.npz" in err and "working directory" in err, err
    assert not (root / "build").exists()


def test_an_unwritable_default_folder_names_what_the_user_gave(tmp_path, capsys, monkeypatch):

    monkeypatch.delenv("BBN_ROOT", raising=False)
    root = tmp_path / "a project"
    (root / "data").mkdir(parents=True)
    (root / "build").write_text("a file where the build folder would go")  # unwritable, even for root
    monkeypatch.chdir(root)  # the root as found from the working directory (no $BBN_ROOT)
    rc, _, err = run_main(capsys, "run", "stationary", "--quick")
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert "--root" not in err and "the project root" in err and shlex.quote(str(root)) in err, err
    assert "`--out DIR`" in err
    rc, _, err = run_main(capsys, "run", "stationary", "--quick", "--root", str(root))
    assert rc == 2 and f"`--root` {shlex.quote(str(root))}: its folder" in err, err
    rc, _, err = run_main(capsys, "run", "stationary", "--quick", "--out", str(root / "build" / "x"))
    assert rc == 2 and err.startswith(f"bbn: error: `--out` directory {shlex.quote(str(root / 'build' / 'x'))}"), err


def test_paths_in_hints_are_quoted_for_a_shell(tmp_path, capsys):
    from bbn.engine import experiments

    folder = tmp_path / "with space"
    folder.mkdir()
    rc, _, err = run_main(capsys, "world", "--out", str(folder))
    assert rc == 2 and shlex.quote(str(folder / "world.npz")) in err and "'" in err, err
    with pytest.raises(ValueError) as exc:
        experiments.load("stationary", folder)
    hint = str(exc.value).split("run `", 1)[1].split("`", 1)[0]
    assert shlex.split(hint)[-2:] == ["--out", str(folder)], hint  # pastes into a shell as one argument
