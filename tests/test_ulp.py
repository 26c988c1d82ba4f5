"""Rounding cannot decide a trajectory: every agent, perturbed at the 1-ulp level, does the same.

Another CPU computes the planners' linear solves and matrix products, numpy's logarithms and the
bandit indices with other last bits.  This test plays that machine: it wraps each floating-point
kernel (`bbn.world.kernels.KERNELS` and the transcendental functions of the equations and the
indices) so that its output is multiplied, element by element, by ``1 + k * 2**-52`` with k drawn
from {-2, ..., 2} (the compiled planners' solves and products take their k from
`bbn.world.kernels.ULP_NOISE`, which the test fills the same way), and checks that every
registered agent, under both convention profiles, takes
the same actions: the rewards, the internal rewards' decisions, the counts and the transition
errors are bit-identical; the policy value error (a value of solves) agrees to a relative 1e-9.

The same perturbation with exact ties (``tie_tol=0``) changes trajectories of the planning
agents: `test_exact_ties_are_decided_by_rounding` shows the test has teeth.
"""

from __future__ import annotations

import functools
import sys

import numpy as np
import pytest

import bbn.agents.equations as equations
import bbn.agents.klucb_agents as klucb_agents
from bbn.agents import CONVENTIONS, INDICES, REGISTRY, CountModel, convention_overrides, make_config
from bbn.engine.runner import RunSpec, run_experiment
from bbn.world import kernels
from bbn.world.schedules import SingleChange

EPS = np.finfo(float).eps

#: Functions of the package whose float output feeds a decision, besides `kernels.KERNELS`.
TRANSCENDENTAL = (
    equations.entropy_from_counts,
    equations.zeta_from_counts,
    equations.ucb_index,
    equations.ucb_index_discounted,
    klucb_agents.klucb_q_index,
)

N_RUNS, N_STEPS, CHANGE = 4, 400, 200
#: Arrays that must be bit-identical, and the one compared to a relative tolerance.
EXACT = ("reward_ext", "transition_error_l1")
TOLERANT = ("policy_value_error", "reward_int")


def _perturbed(fn, rng: np.random.Generator):
    """`fn` whose finite float output is scaled by ``1 + k eps`` elementwise, k in {-2..2}."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        out = fn(*args, **kwargs)
        if isinstance(out, np.ndarray) and out.dtype == np.float64 and out.size:
            k = rng.integers(-2, 3, size=out.shape)
            out = np.where(np.isfinite(out), out * (1.0 + k * EPS), out)
        return out

    return wrapper


def _perturb_everything(monkeypatch, rng):
    """Wrap every kernel wherever the package binds it: module attributes, the index registry,
    and the count models' Bellman expectation; and give the compiled planners' kernels their k."""
    targets = {id(getattr(kernels, n)): getattr(kernels, n) for n in kernels.KERNELS}
    targets.update({id(f): f for f in TRANSCENDENTAL})
    wrapped = {i: _perturbed(f, rng) for i, f in targets.items()}
    for name, module in list(sys.modules.items()):
        if name == "bbn" or name.startswith("bbn."):
            for attr, value in list(vars(module).items()):
                if callable(value) and id(value) in wrapped:
                    monkeypatch.setattr(module, attr, wrapped[id(value)])
    for key, fn in list(INDICES.items()):
        if id(fn) in wrapped:
            monkeypatch.setitem(INDICES, key, wrapped[id(fn)])
    expectation = CountModel.expectation
    monkeypatch.setattr(CountModel, "expectation", lambda self, model, V: _perturbed(expectation, rng)(self, model, V))
    monkeypatch.setattr(kernels, "ULP_NOISE", rng.integers(-2, 3, size=100_003))  # a prime: no short cycle
    return len(wrapped) + 1


def _run(name: str, profile: str, tie_tol: float | None = None):
    kw = convention_overrides(profile, name)
    if tie_tol is not None:
        kw["tie_tol"] = tie_tol
    res = run_experiment(
        [(name, make_config(name, **kw))],
        RunSpec(
            n_runs=N_RUNS,
            n_steps=N_STEPS,
            seed=3,
            schedule=SingleChange(step=CHANGE),
            eval_every=20,
            progress=False,
            keep_agents=True,
        ),
    )
    agent = res.meta["final"][0][0]
    return res, agent


def _counts(agent) -> np.ndarray | None:
    return None if agent is None else np.asarray(agent.n_sas).copy()


CASES = [(name, profile) for profile in CONVENTIONS for name in REGISTRY]


@pytest.mark.parametrize(("name", "profile"), CASES, ids=[f"{n}-{p}" for n, p in CASES])
def test_trajectories_survive_one_ulp_perturbations(name, profile, monkeypatch):
    ref, ref_agent = _run(name, profile)
    assert _perturb_everything(monkeypatch, np.random.default_rng(12345)) >= 5
    got, got_agent = _run(name, profile)
    for key in EXACT:
        a, b = getattr(ref, key), getattr(got, key)
        assert np.array_equal(a, b), f"{name} ({profile}): {key} changed under 1-ulp perturbations"
    for key in TOLERANT:
        np.testing.assert_allclose(
            getattr(got, key), getattr(ref, key), rtol=1e-9, atol=1e-12, err_msg=f"{name} ({profile}): {key}"
        )
    if ref_agent is not None:
        assert np.array_equal(_counts(ref_agent), _counts(got_agent)), f"{name} ({profile}): counts changed"


@pytest.mark.parametrize("name", ["bbn", "zeta-rmax", "rmax", "zeta-eb"])
def test_exact_ties_are_decided_by_rounding(name, monkeypatch):
    """Without the tie rule (``tie_tol=0``), the same perturbations change the planning agents'
    trajectories: the test above would fail."""
    ref, _ = _run(name, "default", tie_tol=0.0)
    _perturb_everything(monkeypatch, np.random.default_rng(12345))
    got, _ = _run(name, "default", tie_tol=0.0)
    assert not np.array_equal(ref.reward_ext, got.reward_ext) or not np.array_equal(
        ref.transition_error_l1, got.transition_error_l1
    )
