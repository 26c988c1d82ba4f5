"""Cross-validation against the independent replication's code (Re23) on its world Stationary_-1_1.

Re23's worlds must load with the meaning they have in Re23's code, and our baselines under the re23
convention profile must agree with Re23's own runs by the rule `bbn.analysis.crossval.VERDICT_RULE` (stated
before any number was computed), while BEB under the default conventions must differ: the rule can
fail.  The 20 x 3000 runs of notebook 09 are reused from ``data/crossval/`` when their config and
engine hashes match (a few seconds); otherwise they are computed in a temporary folder (about a
minute on two cores, value iteration costing the most).
"""

from dataclasses import replace

import numpy as np
import pytest

from bbn import io
from bbn.analysis import crossval
from bbn.analysis.claims import summarise
from bbn.engine.experiments import experiment_cached, load, run
from bbn.world.gridworld import follows_path, intended_cell, reachable_cells
from bbn.world.mdp import load_world, policy_iteration

FIGURE_PATH = (0, 5, 10, 15, 16, 17, 18, 19, 14)  # the optimal path of Lopes et al.'s figure


@pytest.mark.parametrize("i", range(1, 11))
def test_re23_worlds_load_with_their_meaning(i):
    m = load_world(crossval.re23_dir() / f"Stationary_-1_{i}.npz")
    assert (m.n_states, m.n_actions, m.start, m.horizon) == (25, 5, 0, 30)
    expected_R = np.zeros(25)
    expected_R[[6, 7, 8, 12]], expected_R[14] = -1.0, 1.0
    np.testing.assert_array_equal(m.R, expected_R)  # a state reward, paid on arrival
    for s in range(25):
        for a in range(5):
            assert set(np.flatnonzero(m.P[s, a])) <= set(reachable_cells(s, (5, 5)))
            assert m.P[s, a].argmax() == intended_cell(s, a, (5, 5))  # same action order as ours
    _, V = policy_iteration(m.r_sa, m.P, 0.95)
    Q = m.r_sa + 0.95 * m.P @ V  # arrival rewards: r(s, a) = sum_s' P R
    assert follows_path(Q, FIGURE_PATH, (5, 5))  # Re23 resampled its worlds until this held


def test_re23_parameters_are_read_from_its_results_file():
    params = {(a, f): v for a, f, v in crossval.re23_parameters()}
    assert params[("zeta-rmax", "m")] == 2.0 and params[("zeta-rmax", "alpha")] == 0.3
    assert params[("zeta-eb", "beta")] == 3.0 and params[("zeta-eb", "alpha")] == 0.1
    assert params[("rmax", "m")] == 8.0 and params[("beb", "beta")] == 7.0
    assert params[("epsilon-greedy", "epsilon")] == 0.3 and params[("zeta-eb", "k")] == 10
    assert crossval.tolerance(crossval.re23_cum_reward()) == pytest.approx(0.1 * (1449.5 - 244.15))


def _cum_reward(variant, tmp_path_factory, agents=crossval.BASELINES):
    cfg = crossval.crossval_config(variant)
    committed = io.paths().data / "crossval" / variant
    if experiment_cached(cfg, committed, summarise):
        out = committed
    else:  # runs of one agent are bit-identical to its runs among the five (agent order independence)
        cfg = replace(cfg, agents=agents, overrides=tuple(o for o in cfg.overrides if o[0] in agents))
        out = tmp_path_factory.mktemp(variant)
        run(cfg, out, progress=False, summarise=summarise)
    return crossval.cum_rewards(load(cfg.name, out)[0], agents)


@pytest.fixture(scope="module")
def re23_profile(tmp_path_factory):
    ours = _cum_reward("re23", tmp_path_factory)
    return crossval.compare_with_re23(ours, crossval.re23_cum_reward())


# Every baseline agrees under the replication's conventions (paper/crossval.md).  R-Max's verdict was
# "differs" (two of Re23's 20 runs stuck far below the rest) before the decisions became tolerant to
# rounding (bbn.world.ties), which changed our R-Max runs; measured, not tuned.
@pytest.mark.slow  # over ~10 s: not in the quick selection
@pytest.mark.parametrize("agent", ["zeta-rmax", "zeta-eb", "rmax", "beb", "epsilon-greedy"])
def test_re23_profile_agrees_with_re23s_code(re23_profile, agent):
    row = re23_profile.loc[agent]
    assert row.verdict == "agrees", f"{agent}: {row['diff']:+.1f} [{row.ci_low:+.1f}, {row.ci_high:+.1f}]"


@pytest.mark.slow  # over ~10 s: not in the quick selection
def test_beb_under_default_conventions_differs(tmp_path_factory):
    ours = _cum_reward("default", tmp_path_factory, agents=("beb",))
    re23 = crossval.re23_cum_reward()
    row = crossval.compare_with_re23({**re23, **ours}, re23).loc["beb"]
    assert row.verdict == "differs" and row.ci_high < -row.margin  # far below Re23's BEB
