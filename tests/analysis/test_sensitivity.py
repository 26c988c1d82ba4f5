"""bbn.analysis.sensitivity: the alternatives as data, their configs, and a tiny end-to-end run."""

from dataclasses import replace

import numpy as np
import pytest

from bbn.analysis import alternatives, verdicts
from bbn.analysis import claims as cl
from bbn.analysis import sensitivity as se
from bbn.engine.config import EXPERIMENTS, ExperimentConfig
from bbn.engine.experiments import load, run
from bbn.report import figures, markdown


def test_alternatives_are_valid_plain_data():
    labels = [a.label for a in (se.DEFAULT, *se.ALTERNATIVES)]
    assert len(set(labels)) == len(labels)
    for alt in se.ALTERNATIVES:
        assert alt.experiments, alt.label
        for name in alt.experiments:
            cfg = se.alternative_config(ExperimentConfig(name), alt)  # validates every override
            changed = alt.agents_changed  # only the agents the alternative changes run (all: a new world)
            assert cfg.agents == tuple(a for a in se.AGENTS if changed is None or a in changed), alt.label
            assert cfg.agents, alt.label
            assert cfg.hash() != ExperimentConfig(name, agents=se.AGENTS).hash(), alt.label
    # the brief's axes are all there
    changed = {k for a in se.ALTERNATIVES for k, _ in a.config} | {
        (g, p) for a in se.ALTERNATIVES for g, p, _ in a.overrides
    }
    assert {
        "world_per_run",
        "red",
        "change_mode",
        ("bbn", "backup"),
        ("bbn-ns", "reading"),
        ("zeta-rmax", "m"),
    } <= changed


def test_red_cells_must_be_interior():
    assert alternatives.check_interior((7, 11, 13, 17)) == (7, 11, 13, 17)
    with pytest.raises(ValueError, match="interior"):
        alternatives.check_interior((6, 10))  # 10 is on the left border
    with pytest.raises(ValueError, match="interior"):
        se.Alternative("bad", "N1", "border cells", ("periodic-change",), config=(("red", (0, 6)),))
    with pytest.raises(ValueError, match="config"):
        se.Alternative("bad", "-", "not a field", ("stationary",), config=(("gamma", 0.9),))


def test_config_from_meta_round_trip():
    cfg = ExperimentConfig("single-change", red=(7, 11, 13, 17), overrides=(("bbn", "C", 2.0),)).quick()
    meta = {"config": cfg.to_dict(), "config_hash": cfg.hash()}
    assert se.config_from_meta(meta) == cfg
    with pytest.raises(ValueError, match="config hash"):
        se.config_from_meta({"config": cfg.to_dict(), "config_hash": "0" * 16})


def test_affected_rows():
    c1, c3 = cl.CLAIMS[0], cl.CLAIMS[2]
    by = {a.label: a for a in se.ALTERNATIVES}
    assert not se._affected(by["eq6-recursive"], c3, "bbn")  # bbn-ns only
    assert se._affected(by["eq6-recursive"], c3, "bbn-ns")
    assert not se._affected(by["swap-states"], c1, "bbn")  # single change only
    assert se._affected(by["zeta-rmax-m2"], c3, "bbn")  # a baseline of the claim changed
    assert se._affected(by["world-per-run"], c1, "bbn")


