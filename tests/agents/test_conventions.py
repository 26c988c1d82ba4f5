"""Convention switches of the baselines, each on a hand-computed case, and the re23 profile."""

import json
import math

import numpy as np
import pytest

from bbn.agents import CONVENTIONS, convention_overrides, make_agent, make_config
from bbn.cli import main
from bbn.engine.config import ExperimentConfig, parse_override
from bbn.engine.runner import RunSpec, run_experiment


def _step(agent, s, a, r, s_next, t=0):
    agent.update(np.array([s]), np.array([a]), np.array([float(r)]), np.array([s_next]), t)


# -- untried pairs: self-loop vs start value ------------------------------------------------------


@pytest.mark.parametrize("planner", ["policy-iteration", "value-iteration"])
def test_untried_pairs_self_loop_vs_start_value_by_hand(planner):
    # BEB, beta = 1, gamma = 0.5, S = A = 2; one visit of (0, 0) -> 1 with reward 0.
    kw = dict(beta=1.0, gamma=0.5, planner=planner, vi_tol=1e-12)
    loop = make_agent("beb", make_config("beb", **kw), 1, 2, 2)
    fixed = make_agent("beb", make_config("beb", untried="start-value", **kw), 1, 2, 2)
    assert np.all(fixed.Q == 4.0)  # (1 + beta) / (1 - gamma)
    _step(loop, 0, 0, 0, 1)
    _step(fixed, 0, 0, 0, 1)
    # start value: untried pairs stay at 4; Q(0,0) = 0 + beta/(1+1) + gamma * V(1) = 0.5 + 0.5 * 4
    np.testing.assert_allclose(fixed.Q[0], [[2.5, 4.0], [4.0, 4.0]], atol=1e-9)
    # self-loop with r_plan = beta / 1 = 1: V(1) = 1 + 0.5 V(1) = 2; Q(0,0) = 0.5 + 0.5 * 2 = 1.5;
    # Q(0,1) = 1 + 0.5 V(0) with V(0) = Q(0,1), so 2
    np.testing.assert_allclose(loop.Q[0], [[1.5, 2.0], [2.0, 2.0]], atol=1e-9)


def test_start_value_of_the_r_max_family_is_r_max_over_one_minus_gamma():
    for name in ("rmax", "zeta-rmax", "epsilon-greedy"):
        agent = make_agent(name, make_config(name, untried="start-value", gamma=0.9), 1, 3, 2)
        assert np.all(agent.Q == pytest.approx(10.0)), name
    agent = make_agent("zeta-eb", make_config("zeta-eb", untried="start-value", gamma=0.9, beta=3.0), 1, 3, 2)
    assert np.all(agent.Q == pytest.approx(40.0))


# -- zeta timing ----------------------------------------------------------------------------------


def test_zeta_timing_previous_plans_with_the_zeta_of_before_the_last_visit():
    # One deterministic pair (S = 2, A = 1): after 11 = k + 1 visits, zeta leaves its initial 10.
    kw = dict(m=2.0, k=10, alpha=0.3, prior=0.01)
    cur = make_agent("zeta-rmax", make_config("zeta-rmax", **kw), 1, 2, 1)
    prev = make_agent("zeta-rmax", make_config("zeta-rmax", zeta_timing="previous", **kw), 1, 2, 1)
    for t in range(11):
        _step(cur, 0, 0, 0, 1, t)
        _step(prev, 0, 0, 0, 1, t)
    # by hand: CV(1 sample) = log S; CV(11 equal samples) = -log((10 + p) / (10 + S p)); no variance
    z11 = math.log(2) + math.log(10.01 / 10.02)
    assert cur.zeta[0, 0, 0] == pytest.approx(z11) and prev.zeta[0, 0, 0] == pytest.approx(z11)
    assert prev.internal_reward[0] == pytest.approx(z11)  # the measure records the fresh zeta
    assert cur.r_plan[0, 0, 0] == 0.0  # zeta < m: the empirical reward
    assert prev.zeta_plan[0, 0, 0] == 10.0 and prev.r_plan[0, 0, 0] == 1.0  # still R_max ...
    _step(prev, 1, 0, 0, 1, 11)  # ... until the next visit of *that* pair, not the next step
    assert prev.r_plan[0, 0, 0] == 1.0
    _step(prev, 0, 0, 0, 1, 12)
    assert prev.zeta_plan[0, 0, 0] == pytest.approx(z11) and prev.r_plan[0, 0, 0] == 0.0


# -- per-state m of R-Max -------------------------------------------------------------------------


def test_rmax_per_state_m_by_hand():
    cfg = make_config("rmax", m=2.0, m_noisy=3.0, noisy_cells=(0,))
    agent = make_agent("rmax", cfg, 1, 2, 1)
    for t in range(2):
        _step(agent, 0, 0, 0, 1, t)
        _step(agent, 1, 0, 0, 0, t)
    # both pairs have 2 visits: state 1 is known (m = 2), the noisy state 0 is not (m = 3)
    assert agent.r_plan[0, :, 0].tolist() == [1.0, 0.0]
    _step(agent, 0, 0, 0, 1, 2)
    assert agent.r_plan[0, :, 0].tolist() == [0.0, 0.0]
    np.testing.assert_array_equal(cfg.m_of_state(4)[:, 0], [3.0, 2.0, 2.0, 2.0])


# -- BEB: prior count and posterior draws ---------------------------------------------------------


