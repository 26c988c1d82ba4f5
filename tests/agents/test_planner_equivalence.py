"""The compiled planners (`bbn.agents.planners`) against the numpy reference and plain policy iteration.

Every planning agent, under both convention profiles and several seeds, has the same trajectory
with the compiled planners as with the numpy reference planners (``reference_planners.py``):
rewards, transition errors and counts bit-identical, Q-derived values within a relative 1e-9.
At every step of a few hundred, each agent's policy is the one `bbn.world.mdp.policy_iteration`
finds on the agent's planning model from the same warm start, and its Q within 1e-9 of that
policy's exact Q; the same holds on random MDPs built with exact ties (duplicated actions,
self-loops).  Per-run discounts: an (R,) `gamma` gives run i the numbers of run i planned alone
with the scalar gamma_i.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

import bbn.agents.planning as planning
from bbn.agents import CONVENTIONS, convention_overrides, make_config
from bbn.agents.planners import PolicyIteration, value_iteration
from bbn.agents.planning import PlanningAgent
from bbn.engine.runner import RunSpec, run_experiment
from bbn.world.mdp import policy_evaluation, policy_iteration
from bbn.world.schedules import SingleChange

from ..conftest import random_transitions
from . import reference_planners

PLANNING = ("zeta-rmax", "zeta-eb", "rmax", "beb", "epsilon-greedy")


def _config(name: str, convention: str):
    # the re23 conventions (start values, zeta timing, posterior draws) with the exact planner
    return make_config(name, **{**convention_overrides(convention, name), "planner": "policy-iteration"})


def _models(name: str, n_steps: int, n_runs: int = 3) -> list[tuple[np.ndarray, np.ndarray]]:
    """(P_plan (R, S, A, S), r_plan (R, S, A)) after each step of a default run of agent `name`."""
    out = []

    def record(self):
        out.append((self.p_plan.copy(), self.r_plan.copy()))
        PlanningAgent._plan_pi(self)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(PlanningAgent, "_plan", record)
        run_experiment([(name, None)], RunSpec(n_runs=n_runs, n_steps=n_steps, seed=3, progress=False, measure=False))
    return out


@pytest.mark.parametrize("convention", ["default", "re23"])
@pytest.mark.parametrize("name", PLANNING)
def test_planner_is_policy_iteration(name, convention):
    seen = {"steps": 0, "switches": 0}

    def checked(self):
        pi0 = self.policy.copy()
        PlanningAgent._plan_pi(self)
        pi_ref, V_ref = policy_iteration(self.r_plan, self.p_plan, self.config.gamma, policy0=pi0)
        Q_ref = self.r_plan + self.config.gamma * np.einsum("rsat,rt->rsa", self.p_plan, V_ref)
        assert np.array_equal(self.policy, pi_ref)
        assert np.abs(self.Q - Q_ref).max() <= 1e-9
        seen["steps"] += 1
        seen["switches"] += int((self.policy != pi0).any())

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(PlanningAgent, "_plan", checked)
        run_experiment(
            [(name, _config(name, convention))], RunSpec(n_runs=4, n_steps=300, seed=1, progress=False, measure=False)
        )
    assert seen["steps"] == 300 and seen["switches"] > 0  # the policies did change along the way


def test_unchanged_systems_are_reused_and_changed_rows_are_rank_one_updates():
    rng = np.random.default_rng(0)
    R, S, A = 3, 6, 2
    P = random_transitions(rng, S, A, (R,))
    r = rng.random((R, S, A))
    planner = PolicyIteration(R, S, A)
    pi, Q = planner.plan(P.reshape(-1, S), r, np.zeros((R, S), dtype=np.intp), 0.9)
    solves, updates = planner.solves, planner.updates
    pi2, Q2 = planner.plan(P.reshape(-1, S), r, pi, 0.9)  # nothing changed: no solve, no update
    assert (planner.solves, planner.updates) == (solves, updates)
    assert np.array_equal(pi2, pi) and Q2.tobytes() == Q.tobytes()
    r[1, 0, pi[1, 0]] += 0.5  # one reward on run 1's policy: its inverse serves as it is
    pi3, Q3 = planner.plan(P.reshape(-1, S), r, pi, 0.9)
    assert planner.solves == solves
    assert Q3[[0, 2]].tobytes() == Q[[0, 2]].tobytes() and not np.array_equal(Q3[1], Q[1])
    row = rng.dirichlet(np.ones(S))
    P[2, 3, pi3[2, 3]] = row  # one row of run 2's policy: a rank-one update, no new solve
    before = planner.updates
    pi4, Q4 = planner.plan(P.reshape(-1, S), r, pi3, 0.9)
    assert planner.solves == solves and planner.updates > before
    fresh = PolicyIteration(R, S, A)  # a fresh inverse makes the same decisions, to the last bits
    pi_f, Q_f = fresh.plan(P.reshape(-1, S), r, pi3, 0.9)
    assert np.array_equal(pi4, pi_f)
    np.testing.assert_allclose(Q4, Q_f, rtol=1e-13, atol=0)


def test_rank_one_updates_stay_within_rounding_of_a_fresh_solve():
    """Hundreds of one-row changes and policy switches on 25-state systems: the updated inverse is
    renewed after `SM_REFRESH` updates, and every value stays within a relative 1e-11 of a fresh solve
    (the tie rule's tolerance is 1e-9)."""
    rng = np.random.default_rng(3)
    R, S, A, gamma = 4, 25, 4, 0.95
    P = random_transitions(rng, S, A, (R,))
    r = rng.random((R, S, A))
    planner, pi = PolicyIteration(R, S, A), np.zeros((R, S), dtype=np.intp)
    for step in range(400):
        for i in range(R):  # each run: one pair's row and reward change, as after a step
            s, a = rng.integers(S), rng.integers(A)
            P[i, s, a] = rng.dirichlet(np.full(S, 0.3))
            r[i, s, a] = rng.random()
        pi, Q = planner.plan(P.reshape(-1, S), r, pi, gamma)
        pi_ref, V_ref = policy_iteration(r, P, gamma, policy0=pi)
        assert np.array_equal(pi, pi_ref)
        Q_ref = r + gamma * np.einsum("rsat,rt->rsa", P, V_ref)
        assert np.abs(Q - Q_ref).max() <= 1e-11 * np.abs(Q_ref).max()
    assert planner.updates > 10 * planner.solves  # mostly updates, some fresh inverses


def test_gamma_per_run_equals_each_run_alone():
    models = _models("zeta-eb", 120)
    R, S, A = models[0][1].shape
    gammas = np.array([0.9, 0.95, 0.99])
    batch, alone = PolicyIteration(R, S, A), [PolicyIteration(1, S, A) for _ in range(R)]
    pi_b = np.zeros((R, S), dtype=np.intp)
    pi_1 = [np.zeros((1, S), dtype=np.intp) for _ in range(R)]
    Q_vi = np.zeros((R, S, A))
    Q_vi1 = [np.zeros((1, S, A)) for _ in range(R)]
    for P, r in models:
        pi_b, Q_b = batch.plan(P.reshape(-1, S), r, pi_b, gammas)
        Q_vi, _ = value_iteration(P.reshape(R, S * A, S), r, Q_vi, gammas, np.full(R, 1e-3))
        for i in range(R):
            pi_1[i], Q_1 = alone[i].plan(P[i].reshape(-1, S), r[i : i + 1], pi_1[i], float(gammas[i]))
            assert np.array_equal(pi_b[i], pi_1[i][0]) and Q_b[i].tobytes() == Q_1[0].tobytes()
            Q_vi1[i], _ = value_iteration(P[i].reshape(1, S * A, S), r[i : i + 1], Q_vi1[i], float(gammas[i]), 1e-3)
            assert Q_vi[i].tobytes() == Q_vi1[i][0].tobytes()


@pytest.mark.parametrize("planner", ["policy-iteration", "value-iteration"])
def test_agent_plans_with_a_gamma_array_as_with_the_scalar(planner):
    res = run_experiment(
        [("rmax", make_config("rmax", planner=planner))],
        RunSpec(n_runs=3, n_steps=60, seed=2, progress=False, measure=False, keep_agents=True),
    )
    agent = res.meta["final"][0][0]
    twin = copy.deepcopy(agent)
    cfg = copy.copy(twin.config)
    object.__setattr__(cfg, "gamma", np.full(3, agent.config.gamma))  # one discount per run, all equal
    twin.config = cfg
    for a in (agent, twin):
        a.r_plan = a.r_plan + 0.25 * (a.n_sa == a.n_sa.max())  # a change that makes the planner work
        a._plan()
    assert np.array_equal(agent.policy, twin.policy) and agent.Q.tobytes() == twin.Q.tobytes()


def _trajectory(name: str, profile: str, seed: int, reference: bool):
    with pytest.MonkeyPatch.context() as mp:
        if reference:
            mp.setattr(planning, "PolicyIteration", reference_planners.PolicyIteration)
            mp.setattr(planning, "value_iteration", reference_planners.value_iteration)
        res = run_experiment(
            [(name, make_config(name, **convention_overrides(profile, name)))],
            RunSpec(
                n_runs=4,
                n_steps=400,
                seed=seed,
                schedule=SingleChange(step=200),
                eval_every=20,
                progress=False,
                keep_agents=True,
            ),
        )
    return res, res.meta["final"][0][0]


@pytest.mark.parametrize("seed", [0, 7])
@pytest.mark.parametrize("profile", list(CONVENTIONS))
@pytest.mark.parametrize("name", PLANNING)
def test_trajectories_equal_the_numpy_reference(name, profile, seed):
    (got, agent), (ref, ref_agent) = _trajectory(name, profile, seed, False), _trajectory(name, profile, seed, True)
    for key in ("reward_ext", "transition_error_l1"):
        assert np.array_equal(getattr(got, key), getattr(ref, key)), f"{name} ({profile}, seed {seed}): {key}"
    for key in ("policy_value_error", "reward_int"):
        np.testing.assert_allclose(getattr(got, key), getattr(ref, key), rtol=1e-9, atol=1e-12)
    assert np.array_equal(agent.n_sas, ref_agent.n_sas) and np.array_equal(agent.policy, ref_agent.policy)
    np.testing.assert_allclose(agent.Q, ref_agent.Q, rtol=1e-9, atol=1e-12)
    assert agent.vi_sweeps == ref_agent.vi_sweeps  # the same evaluations or sweeps, batch by batch


def _tied_mdps(seed: int, R: int = 6, S: int = 9, A: int = 4):
    """Random MDPs with exact ties: action 1 duplicates action 0, some pairs are self-loops with
    equal rewards, and a few rewards are equal across a state's actions."""
    rng = np.random.default_rng(seed)
    P = random_transitions(rng, S, A, (R,), concentration=0.3)
    r = rng.integers(-1, 2, size=(R, S, A)).astype(float)
    P[:, :, 1], r[:, :, 1] = P[:, :, 0], r[:, :, 0]  # duplicated actions
    loops = rng.random((R, S)) < 0.3
    for i, s in zip(*np.nonzero(loops)):
        P[i, s, 2:] = 0.0
        P[i, s, 2:, s] = 1.0
        r[i, s, 2:] = r[i, s, 2]  # tied self-loops
    return P, r


@pytest.mark.parametrize("tie_tol", [1e-9, 0.0])
@pytest.mark.parametrize("seed", range(6))
def test_policies_equal_policy_iteration_on_random_mdps_with_ties(seed, tie_tol):
    P, r = _tied_mdps(seed)
    R, S, A, _ = P.shape
    rng = np.random.default_rng(100 + seed)
    gamma = 0.9 if seed % 2 else rng.uniform(0.5, 0.99, size=R)
    planner, reference = PolicyIteration(R, S, A), reference_planners.PolicyIteration(R, S, A)
    pi = rng.integers(0, A, size=(R, S))
    for _ in range(3):  # warm starts from the previous optimum, and after a change
        pi0 = pi.copy()
        pi, Q = planner.plan(P.reshape(-1, S), r, pi0, gamma, tie_tol)
        ref_pi, ref_Q = reference.plan(P.reshape(-1, S), r, pi0, gamma, tie_tol)
        assert np.array_equal(pi, ref_pi)
        np.testing.assert_allclose(Q, ref_Q, rtol=1e-9, atol=1e-12)
        for i in range(R):
            g = float(np.broadcast_to(gamma, (R,))[i])
            pi_ref, V_ref = policy_iteration(r[i], P[i], g, policy0=pi0[i], tie_tol=tie_tol)
            assert np.array_equal(pi[i], pi_ref)
            np.testing.assert_allclose(Q[i], r[i] + g * P[i] @ V_ref, rtol=1e-9, atol=1e-12)
        r = r.copy()
        r[:, 0, 3] += 0.5  # a change off or on the policies


@pytest.mark.parametrize("seed", range(4))
def test_value_iteration_equals_the_reference(seed):
    P, r = _tied_mdps(seed)
    R, S, A, _ = P.shape
    Q0 = np.random.default_rng(seed).random((R, S, A)) * 10
    tol = np.array([1e-3, 1e-6, 1e-9, 1e-3, 1e-4, 1e-2])[:R]
    got, n = value_iteration(P.reshape(R, S * A, S), r, Q0, 0.9, tol)
    ref, n_ref = reference_planners.value_iteration(P.reshape(R, S * A, S), r, Q0, 0.9, tol)
    assert n == n_ref and not np.shares_memory(got, Q0)
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12)