@pytest.mark.slow  # over ~10 s: not in the quick selection
def test_tiny_end_to_end(tmp_path):
    # the default data: small but with every metric defined (changes after >= 50 steps)
    base = dict(agents=se.AGENTS, n_runs=3, n_steps=160, change_step=80, period=60, eval_every=40)
    for name in EXPERIMENTS:
        run(ExperimentConfig(name, **base), tmp_path, progress=False)
    alts = [a for a in se.ALTERNATIVES if a.label in ("zeta-rmax-m2", "swap-states")]
    done = se.run_alternatives(tmp_path, alts, n_jobs=1)
    assert sorted(done["experiment"]) == sorted([*EXPERIMENTS, "single-change"])
    assert done["computed"].all()
    assert not se.run_alternatives(tmp_path, alts, n_jobs=1)["computed"].any()  # cached

    # an alternative keeps per-run metrics only, of the agents it changes; spliced into the default
    # data, they are bit for bit what a run of every agent under the alternative gives
    a1, m1 = load("single-change", se.alternative_dir(tmp_path, alts[0]))
    assert "reward_ext" not in a1 and m1["summary"].startswith("bbn.analysis.claims.summarise[recovery_threshold=")
    assert list(a1["agents"]) == ["zeta-rmax"]
    spliced = se._spliced(
        "single-change",
        tmp_path,
        se.alternative_dir(tmp_path, alts[0]),
        lambda base: se.alternative_config(base, alts[0]),
        "test",
        "rerun",
    )
    full_cfg = replace(se.config_from_meta(m1), agents=se.AGENTS, overrides=se.config_from_meta(m1).overrides)
    summariser = cl.Summariser(cl.published_constants(tmp_path))
    full, _ = load("single-change", run(full_cfg, tmp_path / "full", progress=False, summarise=summariser)[0].parent)
    assert list(full["agents"]) == list(se.AGENTS) and sorted(spliced) == sorted(full)
    for key in (k for k in full if k.startswith(cl.SUMMARY_PREFIX)):
        assert np.array_equal(spliced[key], full[key]), key

    long = se.decide_alternatives(tmp_path, alts, n_resamples=99, n_jobs=1)
    wide = se.verdict_table(long)
    assert list(wide.columns) == ["default", "zeta-rmax-m2", "swap-states"]
    assert set(np.unique(wide.to_numpy())) <= set(verdicts.VERDICTS)
    # the default column is exactly bbn.analysis.claims on the default data
    data = {n: load(n, tmp_path)[0] for n in EXPERIMENTS}
    ref = cl.decide_claims(data, secondary_metrics=False, readings=False, n_resamples=99)
    assert [r.verdict for r in ref] == list(wide["default"])
    # unaffected rows carry the default's verdict
    un = long[~long["affected"]]
    assert len(un) and (un["alternative"] == "swap-states").all()
    for (claim, variant), v in un.groupby(["claim", "variant"])["claim_verdict"].first().items():
        assert v == wide.loc[(claim, variant), "default"]

    text = markdown.sensitivity_markdown(long, alts, cl.decide_robustness(tmp_path))
    assert text == markdown.sensitivity_markdown(long, alts, cl.decide_robustness(tmp_path))
    assert "| C8 | - | pending (sweeps) |" in text and str(tmp_path) not in text
    fig = figures.verdict_grid_figure(long)
    assert len(fig.axes) == 2 and "S supported" in fig.axes[1].texts[0].get_text()  # the grid and its key


def test_alternatives_need_current_default_data(tmp_path):
    cfg = ExperimentConfig("stationary", agents=se.AGENTS, n_runs=2, n_steps=40, eval_every=20)
    run(cfg, tmp_path, progress=False)
    side = tmp_path / "stationary.json"
    side.write_text(side.read_text().replace('"source_hash": "', '"source_hash": "old'))
    alt = replace(se.ALTERNATIVES[0], experiments=("stationary",))
    with pytest.raises(ValueError, match="another version of the engine"):
        se.jobs(tmp_path, [alt])


