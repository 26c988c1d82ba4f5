"""The one metric registry: every metric that claims, sweeps and figures use is registered
once, with its label, unit, formats, direction and function."""

import numpy as np
import pytest

from bbn.analysis import claims, metrics, sweep_files
from bbn.analysis.metrics import METRIC_REGISTRY
from bbn.analysis.robustness import VERDICT_METRICS


def test_every_metric_used_anywhere_is_registered_once():
    used = set(claims.CLAIM_METRICS) | set(sweep_files.SWEEP_METRICS) | set(VERDICT_METRICS)
    assert used <= set(METRIC_REGISTRY)
    assert all(
        claims.CLAIM_METRICS[n] is METRIC_REGISTRY[n] for n in claims.CLAIM_METRICS
    )  # the same objects, not copies


@pytest.mark.parametrize("name", sorted(METRIC_REGISTRY))
def test_each_metric_is_complete(name):
    m = METRIC_REGISTRY[name]
    assert m.name == name and m.label and m.definition and m.better in ("higher", "lower")
    assert format(1.5, m.fmt) and format(1.5, m.cell_fmt)
    assert (m.fn is None) == (m.spread_of is not None)
    assert m.spread_of is None or m.spread_of in METRIC_REGISTRY


def test_functions_on_hand_made_curves():
    reward = np.array([[1.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    l1 = np.array([[3.0, 2.0, 1.0], [1.0, 1.0, 1.0]])
    none = np.array([], dtype=int)
    assert METRIC_REGISTRY["cum_reward_final"].fn(reward, l1, none).tolist() == [2.0, 1.0]
    assert METRIC_REGISTRY["l1_final"].fn(reward, l1, none).tolist() == [1.0, 1.0]
    assert METRIC_REGISTRY["l1_auc"].fn(reward, l1, none).tolist() == [2.0, 1.0]
    assert np.isnan(METRIC_REGISTRY["policy_value_error_final"].fn(reward, l1, none, np.zeros((2, 0)))).all()
    with pytest.raises(ValueError, match="`metric`"):
        METRIC_REGISTRY["reward_after_change"].fn(reward, l1, none)
    with pytest.raises(ValueError, match="`metric`"):
        metrics.metric("final_cumulative_reward")
