"""Sweeps: plain data, cells, files and cache, bit-identity across jobs and backends, analysis."""

import json

import joblib
import numpy as np
import pytest

from bbn.agents import make_config
from bbn.analysis import robustness, sweeps
from bbn.analysis.sweep_files import SWEEP_METRICS, SweepResult, load_sweep, sweep_paths
from bbn.analysis.sweep_grid import GRIDS, Sweep, default_sweeps
from bbn.analysis.sweeps import run_batch, run_cell, run_sweeps
from bbn.engine.runner import RunSpec, run_experiment
from bbn.report import figures
from bbn.world.schedules import SingleChange

TINY = dict(n_runs=2, n_steps=60, change_step=30, period=20)


def tiny_sweeps():
    return [
        Sweep("single-change", "bbn", {"C": (2.5, 5.0), "gamma": (0.9, 0.95)}, **TINY),
        Sweep("periodic-change", "zeta-rmax", {"m": (0.9, 1.8)}, **TINY),
    ]


# -- plain data -----------------------------------------------------------------------------------
def test_a_sweep_is_plain_hashable_data_that_expands_into_cells():
    sw = Sweep("stationary", "bbn", {"C": [2.5, 5.0, 10.0], "gamma": (0.9, 0.95)}, n_runs=3)
    assert sw.grid == (("C", (2.5, 5.0, 10.0)), ("gamma", (0.9, 0.95)))
    assert hash(sw) == hash(Sweep("stationary", "bbn", (("C", (2.5, 5.0, 10.0)), ("gamma", (0.9, 0.95))), n_runs=3))
    assert sw.params == ("C", "gamma") and sw.shape == (3, 2) and sw.name == "bbn_C-x-gamma_stationary"
    cells = sw.cells()
    assert [idx for idx, _ in cells] == [(i, j) for i in range(3) for j in range(2)]
    idx, cfg = cells[3]  # C = 5, gamma = 0.95
    ((_, agent_cfg),) = cfg.agent_configs()
    assert idx == (1, 1) and (agent_cfg.C, agent_cfg.gamma, cfg.n_runs, cfg.agents) == (5.0, 0.95, 3, ("bbn",))
    assert sw.default_index() == (1, 1)
    q = sw.quick()
    assert (q.n_runs, q.n_steps, q.change_step, q.period, q.grid) == (3, 300, 150, 100, sw.grid)


def test_the_hash_follows_every_number_deciding_field():
    base = Sweep("stationary", "bbn", {"C": (5.0,)})
    assert base.hash() == Sweep("stationary", "bbn", {"C": (5.0,)}).hash()
    for other in (
        Sweep("stationary", "bbn", {"C": (5.0, 10.0)}),
        Sweep("stationary", "bbn", {"C": (5.0,)}, seed=1),
        Sweep("stationary", "bbn", {"C": (5.0,)}, n_runs=5),
        Sweep("stationary", "bbn", {"C": (5.0,)}, fixed={"backup": "converge"}),
    ):
        assert other.hash() != base.hash()


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(experiment="nope"), "`experiment`"),
        (dict(agent="nope"), "`agent`"),
        (dict(grid={}), "one or two"),
        (dict(grid={"C": (1.0,), "gamma": (0.9,), "delta": (0.9,)}), "one or two"),
        (dict(grid={"C": ()}), "no values"),
        (dict(grid={"C": (1.0, 1.0)}), "twice"),
        (dict(grid={"zeta": (1.0,)}), "not a parameter"),
        (dict(grid={"C": (-1.0,)}), "`C`"),
        (dict(grid={"C": (1.0,)}, fixed={"C": 2.0}), "appears twice"),
    ],
)
def test_bad_sweeps_raise_naming_the_problem(kw, match):
    args = dict(experiment="stationary", agent="bbn", grid={"C": (5.0,)}) | kw
    with pytest.raises(ValueError, match=match):
        Sweep(**args)


