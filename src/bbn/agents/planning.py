"""Model-based baselines that plan by value iteration on the learned model.

zeta-R-Max and zeta-EB (Lopes et al. 2012), R-Max (Brafman & Tennenholtz 2002),
BEB (Kolter & Ng 2009) and epsilon-greedy.  After every step each agent sets its
planning reward ``r_plan (R, S, A)``, then runs value iteration on its planning
model (exact policy iteration by default; value iteration to `vi_tol`, warm-started,
as the replication [Re23] does, with ``planner="value-iteration"``).  A pair never
tried is by default modelled as a self-loop with its planning reward, so its value
is ``r_plan + gamma V(s)`` (the optimistic value of the unknown); with
``untried="start-value"`` it keeps its start value until its first visit, as in
Re23.  Actions are greedy in Q, ties broken uniformly at random.

Every convention in which Re23's code differs from the defaults is a field
(`untried`, `planner`, `zeta_timing`, R-Max's `m_noisy`, BEB's `prior_count`,
`prior_shape` and `model`); `bbn.agents.CONVENTIONS["re23"]` sets them all.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import ClassVar, Literal

import numpy as np

from .equations import (
    argmax_random,
    beb_reward,
    rmax_reward,
    zeta_eb_reward,
    zeta_from_counts,
    zeta_rmax_reward,
)
from .base import AgentConfig, CountModel
from .planners import PolicyIteration, value_iteration

__all__ = [
    "PlanningConfig",
    "ZetaRMaxConfig",
    "ZetaEBConfig",
    "RMaxConfig",
    "BEBConfig",
    "EpsilonGreedyConfig",
    "PlanningAgent",
    "ZetaRMaxAgent",
    "ZetaEBAgent",
    "RMaxAgent",
    "BEBAgent",
    "EpsilonGreedyAgent",
]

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

    FIELD_DOCS: ClassVar[dict[str, str]] = dict(_PLAN_DOCS)
    FIELD_RANGES: ClassVar[dict[str, str]] = {"gamma": "(0, 1)", "vi_tol": "(0, inf)", "r_max": "(-inf, inf)"}


@dataclass(frozen=True)
class _ZetaConfig(PlanningConfig):
    k: int = 10
    alpha: float = 0.3
    prior: float = 0.01
    zeta_initial: float = 10.0
    zeta_floor: float = 1e-3
    zeta_timing: Literal["current", "previous"] = "current"

    FIELD_DOCS: ClassVar[dict[str, str]] = {
        **_PLAN_DOCS,
        "k": "window of recent samples whose learning progress zeta measures (paper and Lopes12: 10)",
        "alpha": "weight of the sqrt-variance term of zeta (not in Lopes12; Re23 fitted 0.3 / 0.1)",
        "prior": "pseudo-count added to every next state in the leave-one-out log-loss (Re23: 0.01)",
        "zeta_initial": "zeta of a pair with at most k samples (Re23: 10)",
        "zeta_floor": "lower bound of zeta (Re23: 1e-3)",
        "zeta_timing": "zeta the planning reward uses: 'current' (updated with the pair's newest sample) "
        "or 'previous' (its value before the pair's last visit, kept until the next visit; Re23)",
    }
    FIELD_RANGES: ClassVar[dict[str, str]] = {
        "k": "[1, inf)", "alpha": "[0, inf)", "prior": "(0, inf)", "zeta_initial": "(0, inf)", "zeta_floor": "(0, inf)",
    }


@dataclass(frozen=True)
class ZetaRMaxConfig(_ZetaConfig):
    m: float = 0.9
    FIELD_DOCS: ClassVar[dict[str, str]] = {
        **_ZetaConfig.FIELD_DOCS,
        "m": "R_max is used while zeta >= m (BBN paper: 0.9 'as in [1]'; Re23 fitted 2)",
    }
    FIELD_RANGES: ClassVar[dict[str, str]] = {"m": "[0, inf)"}


@dataclass(frozen=True)
class ZetaEBConfig(_ZetaConfig):
    alpha: float = 0.1
    beta: float = 3.0
    FIELD_DOCS: ClassVar[dict[str, str]] = {
        **_ZetaConfig.FIELD_DOCS,
        "beta": "bonus scale of zeta-EB, r + beta / (1 + 1/sqrt(zeta)) (not in Lopes12; Re23 fitted 3)",
    }
    FIELD_RANGES: ClassVar[dict[str, str]] = {"beta": "[0, inf)"}


@dataclass(frozen=True)
class RMaxConfig(PlanningConfig):
    m: float = 8.0
    m_noisy: float | None = None
    noisy_cells: tuple[int, ...] = (1, 3, 11, 13)
    FIELD_DOCS: ClassVar[dict[str, str]] = {
        **_PLAN_DOCS,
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
        **_PLAN_DOCS,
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
        **_PLAN_DOCS,
        "epsilon": "probability of a uniformly random action (0.1; Re23 used 0.3 or 0.01 by metric)",
    }
    FIELD_RANGES: ClassVar[dict[str, str]] = {"epsilon": "[0, 1]"}


class PlanningAgent(CountModel):
    """Greedy agent on ``Q = VI(r_plan, P_plan)``; subclasses define `planning_reward`."""

    def __init__(self, config: PlanningConfig, n_runs: int, n_states: int, n_actions: int) -> None:
        super().__init__(n_runs, n_states, n_actions)
        self.config = config
        R, S, A = n_runs, n_states, n_actions
        self.start_value = self._start_value()
        # planning model: learned rows once tried; before, a self-loop, or (untried="start-value")
        # an empty row with reward start_value, so that Q = start_value exactly
        self.p_plan = np.zeros((R, S, A, S))
        if config.untried == "self-loop":
            self.p_plan[:, np.arange(S), :, np.arange(S)] = 1.0
        self._p_plan_f = self.p_plan.reshape(R * S * A, S)
        self.r_plan = self._planning_reward()
        if config.untried == "self-loop":
            self.Q = self.r_plan / (1.0 - config.gamma)  # optimistic start: the self-loop value
        else:
            self.Q = np.full((R, S, A), self.start_value)
        self.policy = np.zeros((R, S), dtype=np.intp)  # warm start of policy iteration
        self.vi_sweeps = 0  # total sweeps / policy evaluations (for the benchmark's profile)

    def planning_reward(self) -> np.ndarray:
        raise NotImplementedError

    def _start_value(self) -> float:
        """Q of every pair before any data: R_max / (1 - gamma) (the bonus agents override it)."""
        return self.config.r_max / (1.0 - self.config.gamma)

    def _planning_reward(self) -> np.ndarray:
        """`planning_reward`, with the start value on untried pairs when ``untried="start-value"``."""
        r = self.planning_reward()
        if self.config.untried == "start-value":
            r = np.where(self.n_sa > 0, r, self.start_value)
        return r

    def _planning_rows(self, f: np.ndarray) -> np.ndarray:
        """Planning-model rows of the just-visited pairs `f` (default: the empirical p_hat)."""
        return self._p_hat_f[f]

    def act(self, s: np.ndarray, u: np.ndarray, t: int) -> np.ndarray:
        return argmax_random(self.Q[self._runs, s], u)

    def _after_observe(self, f: np.ndarray, s_next: np.ndarray) -> None:
        """Hook for per-pair statistics (zeta) after the counts were updated."""

    def update(self, s: np.ndarray, a: np.ndarray, r: np.ndarray, s_next: np.ndarray, t: int) -> None:
        f = self.observe(s, a, r, s_next)
        self._p_plan_f[f] = self._planning_rows(f)
        self._after_observe(f, s_next)
        self.r_plan = self._planning_reward()
        self._plan()

    def _plan(self) -> None:
        if self.config.planner == "policy-iteration":
            self._plan_pi()
        else:
            self._plan_vi()

    @cached_property
    def _pi_planner(self) -> PolicyIteration:
        return PolicyIteration(self.n_runs, self.n_states, self.n_actions)

    def _plan_pi(self) -> None:
        """Exact planning by policy iteration, warm-started from the previous policy
        (`bbn.agents.planners.PolicyIteration`: bit-identical to plain policy iteration)."""
        planner = self._pi_planner
        before = planner.evaluations
        self.policy, self.Q = planner.plan(self._p_plan_f, self.r_plan, self.policy, self.config.gamma)
        self.vi_sweeps += planner.evaluations - before

    def _plan_vi(self) -> None:
        """Value iteration warm-started from Q; each run stops on its own residual."""
        R, S, A = self.n_runs, self.n_states, self.n_actions
        self.Q, sweeps = value_iteration(self.p_plan.reshape(R, S * A, S), self.r_plan, self.Q,
                                         self.config.gamma, self.config.vi_tol)
        self.vi_sweeps += sweeps


class _ZetaAgent(PlanningAgent):
    has_internal_reward: ClassVar[bool] = True  # internal_reward records zeta of the visited pair

    def __init__(self, config: _ZetaConfig, n_runs: int, n_states: int, n_actions: int) -> None:
        R, S, A = n_runs, n_states, n_actions
        self.zeta = np.full((R, S, A), float(config.zeta_initial))
        # zeta the planning reward reads: zeta itself ("current"), or its value before the last visit
        self.zeta_plan = self.zeta if config.zeta_timing == "current" else self.zeta.copy()
        self.recent = np.zeros((R * S * A, config.k), dtype=np.intp)  # ring buffer of the last k s'
        super().__init__(config, n_runs, n_states, n_actions)

    def _after_observe(self, f: np.ndarray, s_next: np.ndarray) -> None:
        cfg = self.config
        n = self._n_sa_f[f]
        self.recent[f, (n.astype(np.intp) - 1) % cfg.k] = s_next
        window = self.recent[f]  # (R, k); holds exactly the last k samples once n >= k
        recent_counts = (window[:, :, None] == np.arange(self.n_states)).sum(axis=1)
        z = zeta_from_counts(
            self._n_sas_f[f], recent_counts, k=cfg.k, alpha=cfg.alpha, prior=cfg.prior,
            initial=cfg.zeta_initial, floor=cfg.zeta_floor,
        )
        self.internal_reward = z  # the fresh zeta of the visited pair, whatever the timing
        if cfg.zeta_timing == "previous":  # Re23: plan with the zeta from before this visit, until the next one
            self.zeta_plan.reshape(-1)[f] = self.zeta.reshape(-1)[f]
        self.zeta.reshape(-1)[f] = z


class ZetaRMaxAgent(_ZetaAgent):
    """zeta-R-Max, eq. (4): R_max while the learning progress zeta(s,a) >= m."""

    def planning_reward(self) -> np.ndarray:
        return zeta_rmax_reward(self.r_hat, self.zeta_plan, self.config.m, self.config.r_max)  # eq. 4


class ZetaEBAgent(_ZetaAgent):
    """zeta-EB: empirical reward plus beta / (1 + 1/sqrt(zeta))."""

    def __init__(self, config: ZetaEBConfig, n_runs: int, n_states: int, n_actions: int) -> None:
        super().__init__(config, n_runs, n_states, n_actions)
        self.Q = np.full_like(self.Q, self.start_value)  # Re23's start

    def _start_value(self) -> float:
        return (self.config.r_max + self.config.beta) / (1.0 - self.config.gamma)

    def planning_reward(self) -> np.ndarray:
        return zeta_eb_reward(self.r_hat, self.zeta_plan, self.config.beta)


class RMaxAgent(PlanningAgent):
    """R-Max, eq. (3): R_max until n(s,a) >= m."""

    def __init__(self, config: RMaxConfig, n_runs: int, n_states: int, n_actions: int) -> None:
        self._m = config.m if config.m_noisy is None else config.m_of_state(n_states)  # (S, 1) per state
        super().__init__(config, n_runs, n_states, n_actions)

    def planning_reward(self) -> np.ndarray:
        return rmax_reward(self.r_hat, self.n_sa, self._m, self.config.r_max)  # eq. 3


class BEBAgent(PlanningAgent):
    """BEB: empirical reward plus beta / (1 + n0 + n(s,a))."""

    def __init__(self, config: BEBConfig, n_runs: int, n_states: int, n_actions: int) -> None:
        super().__init__(config, n_runs, n_states, n_actions)
        self.Q = np.full_like(self.Q, self.start_value)
        self.rngs: list[np.random.Generator] | None = None  # one per run (`set_rngs`), for model="posterior-draw"
        self._prior_f: np.ndarray | None = None  # (R*S*A, S) Dirichlet prior n0 * base
        if config.prior_shape == "uniform":
            self._prior_f = np.full((n_runs * n_states * n_actions, n_states), config.prior_count / n_states)

    @property
    def needs_rngs(self) -> bool:
        """Whether the run loop must call `set_rngs` (posterior draws need gamma variates)."""
        return self.config.model == "posterior-draw"

    @property
    def needs_true_model(self) -> bool:
        """Whether the run loop must call `set_true_model` (the informative prior)."""
        return self.config.prior_shape == "informative"

    def set_rngs(self, rngs: list[np.random.Generator]) -> None:
        """One generator per run, from the run's own agent stream (so runs stay independent)."""
        if len(rngs) != self.n_runs:
            raise ValueError(f"`rngs` must hold one generator per run ({self.n_runs}); got {len(rngs)}")
        self.rngs = list(rngs)

    def set_true_model(self, P: np.ndarray) -> None:
        """The informative prior: n0 times the true initial transitions P (R, S, A, S) of each run.

        This is prior knowledge of the world that no other agent has (Re23's "informative"
        condition); it stays fixed when the world changes."""
        P = np.asarray(P, dtype=float)
        R, S, A = self.n_runs, self.n_states, self.n_actions
        if P.shape != (R, S, A, S):
            raise ValueError(f"`P` must have shape {(R, S, A, S)}; got {P.shape}")
        self._prior_f = self.config.prior_count * P.reshape(R * S * A, S)

    def _start_value(self) -> float:
        return (self.config.r_max + self.config.beta) / (1.0 - self.config.gamma)

    def _planning_rows(self, f: np.ndarray) -> np.ndarray:
        if self.config.model == "empirical":
            return self._p_hat_f[f]
        if self._prior_f is None:
            raise ValueError("`prior_shape`: the informative prior needs the true P (`set_true_model`)")
        if self.rngs is None:
            raise ValueError("`model`: posterior draws need one generator per run (`set_rngs`)")
        alpha = self._prior_f[f] + self._n_sas_f[f]  # posterior Dirichlet of each visited pair
        rows = np.zeros_like(alpha)
        for j, rng in enumerate(self.rngs):  # one draw per run, from that run's own stream
            pos = alpha[j] > 0
            g = rng.standard_gamma(alpha[j, pos])  # Dirichlet draw = normalised gamma variates
            total = g.sum()
            rows[j, pos] = g / total if total > 0 else alpha[j, pos] / alpha[j, pos].sum()
        return rows

    def planning_reward(self) -> np.ndarray:
        return beb_reward(self.r_hat, self.n_sa, self.config.beta, self.config.prior_count)


class EpsilonGreedyAgent(PlanningAgent):
    """Model-based epsilon-greedy: greedy in Q of the learned model (untried pairs
    optimistic at R_max), a uniformly random action with probability epsilon."""

    def __init__(self, config: EpsilonGreedyConfig, n_runs: int, n_states: int, n_actions: int) -> None:
        super().__init__(config, n_runs, n_states, n_actions)
        self.n_uniforms = n_actions + 1  # A for the action draw, one for the coin

    def planning_reward(self) -> np.ndarray:
        return np.where(self.n_sa > 0, self.r_hat, self.config.r_max)

    def act(self, s: np.ndarray, u: np.ndarray, t: int) -> np.ndarray:
        A = self.n_actions
        greedy = argmax_random(self.Q[self._runs, s], u[:, :A])
        random_action = np.argmax(u[:, :A], axis=1)  # uniform over actions
        return np.where(u[:, A] < self.config.epsilon, random_action, greedy)
