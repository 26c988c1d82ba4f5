"""Planners: value iteration, policy iteration and exact policy evaluation."""

import numpy as np
import pytest

from bbn.world.mdp import expected_reward, policy_evaluation, policy_iteration, value_iteration

from ..conftest import random_mdp, random_transitions


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("gamma", [0.5, 0.9, 0.95])
def test_value_iteration_matches_a_direct_linear_solve(seed, gamma):
    P, r = random_mdp(np.random.default_rng(seed), S=7, A=3)
    Q, V = value_iteration(r, P, gamma, tol=1e-12)
    pi = Q.argmax(axis=1)
    # V of the greedy policy by a direct solve of (I - gamma P_pi) V = r_pi
    P_pi, r_pi = P[np.arange(7), pi], r[np.arange(7), pi]
    V_direct = np.linalg.solve(np.eye(7) - gamma * P_pi, r_pi)
    np.testing.assert_allclose(V, V_direct, atol=1e-9)
    np.testing.assert_allclose(policy_evaluation(r, P, pi, gamma), V_direct, atol=1e-12)
    pi2, V2 = policy_iteration(r, P, gamma)
    np.testing.assert_allclose(V2, V_direct, atol=1e-9)


def test_bellman_operator_is_a_gamma_contraction():
    rng = np.random.default_rng(0)
    P, r = random_mdp(rng, S=5, A=2)
    gamma = 0.9

    def T(Q):
        return r + gamma * P @ Q.max(axis=1)

    for _ in range(20):
        Q1, Q2 = rng.normal(size=(5, 2)), rng.normal(size=(5, 2))
        assert np.abs(T(Q1) - T(Q2)).max() <= gamma * np.abs(Q1 - Q2).max() + 1e-12


def test_batched_planning_equals_one_by_one():
    rng = np.random.default_rng(1)
    Ps, rs = zip(*(random_mdp(rng) for _ in range(4)))
    P, r = np.stack(Ps), np.stack(rs)
    Qb, _ = value_iteration(r, P, 0.9, tol=1e-8)
    pib, Vb = policy_iteration(r, P, 0.9)
    for j in range(4):
        Qj, _ = value_iteration(r[j], P[j], 0.9, tol=1e-8)
        assert np.array_equal(Qb[j], Qj)
        pij, Vj = policy_iteration(r[j], P[j], 0.9)
        np.testing.assert_allclose(Vb[j], Vj, atol=1e-12)


def test_expected_reward_on_arrival():
    P = np.array([[[0.25, 0.75]], [[1.0, 0.0]]])
    np.testing.assert_allclose(expected_reward(P, np.array([-1.0, 1.0])), [[0.5], [-1.0]])


def test_gamma_is_validated():
    P, r = random_mdp(np.random.default_rng(0))
    with pytest.raises(ValueError, match="`gamma`"):
        value_iteration(r, P, 1.0)


def test_policy_iteration_evaluates_only_unstable_elements_with_the_same_bits():
    """A (2, 3) batch, warm-started from a policy some elements already hold: each element's
    policy and value are bit-identical to the element solved alone (they stop at different times)."""
    rng = np.random.default_rng(7)
    P = random_transitions(rng, 6, 3, (2, 3))
    r = rng.normal(size=(2, 3, 6, 3))
    pi0 = np.zeros((2, 3, 6), dtype=np.intp)
    pi0[0, 0], _ = policy_iteration(r[0, 0], P[0, 0], 0.9)  # this element is stable from the start
    pib, Vb = policy_iteration(r, P, 0.9, policy0=pi0)
    assert pib.shape == (2, 3, 6) and Vb.shape == (2, 3, 6)
    for i in np.ndindex(2, 3):
        pij, Vj = policy_iteration(r[i], P[i], 0.9, policy0=pi0[i])
        assert np.array_equal(pib[i], pij) and np.array_equal(Vb[i], Vj)


@pytest.mark.parametrize("seed", range(3))
def test_the_world_planners_are_the_numpy_reference_planners(seed):
    """`bbn.world.mdp`'s value and policy iteration run the compiled planners; they make the numpy
    reference planners' decisions (``tests/agents/reference_planners.py``), their values within
    1e-11 relative."""
    from ..agents import reference_planners

    rng = np.random.default_rng(seed)
    Ps, rs = zip(*(random_mdp(rng, S=25, A=5) for _ in range(6)))
    P, r = np.stack(Ps), np.stack(rs)
    R, S, A, _ = P.shape
    pi, V = policy_iteration(r, P, 0.95)
    pi_ref, Q_ref = reference_planners.PolicyIteration(R, S, A).plan(
        P.reshape(-1, S), r, np.zeros((R, S), dtype=np.intp), 0.95
    )
    assert np.array_equal(pi, pi_ref)
    np.testing.assert_allclose(V, np.take_along_axis(Q_ref, pi_ref[..., None], axis=-1)[..., 0], rtol=1e-11)
    np.testing.assert_allclose(policy_evaluation(r, P, pi, 0.95), V, rtol=1e-11)
    Q, _ = value_iteration(r, P, 0.95, tol=1e-10)
    Q_vi, _ = reference_planners.value_iteration(P.reshape(R, S * A, S), r, np.zeros((R, S, A)), 0.95, 1e-10)
    np.testing.assert_allclose(Q, Q_vi, rtol=1e-11)
