"""`bbn world --seed N` writes the world `bbn run --seed N` uses, and every result stores its world."""

import numpy as np

from bbn.cli import main
from bbn.engine.config import ExperimentConfig
from bbn.engine.experiments import run, world_path
from bbn.engine.runner import RunSpec, run_experiment, worlds_for_runs
from bbn.world.gridworld import GridConfig
from bbn.world.mdp import load_world


def _arrays(path):
    with np.load(path) as f:
        return {k: f[k] for k in f.files}


def test_exported_world_reruns_the_experiment_bit_for_bit(tmp_path, capsys):
    world = tmp_path / "w.npz"
    assert main(["world", "--seed", "3", "--out", str(world)]) == 0
    shared, _ = worlds_for_runs([0], 3, world=None, world_per_run=False, grid=GridConfig())
    np.testing.assert_array_equal(load_world(world).P, shared[0].P)
    base = ["run", "single-change", "--quick", "--seed", "3", "--agents", "bbn", "zeta-rmax", "beb", "--quiet"]
    assert main([*base, "--out", str(tmp_path / "gen")]) == 0
    assert main([*base, "--world", str(world), "--out", str(tmp_path / "file")]) == 0
    gen, file = _arrays(tmp_path / "gen" / "single-change.npz"), _arrays(tmp_path / "file" / "single-change.npz")
    assert sorted(gen) == sorted(file)
    for key in gen:
        np.testing.assert_array_equal(gen[key], file[key], err_msg=key)
    # the world stored beside the data reruns it too
    stored = world_path("single-change", tmp_path / "gen")
    np.testing.assert_array_equal(load_world(stored).P, shared[0].P)
    assert main([*base, "--world", str(stored), "--out", str(tmp_path / "stored")]) == 0
    again = _arrays(tmp_path / "stored" / "single-change.npz")
    for key in gen:
        np.testing.assert_array_equal(gen[key], again[key], err_msg=key)


def test_world_of_one_run_of_world_per_run(tmp_path, capsys):
    w1 = tmp_path / "w1.npz"
    assert main(["world", "--seed", "3", "--run", "1", "--out", str(w1)]) == 0
    per_run = run_experiment(
        [("zeta-eb", None)], RunSpec(n_runs=3, n_steps=200, seed=3, world_per_run=True, progress=False)
    )
    alone = run_experiment(
        [("zeta-eb", None)], RunSpec(runs=[1], n_steps=200, seed=3, world=load_world(w1), progress=False)
    )
    np.testing.assert_array_equal(per_run.reward_ext[:, 1], alone.reward_ext[:, 0])
    np.testing.assert_array_equal(per_run.transition_error_l1[:, 1], alone.transition_error_l1[:, 0])
    cfg = ExperimentConfig("stationary", agents=("epsilon-greedy",), seed=3, world_per_run=True).quick()
    path, _ = run(cfg, tmp_path / "d", progress=False)
    stored = world_path("stationary", tmp_path / "d")
    np.testing.assert_array_equal(load_world(stored, run=1).P, load_world(w1).P)
    assert main(["run", "stationary", "--quick", "--world", str(stored), "--out", str(tmp_path / "x"), "--quiet"]) == 2
    assert "run" in capsys.readouterr().err


def test_world_reports_the_experiments_v_star_and_rejects_a_bad_run(tmp_path, capsys):
    assert main(["world", "--seed", "0", "--out", str(tmp_path / "w.npz")]) == 0
    assert "8.665" in capsys.readouterr().out  # V*(start) of the world of `bbn run --seed 0`
    assert main(["world", "--run", "-1", "--out", str(tmp_path / "v.npz")]) == 2
    assert "--run" in capsys.readouterr().err and not (tmp_path / "v.npz").exists()
