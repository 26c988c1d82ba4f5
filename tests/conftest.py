"""Shared fixtures: small worlds and the quick settings every smoke test uses."""

import numpy as np
import pytest

from bbn.world.gridworld import make_gridworld


@pytest.fixture(scope="session")
def grid_world():
    mdp, _ = make_gridworld(0)
    return mdp


def random_mdp(rng: np.random.Generator, S: int = 6, A: int = 3):
    """A dense random MDP (P, r_sa) for planner tests."""
    P = rng.dirichlet(np.ones(S), size=(S, A))
    r = rng.normal(size=(S, A))
    return P, r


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
