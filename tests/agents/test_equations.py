"""Each equation of the paper on a case small enough to compute by hand."""

import math

import numpy as np
import pytest

from bbn.agents import make_agent, make_config
from bbn.agents.equations import (
    argmax_random,
    beb_reward,
    decay,
    entropy_from_counts,
    loo_log_losses,
    rmax_reward,
    ucb_index,
    zeta_eb_reward,
    zeta_from_counts,
    zeta_rmax_reward,
)


def test_ucb_index_eq5_by_hand():
    # Q = 0.5, n(s) = 4, n(s,a) = 2, C = 1: 0.5 + sqrt(ln 4 / 2)
    got = ucb_index(np.array([0.5, 0.0]), np.array(4), np.array([2, 1]), C=1.0)
    assert got[0] == pytest.approx(0.5 + math.sqrt(math.log(4) / 2))
    assert got[1] == pytest.approx(0.0 + math.sqrt(math.log(4) / 1))


def test_ucb_untried_arm_is_infinite_and_first_visit_bonus_is_zero():
    got = ucb_index(np.array([[0.3, 7.0, -2.0]]), np.array([1]), np.array([[1, 0, 0]]), C=5.0)
    assert got[0, 0] == pytest.approx(0.3)  # log(1) = 0
    assert np.isinf(got[0, 1:]).all()


def test_entropy_eq7_by_hand():
    # p = (1/2, 1/4, 1/4): H = 1/2 ln 2 + 1/2 ln 4
    assert entropy_from_counts(np.array([2, 1, 1])) == pytest.approx(0.5 * math.log(2) + 0.5 * math.log(4))
    assert entropy_from_counts(np.array([5, 0, 0])) == 0.0
    assert entropy_from_counts(np.zeros(3)) == 0.0
    batch = entropy_from_counts(np.array([[1, 1], [3, 0]]))
    np.testing.assert_allclose(batch, [math.log(2), 0.0])


def test_internal_reward_is_the_entropy_change():
    """Three visits of one pair reaching s' = 0, 0, 1: r_i = 0, 0, H(2/3, 1/3)."""
    agent = make_agent("bbn", None, n_runs=1, n_states=3, n_actions=2)
    s, a = np.array([0]), np.array([1])
    got = []
    for s_next in (0, 0, 1):
        agent.update(s, a, np.array([0.0]), np.array([s_next]), t=0)
        got.append(float(agent.internal_reward[0]))
    h = -(2 / 3 * math.log(2 / 3) + 1 / 3 * math.log(1 / 3))
    np.testing.assert_allclose(got, [0.0, 0.0, h])
    # cr_i is the mean internal reward: (0 + 0 + h) / 3; cr_e the mean external reward (0)
    assert agent.base[0, 0, 1] == pytest.approx(h / 3)


def test_bbn_q_is_mean_internal_plus_mean_external_plus_bellman_term():
    cfg = make_config("bbn", gamma=0.5)
    agent = make_agent("bbn", cfg, n_runs=1, n_states=2, n_actions=1)
    # one visit (0 -> 1) with reward 1: base(0) = 0 + 1, V = max Q_{t-1} = 0 for both states
    agent.update(np.array([0]), np.array([0]), np.array([1.0]), np.array([1]), t=0)
    assert agent.Q[0, 0, 0] == pytest.approx(1.0)
    # one visit (1 -> 1) with reward 2: Q(1) = 2 + 0.5 * V_{t}(1), V_t(1) = Q_{t-1}(1) = 0 (q_untried)
    agent.update(np.array([1]), np.array([0]), np.array([2.0]), np.array([1]), t=1)
    assert agent.Q[0, 1, 0] == pytest.approx(2.0)
    # the synchronous backup also refreshed Q(0) = 1 + 0.5 * Q_{t-1}(1) = 1 + 0.5 * 0
    assert agent.Q[0, 0, 0] == pytest.approx(1.0)
    agent.update(np.array([1]), np.array([0]), np.array([2.0]), np.array([1]), t=2)
    assert agent.Q[0, 1, 0] == pytest.approx(2.0 + 0.5 * 2.0)
    assert agent.Q[0, 0, 0] == pytest.approx(1.0 + 0.5 * 2.0)


@pytest.mark.parametrize("internal, external", [("mean", "mean"), ("sum", "mean"), ("mean", "sum"), ("sum", "sum")])
def test_cumulative_rewards_as_means_or_sums(internal, external):
    """Two visits of pair (0, 0): 0 -> 1 with reward 1, then 0 -> 2 with reward 0.
    Internal rewards 0 then ln 2 (the entropy of (1/2, 1/2)); external rewards 1 then 0.
    cr_i = ln 2 / 2 (mean) or ln 2 (sum); cr_e = 1 / 2 (mean) or 1 (sum)."""
    cfg = make_config("bbn", gamma=0.5, internal=internal, external=external)
    agent = make_agent("bbn", cfg, n_runs=1, n_states=3, n_actions=1)
    agent.update(np.array([0]), np.array([0]), np.array([1.0]), np.array([1]), t=0)
    agent.update(np.array([0]), np.array([0]), np.array([0.0]), np.array([2]), t=1)
    cr_i = math.log(2) / (2 if internal == "mean" else 1)
    cr_e = 1.0 / (2 if external == "mean" else 1)
    assert agent.base[0, 0, 0] == pytest.approx(cr_i + cr_e)
    # Q(0) = base + gamma * (1/2 V(1) + 1/2 V(2)); states 1 and 2 untried: V = q_untried = 0
    assert agent.Q[0, 0, 0] == pytest.approx(cr_i + cr_e)


