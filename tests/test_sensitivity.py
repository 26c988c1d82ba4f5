"""bbn.sensitivity: the alternatives as data, their configs, and a tiny end-to-end run."""

from dataclasses import replace

import numpy as np
import pytest

from bbn import claims as cl
from bbn import sensitivity as se
from bbn.experiments import EXPERIMENTS, ExperimentConfig, load, run


def test_alternatives_are_valid_plain_data():
    labels = [a.label for a in (se.DEFAULT, *se.ALTERNATIVES)]
    assert len(set(labels)) == len(labels)
    for alt in se.ALTERNATIVES:
        assert alt.experiments, alt.label
        for name in alt.experiments:
            cfg = se.alternative_config(ExperimentConfig(name), alt)  # validates every override
            assert cfg.agents == se.AGENTS
            assert cfg.hash() != ExperimentConfig(name, agents=se.AGENTS).hash(), alt.label
    # the brief's axes are all there
    changed = {k for a in se.ALTERNATIVES for k, _ in a.config} | {(g, p) for a in se.ALTERNATIVES
                                                                  for g, p, _ in a.overrides}
    assert {"world_per_run", "red", "change_mode", ("bbn", "backup"), ("bbn-ns", "reading"),
            ("zeta-rmax", "m")} <= changed


def test_red_cells_must_be_interior():
    assert se.check_interior((7, 11, 13, 17)) == (7, 11, 13, 17)
    with pytest.raises(ValueError, match="interior"):
        se.check_interior((6, 10))  # 10 is on the left border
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

    # the runs of the agents an override does not touch are bit-identical to the default's
    a0, _ = load("single-change", tmp_path)
    a1, _ = load("single-change", se.alternative_dir(tmp_path, alts[0]))
    for k, agent in enumerate(a1["agents"]):
        if agent != "zeta-rmax":
            for key in ("reward_ext", "reward_int", "transition_error_l1", "policy_value_error"):
                assert np.array_equal(a0[key][list(a0["agents"]).index(agent)], a1[key][k]), (agent, key)

    long = se.decide_alternatives(tmp_path, alts, n_resamples=99, n_jobs=1)
    wide = se.verdict_table(long)
    assert list(wide.columns) == ["default", "zeta-rmax-m2", "swap-states"]
    assert set(np.unique(wide.to_numpy())) <= set(cl.VERDICTS)
    # the default column is exactly bbn.claims on the default data
    data = {n: load(n, tmp_path)[0] for n in EXPERIMENTS}
    ref = cl.decide_claims(data, secondary_metrics=False, n_resamples=99)
    assert [r.verdict for r in ref] == list(wide["default"])
    # unaffected rows carry the default's verdict
    un = long[~long["affected"]]
    assert len(un) and (un["alternative"] == "swap-states").all()
    for (claim, variant), v in un.groupby(["claim", "variant"])["claim_verdict"].first().items():
        assert v == wide.loc[(claim, variant), "default"]

    text = se.sensitivity_markdown(long, alts, cl.decide_robustness(tmp_path))
    assert text == se.sensitivity_markdown(long, alts, cl.decide_robustness(tmp_path))
    assert "| C8 | - | pending (sweeps) |" in text and str(tmp_path) not in text
    fig = se.verdict_grid_figure(long)
    assert len(fig.axes) == 1


def test_alternatives_need_current_default_data(tmp_path):
    cfg = ExperimentConfig("stationary", agents=se.AGENTS, n_runs=2, n_steps=40, eval_every=20)
    run(cfg, tmp_path, progress=False)
    side = tmp_path / "stationary.json"
    side.write_text(side.read_text().replace('"source_hash": "', '"source_hash": "old'))
    alt = replace(se.ALTERNATIVES[0], experiments=("stationary",))
    with pytest.raises(ValueError, match="another version of the engine"):
        se.jobs(tmp_path, [alt])