def test_default_sweeps_are_centred_on_the_papers_values():
    paper = {"C": 5.0, "gamma": 0.95, "delta": 0.98, "k": 10, "m": 0.9, "beta": 3.0}
    full = default_sweeps()
    assert len(full) == 12 and {(s.experiment, s.agent) for s in full} == {
        (e, a) for e in ("stationary", "single-change", "periodic-change") for a in GRIDS
    }
    for sw in full:
        assert (sw.n_runs, sw.n_steps) == (20, 3000) and len(sw.params) == 2
        for (p, vals), d in zip(sw.grid, sw.default_index()):
            assert vals[d] == paper[p] and d == len(vals) // 2, (sw.name, p)
    for sw in default_sweeps(quick=True):
        assert sw.shape == (2, 2) and sw.n_runs == 3 and sw.default_index() == (0, 0)


# -- one cell -------------------------------------------------------------------------------------
def test_a_cell_is_one_run_experiment_call_reduced_to_summary_metrics():
    sw = tiny_sweeps()[0]
    _, cfg = sw.cells()[1]
    metrics, wall = run_cell(cfg)
    assert set(metrics) == set(SWEEP_METRICS) and wall > 0
    res = run_experiment(
        [("bbn", make_config("bbn", C=2.5, gamma=0.95))],
        RunSpec(n_runs=2, n_steps=60, schedule=SingleChange(step=30), progress=False),
    )
    r, l1 = res.reward_ext[0], res.transition_error_l1[0]
    np.testing.assert_array_equal(metrics["cum_reward_final"], r.sum(axis=1))
    np.testing.assert_array_equal(metrics["l1_final"], l1[:, -1])
    np.testing.assert_allclose(metrics["cum_reward_auc"], np.cumsum(r, axis=1).mean(axis=1))
    np.testing.assert_allclose(metrics["l1_auc"], l1.mean(axis=1))
    np.testing.assert_array_equal(metrics["policy_value_error_final"], res.policy_value_error[0, :, -1])


# -- one batch ------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "agent, experiment", [("bbn", "periodic-change"), ("zeta-eb", "single-change"), ("bbn-ns", "stationary")]
)
def test_the_cells_of_a_sweep_in_one_batch_equal_each_cell_computed_alone(agent, experiment):
    """Quick sizes: every cell of a 2 x 2 grid (non-default cells included) computed in one batch,
    with the swept parameters as per-run values and run indices 0..R-1 per cell, equals the cell
    computed alone, bit for bit; so does a batch of a chunk of the cells."""
    d = Sweep(experiment, agent, GRIDS[agent]).default_index()
    grid = tuple((p, vals[di - 1 : di + 1]) for (p, vals), di in zip(GRIDS[agent], d))  # defaults in the last cell
    sw = Sweep(experiment, agent, grid).quick()
    cells = sw.cells()
    batched, wall = run_batch(sw, [idx for idx, _ in cells])
    assert len(batched) == 4 and wall > 0
    cfg, runs = sw.batch_config([idx for idx, _ in cells])
    assert cfg.n_runs == 4 * sw.n_runs and list(runs) == [0, 1, 2] * 4
    for (idx, cell), metrics in zip(cells, batched):
        alone, _ = run_cell(cell)
        for m in SWEEP_METRICS:
            assert np.array_equal(metrics[m], alone[m]), (idx, m)
    chunk, _ = run_batch(sw, [cells[2][0], cells[1][0]])
    for m in SWEEP_METRICS:
        assert np.array_equal(chunk[0][m], batched[2][m]) and np.array_equal(chunk[1][m], batched[1][m])
    assert not all(np.array_equal(batched[0][m], batched[3][m]) for m in SWEEP_METRICS)  # the cells differ