# --- Re23's worlds, cr sums, Re23's conventions -------------------------------------------------
def test_re23_worlds_are_in_the_repository_and_fit_the_schedules():
    from bbn import io
    from bbn.world.gridworld import GridConfig, follows_path, intended_cell, reachable_cells
    from bbn.world.mdp import load_world, value_iteration

    grid = GridConfig()
    for f in alternatives.RE23_WORLD_FILES:
        w = load_world(io.paths().root / f)
        assert w.P.shape == (25, 5, 25) and (w.start, w.horizon) == (0, 30)
        assert np.array_equal(w.R, np.where(np.isin(np.arange(25), grid.gray), -1.0, 0.0) + (np.arange(25) == 14))
        for s in range(25):  # the grid's moves: support on the reachable cells, intended move most likely
            for a in range(5):
                assert set(np.flatnonzero(w.P[s, a])) <= set(reachable_cells(s, grid.shape))
                assert np.argmax(w.P[s, a]) == intended_cell(s, a, grid.shape)
        Q, _ = value_iteration(w.r_sa, w.P, grid.gamma, tol=1e-10)
        assert follows_path(Q, grid.path, grid.shape)  # the figure's optimal path, as our worlds


def test_world_files_run_i_on_file_i_mod_n(tmp_path):
    from bbn import io
    from bbn.engine.runner import RunSpec, run_experiment
    from bbn.world.mdp import load_world

    files = alternatives.RE23_WORLD_FILES[:2]
    cfg = ExperimentConfig(
        "periodic-change",
        agents=("bbn", "zeta-rmax"),
        n_runs=3,
        n_steps=120,
        period=40,
        eval_every=40,
        world_files=files,
    )
    run(cfg, tmp_path, progress=False)  # the files have no layout: the grid's (red cells, moves) is used
    a, meta = load("periodic-change", tmp_path)
    assert "world_files[i mod 2]" in meta["world"]
    assert se.config_from_meta(meta) == cfg
    # run 2 is on the first file: the same numbers as run 2 computed alone on that world
    w0 = load_world(io.paths().root / files[0])
    from dataclasses import replace as dc_replace

    from bbn.world.gridworld import GridConfig

    alone = run_experiment(
        cfg.agent_configs(),
        RunSpec(
            n_runs=3,
            n_steps=120,
            schedule=cfg.schedule(),
            eval_every=40,
            world=dc_replace(w0, layout=GridConfig().layout),
            runs=[2],
        ),
    )
    assert np.array_equal(alone.reward_ext[:, 0], a["reward_ext"][:, 2])
    assert np.array_equal(alone.transition_error_l1[:, 0], a["transition_error_l1"][:, 2])
    with pytest.raises(ValueError, match="world_files"):
        ExperimentConfig("stationary", world_files=files, world_per_run=True)
    with pytest.raises(ValueError, match="world_files"):
        ExperimentConfig("stationary", world_files=())


def test_new_alternatives():
    by = {a.label: a for a in se.ALTERNATIVES}
    cfg = se.alternative_config(ExperimentConfig("single-change"), by["re23-worlds"])
    assert cfg.world_files == alternatives.RE23_WORLD_FILES and len(cfg.world_files) == 10
    cfg = se.alternative_config(ExperimentConfig("stationary"), by["cr-sums"])
    confs = dict(cfg.agent_configs())
    for agent in ("bbn", "bbn-ns"):
        assert (confs[agent].internal, confs[agent].external) == ("sum", "sum")
    assert by["cr-sums"].agents_changed == ("bbn", "bbn-ns")


def test_re23_baselines_alternative():
    if "re23-baselines" in alternatives.PENDING_ALTERNATIVES:
        pytest.skip("pending: needs ExperimentConfig.conventions (the convention profiles)")
    alt = {a.label: a for a in se.ALTERNATIVES}["re23-baselines"]
    cfg = se.alternative_config(ExperimentConfig("stationary"), alt)
    assert cfg.conventions == "re23"
    assert cfg.hash() != ExperimentConfig("stationary", agents=se.AGENTS).hash()