def test_singular_system_raises():
    P = np.zeros((1, 2, 1, 2))
    P[0, :, 0, :] = np.eye(2)
    with pytest.raises(np.linalg.LinAlgError):
        PolicyIteration(1, 2, 1).plan(P.reshape(-1, 2), np.zeros((1, 2, 1)), np.zeros((1, 2), dtype=np.intp), 1.0)


def test_evaluate_is_the_exact_value_of_changing_policies():
    """`PolicyIteration.evaluate` on one fixed system and a policy that changes in a few states at a
    time (as the policy value error's learned policies do): each value within a relative 1e-11 of
    a fresh solve, by rank-one updates mostly."""
    rng = np.random.default_rng(5)
    R, S, A, gamma = 3, 25, 4, 0.95
    P = random_transitions(rng, S, A, (R,))
    r = rng.random((R, S, A))
    evaluator, pi = PolicyIteration(R, S, A), rng.integers(0, A, (R, S))
    for _ in range(200):
        for i in range(R):
            pi[i, rng.integers(S, size=rng.integers(0, 4))] = rng.integers(A)
        V = evaluator.evaluate(P.reshape(-1, S), r, pi, gamma)
        want = policy_evaluation(r, P, pi, gamma)
        assert np.abs(V - want).max() <= 1e-11 * np.abs(want).max()
    assert evaluator.updates > 5 * evaluator.solves