def test_sweeps_are_chunked_for_the_workers_and_by_the_fields_an_agent_takes_only_as_one_number(tmp_path, monkeypatch):
    from bbn.agents.planning import ZetaEBAgent

    monkeypatch.setattr(ZetaEBAgent, "SCALAR_ONLY", ("gamma",))  # an agent that takes gamma as one number
    sw = Sweep("stationary", "zeta-eb", {"gamma": (0.9, 0.95), "beta": (1.5, 3.0, 6.0)}, **TINY)
    tasks = sweeps._chunks([sw], [0], jobs=1)  # one batch per gamma
    assert sorted(sorted(idxs) for _, idxs in tasks) == [[(0, 0), (0, 1), (0, 2)], [(1, 0), (1, 1), (1, 2)]]
    bbn = tiny_sweeps()[0]
    assert [len(idxs) for _, idxs in sweeps._chunks([bbn], [0], jobs=1)] == [4]
    assert [len(idxs) for _, idxs in sweeps._chunks([bbn], [0], jobs=2)] == [2, 2]
    (res,) = run_sweeps([sw], jobs=1, progress=False, data_dir=tmp_path)
    for idx, cell in sw.cells():
        alone, _ = run_cell(cell)
        assert all(np.array_equal(res.per_run[m][idx], alone[m]) for m in SWEEP_METRICS), idx


# -- files, cache, parallel bit-identity ----------------------------------------------------------
def _arrays(result):
    return {k: v for k, v in result.arrays().items() if k != "cell_wall_time_s"}


@pytest.mark.slow  # over ~10 s: not in the quick selection
def test_files_cache_and_bit_identity_for_any_jobs_and_backend(tmp_path):
    serial = run_sweeps(tiny_sweeps(), tmp_path / "j1", jobs=1, progress=False)
    for sw, res in zip(tiny_sweeps(), serial):
        npz, side = sweep_paths(sw.name, tmp_path / "j1")
        assert npz.parent.name == "sweeps" and npz.is_file() and side.is_file()
        meta = json.loads(side.read_text())
        assert (
            meta["config_hash"] == sw.hash()
            and meta["root_seed"] == 0
            and len(meta["cells"]) == res.mean("cum_reward_final").size
        )
        with np.load(npz) as f:
            assert f["cum_reward_final"].shape == sw.shape + (2,)
            assert f["cum_reward_final_mean"].shape == sw.shape
            assert list(f["param_names"]) == list(sw.params)
    runs = {"loky x2": dict(backend="loky"), "threading x2": dict(backend="threading")}
    for label, cfg in runs.items():
        with joblib.parallel_config(**cfg):
            other = run_sweeps(tiny_sweeps(), tmp_path / label.replace(" ", ""), jobs=2, progress=False)
        for a, b in zip(serial, other):
            for k, v in _arrays(a).items():
                assert np.array_equal(v, _arrays(b)[k]), (label, k)
    # reuse: same config hash -> loaded, file untouched; force -> recomputed
    npz, _ = sweep_paths(tiny_sweeps()[0].name, tmp_path / "j1")
    mtime = npz.stat().st_mtime_ns
    again = run_sweeps(tiny_sweeps(), tmp_path / "j1", jobs=1, progress=False)
    assert [r.computed for r in again] == [False, False] and npz.stat().st_mtime_ns == mtime
    for k, v in _arrays(serial[0]).items():
        assert np.array_equal(v, _arrays(again[0])[k])
    assert run_sweeps(tiny_sweeps()[:1], tmp_path / "j1", force=True, progress=False)[0].computed


def test_load_sweep_refuses_missing_or_stale_data(tmp_path):
    with pytest.raises(ValueError, match="no up-to-date data"):
        load_sweep(tiny_sweeps()[1], tmp_path)
    with pytest.raises(ValueError, match="`jobs`"):
        run_sweeps(tiny_sweeps(), tmp_path, jobs=0)