# --- the C verdict map --------------------------------------------------------------------------
def test_c_map_tiny_end_to_end(tmp_path):
    base = dict(agents=se.AGENTS, n_runs=3, n_steps=160, change_step=80, period=60, eval_every=40)
    for name in EXPERIMENTS:
        run(ExperimentConfig(name, **base), tmp_path, progress=False)
    cs = (2.5, 5.0)
    done = se.compute_c_map(tmp_path, n_jobs=1, c_values=cs)
    assert len(done) == 6 and done["computed"].all()
    assert not se.compute_c_map(tmp_path, n_jobs=1, c_values=cs)["computed"].any()  # cached
    a, _ = load("single-change", se.c_map_dir(tmp_path, 2.5))
    assert list(a["agents"]) == ["bbn", "bbn-ns"]  # only the BBN variants are re-run
    assert list(load("stationary", se.c_map_dir(tmp_path, 2.5))[0]["agents"]) == ["bbn"]

    data = se.c_map_data(tmp_path, 2.5)
    a0, _ = load("single-change", tmp_path)
    k = list(a0["agents"]).index("zeta-eb")
    key = cl.SUMMARY_PREFIX + "cum_reward_final"
    s0 = cl.summarise(a0)
    assert np.array_equal(data["single-change"][key][k], s0[key][k])  # baselines reused
    assert not np.array_equal(data["single-change"][key][0], s0[key][0])

    long = se.decide_c_map(tmp_path, c_values=cs, n_resamples=99, n_jobs=1)
    wide = se.c_map_table(long)
    assert list(wide.columns) == ["C = 2.5", "C = 5"]
    # at the paper's C the map is exactly the claims on the default data
    ref = cl.decide_claims(
        {n: load(n, tmp_path)[0] for n in EXPERIMENTS}, secondary_metrics=False, readings=False, n_resamples=99
    )
    assert [r.verdict for r in ref] == list(wide["C = 5"])
    jt = se.joint_table(long)
    assert list(jt["C"]) == [2.5, 5.0] and set(jt.columns) >= set(se.JOINT_CLAIMS)
    answer = se.joint_answer(long)
    assert answer.startswith(("Yes", "No"))
    text = markdown.c_map_markdown(long)
    assert text == markdown.c_map_markdown(long) and answer in text and str(tmp_path) not in text
    assert len(figures.c_map_figure(long).axes) == 2  # the grid and its key


def test_c_map_detects_data_from_other_defaults(tmp_path):
    base = dict(agents=se.AGENTS, n_runs=2, n_steps=100, change_step=50, period=40, eval_every=50)
    for name in EXPERIMENTS:
        run(ExperimentConfig(name, **base), tmp_path, progress=False)
    se.compute_c_map(tmp_path, n_jobs=1, c_values=(1.25,))
    run(ExperimentConfig("stationary", **{**base, "seed": 1}), tmp_path, progress=False)  # new defaults
    with pytest.raises(ValueError, match="rerun compute_c_map"):
        se.c_map_data(tmp_path, 1.25)


# --- C8 and the yardstick of its rule -------------------------------------------------------------
BASES = {"bbn": 0.0, "bbn-ns": 1.0, "zeta-rmax": 2.0, "zeta-eb": 3.0}


def _synthetic_sweeps(monkeypatch, tmp_path, bbn_slope):
    """Every default sweep as a `SweepResult` whose cell means are ``BASES[agent]`` (bbn: plus
    ``bbn_slope * (i + j)``), 2 runs at +-0.01, served by `load_sweep_file` for stand-in files."""
    from bbn.analysis.sweep_files import SweepResult
    from bbn.analysis.sweep_grid import default_sweeps

    results = {}
    (tmp_path / "sweeps").mkdir(exist_ok=True)
    for k, sw in enumerate(default_sweeps()):
        i, j = np.meshgrid(*(np.arange(n) for n in sw.shape), indexing="ij")
        mean = BASES[sw.agent] + (bbn_slope if sw.agent == "bbn" else 0.0) * (i + j)
        per_run = {m: np.stack([mean - 0.01, mean + 0.01], axis=-1) for m in ("cum_reward_final", "l1_final")}
        results[f"{k:02d}.npz"] = SweepResult(sw, per_run, np.zeros(sw.shape))
        (tmp_path / "sweeps" / f"{k:02d}.npz").touch()
    monkeypatch.setattr(se, "load_sweep_file", lambda f: results[f.name])


