"""The configurations of the model-based baselines (`bbn.agents.planning`): their fields, the
documentation of each field (`FIELD_DOCS`) and its range (`FIELD_RANGES`, checked element by element
by `bbn.agents.base.AgentConfig`, per-run values included)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np

from .base import AgentConfig

__all__ = ["PlanningConfig", "ZetaRMaxConfig", "ZetaEBConfig", "RMaxConfig", "BEBConfig", "EpsilonGreedyConfig"]


_PLAN_DOCS = {
    "gamma": "discount of value iteration (0.95; inferred by Re23, not stated in Lopes12)",
    "planner": "'policy-iteration' (exact, warm-started from the previous policy) or 'value-iteration' "
    "(warm-started, to vi_tol, as Re23)",
    "vi_tol": "value iteration stops when the sup-norm change of Q is below this (Re23: 1e-3)",
    "r_max": "maximal reward R_max (1, the goal reward)",
    "untried": "value of a pair never tried: 'self-loop' (a self-loop with its planning reward, "
    "r_plan + gamma V(s)) or 'start-value' (fixed at the agent's start value, R_max/(1-gamma) or "
    "(R_max+beta)/(1-gamma) for the bonus agents, until its first visit; Re23)",
}


@dataclass(frozen=True)
class PlanningConfig(AgentConfig):
    gamma: float = 0.95
    planner: Literal["policy-iteration", "value-iteration"] = "policy-iteration"
    vi_tol: float = 1e-3
    r_max: float = 1.0
    untried: Literal["self-loop", "start-value"] = "self-loop"

    FIELD_DOCS: ClassVar[dict[str, str]] = _PLAN_DOCS
    FIELD_RANGES: ClassVar[dict[str, str]] = {"gamma": "(0, 1)", "vi_tol": "(0, inf)", "r_max": "(-inf, inf)"}


@dataclass(frozen=True)
class ZetaConfig(PlanningConfig):
    k: int = 10
    alpha: float = 0.3
    prior: float = 0.01
    zeta_initial: float = 10.0
    zeta_floor: float = 1e-3
    zeta_timing: Literal["current", "previous"] = "current"

    FIELD_DOCS: ClassVar[dict[str, str]] = {
        "k": "window of recent samples whose learning progress zeta measures (paper and Lopes12: 10)",
        "alpha": "weight of the sqrt-variance term of zeta (not in Lopes12; Re23 fitted 0.3 / 0.1)",
        "prior": "pseudo-count added to every next state in the leave-one-out log-loss (Re23: 0.01)",
        "zeta_initial": "zeta of a pair with at most k samples (Re23: 10)",
        "zeta_floor": "lower bound of zeta (Re23: 1e-3)",
        "zeta_timing": "zeta the planning reward uses: 'current' (updated with the pair's newest sample) "
        "or 'previous' (its value before the pair's last visit, kept until the next visit; Re23)",
    }
    FIELD_RANGES: ClassVar[dict[str, str]] = {
        "k": "[1, inf)",
        "alpha": "[0, inf)",
        "prior": "(0, inf)",
        "zeta_initial": "(0, inf)",
        "zeta_floor": "(0, inf)",
    }


@dataclass(frozen=True)
class ZetaRMaxConfig(ZetaConfig):
    m: float = 0.9
    FIELD_DOCS: ClassVar[dict[str, str]] = {
        "m": "R_max is used while zeta >= m (BBN paper: 0.9 'as in [1]'; Re23 fitted 2)",
    }
    FIELD_RANGES: ClassVar[dict[str, str]] = {"m": "[0, inf)"}


@dataclass(frozen=True)
class ZetaEBConfig(ZetaConfig):
    alpha: float = 0.1
    beta: float = 3.0
    FIELD_DOCS: ClassVar[dict[str, str]] = {
        "beta": "bonus scale of zeta-EB, r + beta / (1 + 1/sqrt(zeta)) (not in Lopes12; Re23 fitted 3)",
    }
    FIELD_RANGES: ClassVar[dict[str, str]] = {"beta": "[0, inf)"}


@dataclass(frozen=True)
class RMaxConfig(PlanningConfig):
    m: float = 8.0
    m_noisy: float | None = None
    noisy_cells: tuple[int, ...] = (1, 3, 11, 13)
    FIELD_DOCS: ClassVar[dict[str, str]] = {
        "m": "visits after which a pair is known (Re23: 8)",
        "m_noisy": "m in the cells `noisy_cells` (None: m everywhere; Re23's 'informative' R-Max: 12)",
        "noisy_cells": "cells that use m_noisy (the grid's noisy cells 1, 3, 11, 13)",
    }
    FIELD_RANGES: ClassVar[dict[str, str]] = {"m": "[0, inf)", "m_noisy": "[0, inf)"}

    def __post_init__(self) -> None:
        if isinstance(self.noisy_cells, list):  # e.g. read back from a JSON sidecar
            object.__setattr__(self, "noisy_cells", tuple(self.noisy_cells))
        super().__post_init__()

    def validate(self) -> None:
        super().validate()
        if not isinstance(self.noisy_cells, tuple) or any(
            isinstance(c, bool) or int(c) != c or c < 0 for c in self.noisy_cells
        ):
            raise ValueError(f"`noisy_cells` must be a tuple of cell indices; got {self.noisy_cells!r}")

    def m_of_state(self, n_states: int) -> np.ndarray:
        """(S, 1) m of each state (broadcasts over actions)."""
        m = np.full((n_states, 1), float(self.m))
        if self.m_noisy is not None:
            if max(self.noisy_cells, default=-1) >= n_states:
                raise ValueError(f"`noisy_cells` {self.noisy_cells} do not fit a world of {n_states} states")
            m[list(self.noisy_cells)] = float(self.m_noisy)
        return m


@dataclass(frozen=True)
class BEBConfig(PlanningConfig):
    beta: float = 7.0
    prior_count: float = 0.0
    prior_shape: Literal["uniform", "informative"] = "uniform"
    model: Literal["empirical", "posterior-draw"] = "empirical"
    FIELD_DOCS: ClassVar[dict[str, str]] = {
        "beta": "bonus scale, r + beta / (1 + n0 + n) (Re23 fitted 7)",
        "prior_count": "total weight n0 of the Dirichlet prior of a pair (0: no prior knowledge of the "
        "world; Re23: 2, so its bonus is beta / (3 + n))",
        "prior_shape": "how n0 is spread over next states: 'uniform' (n0/S each) or 'informative' "
        "(n0 times the true initial P of the pair, given by the run loop; Re23)",
        "model": "transition model planned on: 'empirical' (n(s,a,.)/n(s,a)) or 'posterior-draw' (a draw "
        "from Dirichlet(n0 prior + n(s,a,.)), redrawn for the visited pair after each step; Re23)",
    }
    FIELD_RANGES: ClassVar[dict[str, str]] = {"beta": "[0, inf)", "prior_count": "[0, inf)"}


@dataclass(frozen=True)
class EpsilonGreedyConfig(PlanningConfig):
    epsilon: float = 0.1
    FIELD_DOCS: ClassVar[dict[str, str]] = {
        "epsilon": "probability of a uniformly random action (0.1; Re23 used 0.3 or 0.01 by metric)",
    }
    FIELD_RANGES: ClassVar[dict[str, str]] = {"epsilon": "[0, 1]"}