def test_cumulative_reward_switches_are_validated():
    with pytest.raises(ValueError, match="`external`"):
        make_config("bbn", external="median")
    with pytest.raises(ValueError, match="`internal`"):
        make_config("bbn-ns", internal="total")


def test_eq6_decay_and_index_as_written():
    delta, C = 0.5, 2.0
    cfg = make_config("bbn-ns", delta=delta, C=C, gamma=0.5)
    agent = make_agent("bbn-ns", cfg, n_runs=1, n_states=2, n_actions=2)
    agent.update(np.array([0]), np.array([0]), np.array([1.0]), np.array([1]), t=2)
    q_snap = agent.Q[0, 0, 0]  # Q of eq. 5 right after the visit
    assert agent.r_last[0, 0, 0] == pytest.approx(1.0)  # r_i (0 on a first visit) + r_e
    assert decay(np.array(3.0), 0.5, np.array(2)) == pytest.approx(0.75)
    # at t = 5, action 1 untried (inf), action 0: Q_ns = r_last + delta^3 Q_snap, n_ns = 1 * delta^3
    w = delta**3
    expected = 1.0 + w * q_snap + C * math.sqrt(math.log(1) / w)
    q_ns = agent.r_last[0, 0] + agent.q_snap[0, 0] * w
    assert q_ns[0] == pytest.approx(1.0 + w * q_snap)
    assert ucb_index(q_ns, np.array(1), np.array([1 * w, 0]), C)[0] == pytest.approx(expected)
    # the agent picks the untried action whatever the draw
    assert agent.act(np.array([0]), np.array([[0.9, 0.1]]), t=5)[0] == 1


def test_loo_log_loss_and_zeta_by_hand():
    prior, S = 0.01, 2
    counts = np.array([3.0, 1.0])
    # CV(D): a sample of state 0 is predicted by counts (2, 1) + prior; of state 1 by (3, 0) + prior
    l0 = -math.log((2 + prior) / (3 + S * prior))
    l1 = -math.log((0 + prior) / (3 + S * prior))
    loss, cv, var = loo_log_losses(counts, prior)
    assert loss[0] == pytest.approx(l0) and loss[1] == pytest.approx(l1)
    assert cv == pytest.approx((3 * l0 + l1) / 4)
    assert var == pytest.approx((3 * (l0 - cv) ** 2 + (l1 - cv) ** 2) / 4)
    # zeta with k = 1, last sample = state 0 (D without it: counts (2, 1))
    cv_old = loo_log_losses(np.array([2.0, 1.0]), prior)[1]
    z = zeta_from_counts(counts, np.array([1.0, 0.0]), k=1, alpha=0.3, prior=prior)
    assert z == pytest.approx(max(cv_old - cv + 0.3 * math.sqrt(var), 1e-3))
    # at most k samples: the initial value; a negative progress: the floor
    assert zeta_from_counts(np.array([1.0, 0.0]), np.array([1.0, 0.0]), k=1, alpha=0.0) == 10.0
    assert zeta_from_counts(np.array([5.0, 0.0]), np.array([0.0, 0.0]) + [1.0, 0.0], k=1, alpha=0.0) >= 1e-3


def test_planning_rewards_by_hand():
    np.testing.assert_allclose(rmax_reward(np.array([0.2, 0.2]), np.array([7, 8]), m=8), [1.0, 0.2])
    np.testing.assert_allclose(zeta_rmax_reward(np.array([0.2, 0.2]), np.array([0.89, 0.9]), m=0.9), [0.2, 1.0])
    np.testing.assert_allclose(zeta_eb_reward(np.array([0.5]), np.array([4.0]), beta=3.0), [0.5 + 3 / 1.5])
    np.testing.assert_allclose(beb_reward(np.array([0.0]), np.array([3]), beta=7.0, prior_count=1.0), [7 / 5])


def test_argmax_random_breaks_ties_uniformly():
    rng = np.random.default_rng(0)
    values = np.tile([1.0, 3.0, 3.0, 3.0, 0.0], (30_000, 1))
    picks = argmax_random(values, rng.random(values.shape))
    freq = np.bincount(picks, minlength=5) / len(picks)
    assert freq[0] == 0 and freq[4] == 0
    np.testing.assert_allclose(freq[1:4], 1 / 3, atol=0.01)
    # infinite indices tie too
    inf = np.array([[np.inf, 1.0, np.inf]] * 20_000)
    freq = np.bincount(argmax_random(inf, rng.random(inf.shape)), minlength=3) / 20_000
    np.testing.assert_allclose(freq, [0.5, 0.0, 0.5], atol=0.015)