def test_value_iteration_on_sparse_models_keeps_the_dense_bits():
    """Value iteration runs its products over the non-zero entries of each row only; each product
    still goes to the partial sum of the dense four-sum product, in the same order, so the values are
    those of the dense arithmetic bit for bit (written out here in numpy, one column after the other)."""
    rng = np.random.default_rng(11)
    R, S, A, gamma, tol = 3, 25, 5, 0.95, 1e-3
    P = np.zeros((R, S, A, S))
    for i, s, a in np.ndindex(R, S, A):  # a few successors per pair, some rows empty (untried)
        if rng.random() < 0.8:
            succ = rng.choice(S, size=rng.integers(1, 5), replace=False)
            P[i, s, a, succ] = rng.dirichlet(np.ones(succ.size))
    r, Q0 = rng.random((R, S, A)), rng.random((R, S, A)) * 20
    got, _ = value_iteration(P.reshape(R, S * A, S), r, Q0, gamma, tol)
    full = S - S % 4
    want = Q0.copy()
    for i in range(R):
        Q = Q0[i].copy()
        while True:
            V = Q.max(axis=1)
            acc = np.zeros((4, S, A))
            for j in range(S):  # the dense kernel's partial sums: column j to sum j % 4 (the tail to 0)
                acc[j % 4 if j < full else 0] += P[i, :, :, j] * V[j]
            Q_new = r[i] + gamma * ((acc[0] + acc[1]) + (acc[2] + acc[3]))
            done = not np.abs(Q_new - Q).max() >= tol
            Q = Q_new
            if done:
                break
        want[i] = Q
    assert got.tobytes() == want.tobytes()