def test_beb_prior_count_enters_the_bonus():
    agent = make_agent("beb", make_config("beb", beta=7.0, prior_count=2.0), 1, 2, 1)
    _step(agent, 0, 0, 0, 1)
    assert agent.r_plan[0, 0, 0] == pytest.approx(7.0 / 4.0)  # beta / (1 + n0 + n), Re23's beta / (3 + n)


def test_beb_posterior_draw_by_hand_and_its_stream():
    cfg = make_config("beb", model="posterior-draw")  # no prior: Dirichlet(counts)
    agent = make_agent("beb", cfg, 1, 3, 1)
    with pytest.raises(ValueError, match="model"):
        _step(agent, 0, 0, 0, 2)  # no generators given
    agent = make_agent("beb", cfg, 1, 3, 1)
    agent.set_rngs([np.random.default_rng(0)])
    _step(agent, 0, 0, 0, 2)
    np.testing.assert_array_equal(agent.p_plan[0, 0, 0], [0.0, 0.0, 1.0])  # one outcome seen: exact
    _step(agent, 0, 0, 0, 1)
    row = agent.p_plan[0, 0, 0]
    assert row[0] == 0.0 and row.sum() == pytest.approx(1.0) and 0 < row[1] < 1
    np.testing.assert_array_equal(agent.p_hat[0, 0, 0], [0.0, 0.5, 0.5])  # the measured model stays empirical


def test_beb_informative_prior_is_the_true_p_and_runs_stay_independent(grid_world):
    cfg = make_config("beb", prior_count=2.0, prior_shape="informative", model="posterior-draw")
    agent = make_agent("beb", cfg, 1, 25, 5)
    agent.set_true_model(grid_world.P[None])
    np.testing.assert_allclose(agent._prior_f.reshape(25, 5, 25), 2.0 * grid_world.P)
    batch = run_experiment([("beb", cfg)], RunSpec(n_runs=3, n_steps=120, world=grid_world, progress=False))
    alone = run_experiment([("beb", cfg)], RunSpec(runs=[2], n_steps=120, world=grid_world, progress=False))
    again = run_experiment([("beb", cfg)], RunSpec(n_runs=3, n_steps=120, world=grid_world, progress=False))
    np.testing.assert_array_equal(batch.reward_ext[:, 2], alone.reward_ext[:, 0])
    np.testing.assert_array_equal(batch.reward_ext, again.reward_ext)


# -- validation -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "agent,field,value",
    [
        ("zeta-rmax", "zeta_timing", "later"),
        ("zeta-eb", "untried", "zero"),
        ("rmax", "m_noisy", -1.0),
        ("rmax", "noisy_cells", (1.5,)),
        ("beb", "prior_shape", "true"),
        ("beb", "model", "sample"),
    ],
)
def test_bad_convention_values_name_the_field(agent, field, value):
    with pytest.raises(ValueError, match=field):
        make_config(agent, **{field: value})


# -- the profile ----------------------------------------------------------------------------------


def test_re23_profile_sets_every_convention_and_set_still_wins():
    cfg = ExperimentConfig("stationary", conventions="re23")
    configs = dict(cfg.agent_configs())
    for agent, fields in CONVENTIONS["re23"].items():
        for f, v in fields.items():
            assert getattr(configs[agent], f) == v, (agent, f)
    assert configs["bbn"] == make_config("bbn")  # BBN is no baseline of Re23: untouched
    assert cfg.hash() != ExperimentConfig("stationary").hash()
    assert cfg.to_dict()["conventions"] == "re23"
    explicit = ExperimentConfig("stationary", conventions="re23", overrides=(("beb", "prior_count", 0.0),))
    assert dict(explicit.agent_configs())["beb"].prior_count == 0.0
    assert dict(explicit.agent_configs())["beb"].model == "posterior-draw"
    assert (
        ExperimentConfig("stationary").agent_configs()
        == ExperimentConfig("stationary", conventions="default").agent_configs()
    )
    with pytest.raises(ValueError, match="conventions"):
        ExperimentConfig("stationary", conventions="lopes")
    assert convention_overrides("default", "beb") == {}


def test_set_parses_optional_numbers_and_cell_lists():
    assert parse_override("rmax.m_noisy=12", ("rmax",)) == ("rmax", "m_noisy", 12.0)
    assert parse_override("rmax.m_noisy=none", ("rmax",)) == ("rmax", "m_noisy", None)
    assert parse_override("rmax.noisy_cells=1,3", ("rmax",)) == ("rmax", "noisy_cells", (1, 3))


def test_cli_conventions_flag_is_recorded_in_the_sidecar(tmp_path, capsys):
    args = ["run", "stationary", "--quick", "--agents", "beb", "rmax", "--out", str(tmp_path), "--quiet"]
    assert main(args + ["--conventions", "re23"]) == 0
    meta = json.loads((tmp_path / "stationary.json").read_text())
    assert meta["config"]["conventions"] == "re23"
    assert meta["config"]["agent_configs"]["beb"]["model"] == "posterior-draw"
    assert meta["config"]["agent_configs"]["rmax"]["m_noisy"] == 12.0
    assert main(args + ["--conventions", "re23", "--set", "rmax.m_noisy=none"]) == 0
    assert json.loads((tmp_path / "stationary.json").read_text())["config"]["agent_configs"]["rmax"]["m_noisy"] is None
    capsys.readouterr()
    assert main(args + ["--conventions", "nope"]) == 2
    assert "conventions" in capsys.readouterr().err
