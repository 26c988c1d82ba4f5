"""The size of each change: recorded by the run loop, tabulated by `bbn.analysis.changes`, and the
criterion that chose the default readings (paper/interpretation.md, N6) on the committed data."""

import numpy as np
import pytest

from bbn import io
from bbn.analysis import changes
from bbn.analysis import claims as cl
from bbn.engine.config import ExperimentConfig
from bbn.engine.experiments import compute
from bbn.report.claims_extras import change_datasets


@pytest.mark.parametrize("frame, low, high", [("absolute", 1.5, 2.0), ("relative", 0.3, 0.9)])
def test_the_run_loop_records_each_change_of_the_true_world(frame, low, high):
    cfg = ExperimentConfig(
        "periodic-change", agents=("zeta-eb",), n_runs=2, n_steps=450, period=200, change_frame=frame
    )
    res, _ = compute(cfg, progress=False)
    assert res.change_l1_all.shape == res.change_l1_changed.shape == (2, 2)
    # two cells x five actions of 125 pairs move: the mean over all pairs is 10/125 of the changed pairs'
    np.testing.assert_allclose(res.change_l1_all, res.change_l1_changed * 10 / 125)
    assert low < res.change_l1_changed.mean() < high
    stationary, _ = compute(ExperimentConfig("stationary", agents=("zeta-eb",), n_runs=2, n_steps=20), progress=False)
    assert stationary.change_l1_all.shape == (2, 0)


def test_the_visited_pairs_error_measures_the_same_runs():
    base = ExperimentConfig("stationary", agents=("bbn", "epsilon-greedy"), n_runs=2, n_steps=120)
    a, _ = compute(base, progress=False)
    b, _ = compute(ExperimentConfig(**{**base.__dict__, "l1_pairs": "visited"}), progress=False)
    assert np.array_equal(a.reward_ext, b.reward_ext)  # a measure: the trajectories are the same
    assert not np.array_equal(a.transition_error_l1, b.transition_error_l1)
    assert (b.transition_error_l1[:, :, -1] < a.transition_error_l1[:, :, -1]).all()  # unvisited pairs weigh most


def test_change_size_table_by_hand():
    arrays = {
        "agents": np.array(["bbn", "zeta-eb"]),
        "runs": np.arange(2),
        "change_steps": np.array([2]),
        "change_l1_all": np.array([[0.2], [0.4]]),
        "change_l1_changed": np.array([[1.0], [2.0]]),
        "reward_ext": np.zeros((2, 2, 4)),
        "transition_error_l1": np.array([[[1, 1, 2, 2], [1, 1, 3, 3]], [[1, 1, 1, 1], [1, 1, 1, 1]]], dtype=float),
    }
    half = {**arrays, "change_l1_all": arrays["change_l1_all"] / 2, "change_l1_changed": arrays["change_l1_changed"]}
    still = {**arrays, "change_steps": np.array([], dtype=int)}
    df = changes.change_size_table([("a", "single-change", arrays), ("b", "x", half), ("s", "y", still)], ["bbn"])
    assert df.loc[0, "l1_all"] == pytest.approx(0.3) and df.loc[0, "jump bbn"] == pytest.approx(1.5)
    assert df.loc[1, "ratio_all"] == pytest.approx(0.5) and df.loc[1, "ratio_changed"] == pytest.approx(1.0)
    assert df.loc[2, "changes"] == 0 and df.loc[2, "l1_all"] == 0


def test_the_defaults_meet_the_stated_criterion_of_change_size():
    """N6: each default reading moves the true model within a factor 2 of setting ii's derangement."""
    data = io.paths().data
    if not (data / "sensitivity" / "periodic-relative" / "periodic-change.npz").is_file():
        pytest.skip("the committed data lack the sensitivity study")
    df = changes.change_size_table(change_datasets(data), ["bbn"]).set_index("schedule")
    for label in (
        "setting ii: swap of whole distributions between states (co-primary)",
        "setting iii: swap of two cells' whole distributions (default)",
    ):
        assert 0.5 <= df.loc[label, "ratio_all"] <= 2 and 0.5 <= df.loc[label, "ratio_changed"] <= 2, label
    relative = df.loc["setting iii: swap of two cells, relative moves (first version)"]
    assert relative["ratio_all"] < 0.5  # the first version's reading fails it


def test_rule_constants_come_from_the_published_runs():
    rng = np.random.default_rng(0)
    agents = ("bbn", "zeta-rmax", "zeta-eb", "epsilon-greedy")
    l1 = np.stack([np.full((5, 100), 0.2 + 0.1 * k) for k in range(4)])
    l1[:, :, 50:] += 0.3 * np.exp(-np.arange(50) / 10.0)
    arrays = {
        "agents": np.array(agents),
        "runs": np.arange(5),
        "change_steps": np.array([50]),
        "reward_ext": rng.normal(size=(4, 5, 100)),
        "transition_error_l1": l1,
    }
    k = cl.rule_constants({"single-change": arrays})
    assert k.recovery_threshold == pytest.approx(1.05 * 0.2)  # the best agent's pre-change level
    rec = cl.metric_values(arrays, "recovery_time_common", k)
    assert rec["bbn"][0] < 50 and (rec["epsilon-greedy"] == 50).all()  # never below the common level: censored
    means = [arrays["reward_ext"][i].sum(axis=1).mean() for i in range(1, 4)]
    assert k.margin("single-change", "cum_reward_final") == pytest.approx(0.1 * np.ptp(means))
    with pytest.raises(ValueError, match="constants"):
        cl.metric_values(arrays, "recovery_time_common")
    summary = cl.summarise(arrays, k)
    assert np.array_equal(summary["metric__recovery_time_common"][0], rec["bbn"])
    other = cl.RuleConstants(0.5, k.margins)
    with pytest.raises(ValueError, match="recompute"):
        cl.metric_values(summary, "recovery_time_common", other)