def test_cli_prints_the_wall_time_and_honours_backend_and_jobs(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(sweeps, "default_sweeps", lambda quick=False: tiny_sweeps()[1:])
    rc = sweeps.main(["--jobs", "2", "--backend", "threading", "--out", str(tmp_path), "--quiet"])
    out = capsys.readouterr().out
    assert rc == 0 and "wall time" in out and "backend=threading" in out and "2 cells computed" in out
    assert sweep_paths(tiny_sweeps()[1].name, tmp_path)[0].is_file()
    assert sweeps.main(["--out", str(tmp_path), "--quiet"]) == 0
    assert "1 sweeps reused" in capsys.readouterr().out
    assert sweeps.main(["--jobs", "0", "--out", str(tmp_path)]) == 2
    assert "`--jobs`" in capsys.readouterr().err
    assert sweeps.main(["--backend", "nope", "--out", str(tmp_path)]) == 2
    assert "Invalid backend" in capsys.readouterr().err


# -- analysis -------------------------------------------------------------------------------------
def _fake(experiment, agent, grid, means):
    sw = Sweep(experiment, agent, grid, n_runs=2)
    m = np.asarray(means, dtype=float)
    per_run = {k: np.stack([m - 1.0, m + 1.0], axis=-1) for k in SWEEP_METRICS}  # mean m, sem 1
    return SweepResult(sw, per_run, np.zeros(sw.shape))


def test_robustness_table_by_hand():
    C = (1.25, 2.5, 5.0, 10.0, 20.0)
    gamma = (0.8, 0.9, 0.95, 0.975, 0.9875)
    means = np.zeros((5, 5))
    means[1:4, 1:4] = [[10, 12, 9], [7, 8, 14], [9, 11, 10]]  # the block around the default (2, 2)
    means[4, 0], means[0, 4] = -50, 30  # outside it
    a = _fake("stationary", "bbn", {"C": C, "gamma": gamma}, means)
    b = _fake("stationary", "zeta-rmax", {"m": (0.45, 0.9, 1.8)}, [40, 30, 35])
    c = _fake("single-change", "bbn", {"C": C}, [0, 1, 2, 3, 4])
    df = robustness.robustness_table([a, b, c]).set_index(["setting", "agent"])
    bbn, zeta = df.loc[("stationary", "bbn")], df.loc[("stationary", "zeta-rmax")]
    assert bbn["default"] == 8 and zeta["default"] == 30 and bbn["between_agents"] == 22
    assert bbn["local_spread"] == 14 - 7 and bbn["grid_spread"] == 80
    assert bbn["spread_p1"] == 12 - 8 and bbn["spread_p2"] == 14 - 7  # C alone, gamma alone
    assert zeta["spread_p1"] == 10 and np.isnan(zeta["spread_p2"])
    assert zeta["local_spread"] == 10 and zeta["grid_spread"] == 10  # 3 values: the block is the grid
    assert bbn["local_ratio"] == pytest.approx(7 / 22) and bool(bbn["robust"])
    assert zeta["local_ratio"] == pytest.approx(10 / 22)
    assert bbn["sem_median"] == pytest.approx(1.0)  # runs m - 1, m + 1: sd sqrt 2, sem 1
    single = df.loc[("single-change", "bbn")]  # one agent: no gap, no ratio
    assert single["local_spread"] == 2 and single["between_agents"] == 0 and not single["robust"]


def test_robustness_verdict_follows_the_rule():
    grid = {"C": (2.5, 5.0, 10.0)}
    spreads = {"supported": 5.0, "contradicted": 50.0}
    for expected, spread in spreads.items():
        results = []
        for e in ("stationary", "single-change", "periodic-change"):
            results.append(_fake(e, "bbn", grid, [0.0, 0.0, spread]))
            results.append(_fake(e, "zeta-rmax", {"m": (0.45, 0.9)}, [20.0, 20.0]))  # gap 20
        verdict, statistic = robustness.robustness_verdict(results, reading="absolute")
        assert verdict == expected and "stationary" in statistic, statistic
    # a large ratio within the noise (sem 1 per cell here: 3 sem = 3 > spread 2.5 > gap 2) is inconclusive
    results = []
    for e in ("stationary", "single-change", "periodic-change"):
        results.append(_fake(e, "bbn", grid, [0.0, 0.0, 2.5]))
        results.append(_fake(e, "zeta-rmax", {"m": (0.45, 0.9)}, [2.0, 2.0]))
    assert robustness.robustness_verdict(results, reading="absolute")[0] == "inconclusive"
    assert robustness.robustness_verdict(results[:2])[0] == "inconclusive"  # settings missing
    with pytest.raises(ValueError, match="reading"):
        robustness.robustness_verdict(results, reading="relative")


def test_comparative_robustness_follows_the_rule():
    """C8's comparative reading: BBN's local spread against the zeta baselines' (each with its noise)."""
    grid, zgrid = {"C": (2.5, 5.0, 10.0)}, {"m": (0.45, 0.9, 1.8)}
    cases = {"supported": (5.0, 20.0), "contradicted": (50.0, 20.0), "inconclusive": (21.0, 20.0)}
    for expected, (bbn, zeta) in cases.items():
        results = []
        for e in ("stationary", "single-change", "periodic-change"):
            results.append(_fake(e, "bbn", grid, [0.0, 0.0, bbn]))
            results.append(_fake(e, "zeta-rmax", zgrid, [0.0, 0.0, zeta]))
            results.append(_fake(e, "zeta-eb", {"beta": (1.5, 3.0, 6.0)}, [0.0, 0.0, zeta + 10]))
        verdict, statistic = robustness.robustness_verdict(results)
        assert verdict == expected and "[" in statistic, (expected, statistic)


def test_sweep_files_read_by_path(tmp_path):
    res = run_sweeps(tiny_sweeps()[1:], tmp_path, progress=False)[0]
    npz, _ = sweep_paths(res.sweep.name, tmp_path)
    back = sweeps.load_sweep_file(npz)
    assert back.sweep == res.sweep and np.array_equal(back.mean("cum_reward_final"), res.mean("cum_reward_final"))
    assert robustness.robustness_from_files([npz]) is None  # not a full set of sweeps
    with pytest.raises(ValueError, match="`npz`"):
        sweeps.load_sweep_file(tmp_path / "nope.npz")


def test_plot_heatmap_draws_every_cell(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2)
    r2 = _fake("stationary", "bbn", {"C": (2.5, 5.0), "gamma": (0.9, 0.95, 0.975)}, [[1, 2, 3], [4, 5, 6]])
    r1 = _fake("stationary", "zeta-rmax", {"m": (0.45, 0.9)}, [1, 2])
    im = figures.plot_heatmap(axes[0], r2)
    figures.plot_heatmap(axes[1], r1, fmt="{:.1f}")
    assert im.get_array().shape == (2, 3) and len(axes[0].texts) == 6 and len(axes[1].texts) == 2
    assert len(axes[0].patches) == 1  # the default cell (C = 5, gamma = 0.95) is outlined
    plt.close(fig)


# -- my notebooks' contract (their execution is tested with every notebook) -----------------------
@pytest.mark.parametrize("name", ["05_kl_ucb.ipynb", "06_sensitivity.ipynb"])
def test_notebook_contract(name):
    import nbformat

    from bbn import io

    nb = nbformat.read(io.paths().root / "notebooks" / name, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert "parameters" in code[0].metadata.get("tags", [])
    assert code[0].source.strip() == "QUICK = False\nOUT = None"
    assert not any(line.lstrip().startswith(("def ", "class ")) for c in code for line in c.source.splitlines())
    if name.startswith("06"):
        sources = [c.source for c in nb.cells]
        rule = next(i for i, s in enumerate(sources) if robustness.ROBUSTNESS_RULE.strip() in s)
        assert nb.cells[rule].cell_type == "markdown"
        assert rule < next(i for i, s in enumerate(sources) if "robustness_verdict" in s)
