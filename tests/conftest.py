"""Shared fixtures: small worlds and the quick settings every smoke test uses."""

import numpy as np
import pytest

from bbn.world.gridworld import make_gridworld
from bbn.world.mdp import TabularMDP


@pytest.fixture(scope="session")
def grid_world():
    mdp, _ = make_gridworld(0)
    return mdp


def random_transitions(
    rng: np.random.Generator, S: int, A: int, batch: tuple[int, ...] = (), concentration: float = 1.0
) -> np.ndarray:
    """Random transition probabilities ``P (*batch, S, A, S)``: every row a Dirichlet draw of the
    given concentration (1: uniform over the simplex; below 1: a few likely next states)."""
    return rng.dirichlet(np.full(S, float(concentration)), size=(*batch, S, A))


def random_mdp(rng: np.random.Generator, S: int = 6, A: int = 3):
    """A dense random MDP (P, r_sa) for planner tests."""
    P = random_transitions(rng, S, A)
    r = rng.normal(size=(S, A))
    return P, r


def random_world(seed: int = 0, n_states: int = 7, n_actions: int = 5) -> TabularMDP:
    """A random world (peaked rows, state rewards in [0, 1)) for agent and runner tests."""
    rng = np.random.default_rng(seed)
    P = random_transitions(rng, n_states, n_actions, concentration=0.3)
    return TabularMDP(P=P, R=rng.random(n_states), start=0)


@pytest.fixture(autouse=True)
def _restore_project_root_variable():
    """Every test leaves ``$BBN_ROOT`` as it found it: the CLI's ``--root`` sets it for the process
    (so that notebook kernels inherit it), which a later test's subprocess would inherit too."""
    import os

    before = os.environ.get("BBN_ROOT")
    yield
    if before is None:
        os.environ.pop("BBN_ROOT", None)
    else:
        os.environ["BBN_ROOT"] = before