def _empty_long():
    import pandas as pd

    return pd.DataFrame(
        columns=[
            "alternative",
            "claim",
            "variant",
            "claim_verdict",
            "verdict",
            "affected",
            "metric",
            "baseline",
            "expects",
            "diff",
            "p_holm",
        ]
    )


def test_c8_under_its_yardsticks(tmp_path, monkeypatch):
    # epsilon-greedy's means come from the experiments (here tiny ones)
    for name in EXPERIMENTS:
        run(
            ExperimentConfig(
                name, agents=("epsilon-greedy",), n_runs=2, n_steps=60, change_step=30, period=20, eval_every=30
            ),
            tmp_path,
            progress=False,
        )
    eps = se.experiment_means(tmp_path, ("epsilon-greedy",))
    assert set(eps) == {"cum_reward_final", "l1_final"} and set(eps["l1_final"]) == set(EXPERIMENTS)
    with pytest.raises(ValueError, match="lack agent"):
        se.experiment_means(tmp_path, ("bbn",))
    # bbn's local block (3 x 3 around C = 5, gamma = 0.95: indices 3 and 2) spans 4 grid steps
    _synthetic_sweeps(monkeypatch, tmp_path, 10.0)
    c8 = se.decide_c8(tmp_path)
    assert list(c8["yardstick"].unique()) == list(se.C8_YARDSTICKS)
    assert list(c8.loc[c8["yardstick"] == "default", "setting"]) == [*EXPERIMENTS] * 2  # the settings in order
    defaults = [BASES["bbn"] + 10.0 * 5, *list(BASES.values())[1:]]
    default, absolute = c8[c8["yardstick"] == "default"], c8[c8["yardstick"] == "c8-absolute"]
    assert np.allclose(default["local_spread"], 40.0) and np.allclose(default["between_agents"], np.ptp(defaults))
    assert np.allclose(absolute["local_ratio"], 40.0 / np.ptp(defaults)) and (absolute["verdict"] == "supported").all()
    # the comparative reading: the zeta baselines' grids are flat (spread 0), BBN's moves by 40: contradicted
    assert (default["verdict"] == "contradicted").all() and np.allclose(default["ratio_zeta-rmax"], 0.0)
    for r in c8[c8["yardstick"] == "c8-with-epsilon-greedy"].itertuples():
        assert np.isclose(r.between_agents, np.ptp([*defaults, eps[r.metric][r.setting]["epsilon-greedy"]]))
    assert c8["statistic"].iloc[0].startswith("local ratio of bbn [zeta-R-Max, zeta-EB]")
    # spread 4 against a gap of 5 - 1 = 4: ratio 1, not noise: contradicted; a far epsilon-greedy widens the gap
    _synthetic_sweeps(monkeypatch, tmp_path, 1.0)
    monkeypatch.setattr(
        se,
        "experiment_means",
        lambda data_dir, agents, metrics=se.VERDICT_METRICS: {
            m: {e: {"epsilon-greedy": 1000.0} for e in EXPERIMENTS} for m in metrics
        },
    )
    c8 = se.decide_c8(tmp_path)
    verdicts = c8.groupby("yardstick", sort=False)["verdict"].first()
    assert list(verdicts) == ["contradicted", "contradicted", "supported"]
    text = markdown.sensitivity_markdown(_empty_long(), [], ("contradicted", "x"), c8)
    assert "## C8 and its yardstick" in text and "| `c8-with-epsilon-greedy` |" in text
    assert "C8's verdict changes under `c8-with-epsilon-greedy`." in text
    assert "**C8's verdict depends on how the paper's stated goal is read" in markdown._c8_dependence(c8)[0]
    assert markdown._c8_dependence(c8[c8["yardstick"] == "default"])[0].startswith("C8's verdict is the same")
    assert se.decide_c8(tmp_path / "nothing").empty  # no sweeps yet: nothing to decide
