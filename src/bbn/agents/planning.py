"""Model-based baselines that plan by value iteration on the learned model.

zeta-R-Max and zeta-EB (Lopes et al. 2012), R-Max (Brafman & Tennenholtz 2002),
BEB (Kolter & Ng 2009) and epsilon-greedy.  After every step each agent sets its
planning reward ``r_plan (R, S, A)``, then runs value iteration on its planning
model, warm-started from the previous Q, to `vi_tol` (paper/sources.md: 1e-3, as the
replication [Re23] does).  A pair never tried is modelled as a self-loop, so its
value is ``r_plan / (1 - gamma)`` (the optimistic value of the unknown).  Actions
are greedy in Q, ties broken uniformly at random.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np

from ..equations import (
    argmax_random,
    beb_reward,
    rmax_reward,
    zeta_eb_reward,
    zeta_from_counts,
    zeta_rmax_reward,
)
from .base import AgentConfig, CountModel, _check_choice, _check_nonneg, _check_open_unit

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
}


@dataclass(frozen=True)
class PlanningConfig(AgentConfig):
    gamma: float = 0.95
    planner: Literal["policy-iteration", "value-iteration"] = "policy-iteration"
    vi_tol: float = 1e-3
    r_max: float = 1.0

    FIELD_DOCS: ClassVar[dict[str, str]] = dict(_PLAN_DOCS)
    FIELD_RANGES: ClassVar[dict[str, str]] = {"gamma": "(0, 1)", "vi_tol": "(0, inf)", "r_max": "(-inf, inf)"}

    def validate(self) -> None:
        _check_open_unit("gamma", self.gamma)
        _check_choice("planner", self.planner, ("policy-iteration", "value-iteration"))
        if not self.vi_tol > 0:
            raise ValueError(f"`vi_tol` must be > 0; got {self.vi_tol}")


@dataclass(frozen=True)
class _ZetaConfig(PlanningConfig):
    k: int = 10
    alpha: float = 0.3
    prior: float = 0.01
    zeta_initial: float = 10.0
    zeta_floor: float = 1e-3

    FIELD_DOCS: ClassVar[dict[str, str]] = {
        **_PLAN_DOCS,
        "k": "window of recent samples whose learning progress zeta measures (paper and Lopes12: 10)",
        "alpha": "weight of the sqrt-variance term of zeta (not in Lopes12; Re23 fitted 0.3 / 0.1)",
        "prior": "pseudo-count added to every next state in the leave-one-out log-loss (Re23: 0.01)",
        "zeta_initial": "zeta of a pair with at most k samples (Re23: 10)",
        "zeta_floor": "lower bound of zeta (Re23: 1e-3)",
    }
    FIELD_RANGES: ClassVar[dict[str, str]] = {
        "k": "[1, inf)", "alpha": "[0, inf)", "prior": "(0, inf)", "zeta_initial": "(0, inf)", "zeta_floor": "(0, inf)",
    }

    def validate(self) -> None:
        super().validate()
        if int(self.k) != self.k or self.k < 1:
            raise ValueError(f"`k` must be a positive integer; got {self.k}")
        _check_nonneg("alpha", self.alpha)
        if not self.prior > 0:
            raise ValueError(f"`prior` must be > 0; got {self.prior}")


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

    def validate(self) -> None:
        super().validate()
        _check_nonneg("beta", self.beta)


@dataclass(frozen=True)
class RMaxConfig(PlanningConfig):
    m: float = 8.0
    FIELD_DOCS: ClassVar[dict[str, str]] = {**_PLAN_DOCS, "m": "visits after which a pair is known (Re23: 8)"}
    FIELD_RANGES: ClassVar[dict[str, str]] = {"m": "[0, inf)"}


@dataclass(frozen=True)
class BEBConfig(PlanningConfig):
    beta: float = 7.0
    prior_count: float = 0.0
    FIELD_DOCS: ClassVar[dict[str, str]] = {
        **_PLAN_DOCS,
        "beta": "bonus scale, r + beta / (1 + n0 + n) (Re23 fitted 7)",
        "prior_count": "Dirichlet pseudo-count n0 of the pair (0: no prior knowledge of the world)",
    }
    FIELD_RANGES: ClassVar[dict[str, str]] = {"beta": "[0, inf)", "prior_count": "[0, inf)"}

    def validate(self) -> None:
        super().validate()
        _check_nonneg("beta", self.beta)
        _check_nonneg("prior_count", self.prior_count)


@dataclass(frozen=True)
class EpsilonGreedyConfig(PlanningConfig):
    epsilon: float = 0.1
    FIELD_DOCS: ClassVar[dict[str, str]] = {
        **_PLAN_DOCS,
        "epsilon": "probability of a uniformly random action (0.1; Re23 used 0.3 or 0.01 by metric)",
    }
    FIELD_RANGES: ClassVar[dict[str, str]] = {"epsilon": "[0, 1]"}

    def validate(self) -> None:
        super().validate()
        if not 0.0 <= self.epsilon <= 1.0:
            raise ValueError(f"`epsilon` must be in [0, 1]; got {self.epsilon}")


class PlanningAgent(CountModel):
    """Greedy agent on ``Q = VI(r_plan, P_plan)``; subclasses define `planning_reward`."""

    def __init__(self, config: PlanningConfig, n_runs: int, n_states: int, n_actions: int) -> None:
        super().__init__(n_runs, n_states, n_actions)
        self.config = config
        R, S, A = n_runs, n_states, n_actions
        # planning model: learned rows once tried, a self-loop before
        self.p_plan = np.zeros((R, S, A, S))
        self.p_plan[:, np.arange(S), :, np.arange(S)] = 1.0
        self._p_plan_f = self.p_plan.reshape(R * S * A, S)
        self.r_plan = self.planning_reward()
        self.Q = self.r_plan / (1.0 - config.gamma)  # optimistic start: the self-loop value
        self.policy = np.zeros((R, S), dtype=np.intp)  # warm start of policy iteration
        self.vi_sweeps = 0  # total sweeps / policy evaluations (for the benchmark's profile)
        self._eye = np.eye(S)
        self._state_idx = np.arange(S)

    def planning_reward(self) -> np.ndarray:
        raise NotImplementedError

    def act(self, s: np.ndarray, u: np.ndarray, t: int) -> np.ndarray:
        return argmax_random(self.Q[self._runs, s], u)

    def _after_observe(self, f: np.ndarray, s_next: np.ndarray) -> None:
        """Hook for per-pair statistics (zeta) after the counts were updated."""

    def update(self, s: np.ndarray, a: np.ndarray, r: np.ndarray, s_next: np.ndarray, t: int) -> None:
        f = self.observe(s, a, r, s_next)
        self._p_plan_f[f] = self._p_hat_f[f]
        self._after_observe(f, s_next)
        self.r_plan = self.planning_reward()
        self._plan()

    def _plan(self) -> None:
        if self.config.planner == "policy-iteration":
            self._plan_pi()
        else:
            self._plan_vi()

    def _plan_pi(self) -> None:
        """Exact planning by policy iteration, warm-started from the previous policy.

        Evaluate the policy exactly (one linear solve per run), improve greedily where an
        action is better by more than a relative 1e-12; stop when no run improves.  A run
        whose policy is stable is re-evaluated identically, so runs stay independent."""
        R, S, A = self.n_runs, self.n_states, self.n_actions
        g = self.config.gamma
        states = self._state_idx
        Pf = self.p_plan.reshape(R, S * A, S)
        pi, Q = self.policy.copy(), np.empty((R, S, A))
        active = self._runs  # runs whose policy may still improve
        while active.size:
            self.vi_sweeps += 1
            rows, p_a = active[:, None], pi[active]
            P_pi = self.p_plan[rows, states, p_a]  # (r, S, S)
            r_pi = self.r_plan[rows, states, p_a]  # (r, S)
            V = np.linalg.solve(self._eye - g * P_pi, r_pi[:, :, None])  # (I - g P_pi) V = r_pi
            Q_a = self.r_plan[active] + g * (Pf[active] @ V).reshape(-1, S, A)
            Q[active] = Q_a
            q_pi = np.take_along_axis(Q_a, p_a[:, :, None], axis=2)[:, :, 0]
            better = Q_a.max(axis=2) > q_pi + 1e-12 * (1.0 + np.abs(q_pi))
            pi[active] = np.where(better, Q_a.argmax(axis=2), p_a)
            active = active[better.any(axis=1)]
        self.policy = pi
        self.Q = Q

    def _plan_vi(self) -> None:
        """Value iteration warm-started from Q; each run stops on its own residual."""
        R, S, A = self.n_runs, self.n_states, self.n_actions
        g, tol = self.config.gamma, self.config.vi_tol
        Pf = self.p_plan.reshape(R, S * A, S)
        Q = self.Q
        active = np.ones(R, dtype=bool)
        while True:
            self.vi_sweeps += 1
            Q_new = self.r_plan + g * (Pf @ Q.max(axis=2)[:, :, None]).reshape(R, S, A)
            residual = np.abs(Q_new - Q).reshape(R, -1).max(axis=1)
            Q = np.where(active[:, None, None], Q_new, Q)
            active &= residual >= tol
            if not active.any():
                break
        self.Q = Q


class _ZetaAgent(PlanningAgent):
    has_internal_reward: ClassVar[bool] = True  # internal_reward records zeta of the visited pair

    def __init__(self, config: _ZetaConfig, n_runs: int, n_states: int, n_actions: int) -> None:
        R, S, A = n_runs, n_states, n_actions
        self.zeta = np.full((R, S, A), float(config.zeta_initial))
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
        self.zeta.reshape(-1)[f] = z
        self.internal_reward = z


class ZetaRMaxAgent(_ZetaAgent):
    """zeta-R-Max, eq. (4): R_max while the learning progress zeta(s,a) >= m."""

    def planning_reward(self) -> np.ndarray:
        return zeta_rmax_reward(self.r_hat, self.zeta, self.config.m, self.config.r_max)  # eq. 4


class ZetaEBAgent(_ZetaAgent):
    """zeta-EB: empirical reward plus beta / (1 + 1/sqrt(zeta))."""

    def __init__(self, config: ZetaEBConfig, n_runs: int, n_states: int, n_actions: int) -> None:
        super().__init__(config, n_runs, n_states, n_actions)
        self.Q = np.full_like(self.Q, (config.r_max + config.beta) / (1.0 - config.gamma))  # Re23's start

    def planning_reward(self) -> np.ndarray:
        return zeta_eb_reward(self.r_hat, self.zeta, self.config.beta)


class RMaxAgent(PlanningAgent):
    """R-Max, eq. (3): R_max until n(s,a) >= m."""

    def planning_reward(self) -> np.ndarray:
        return rmax_reward(self.r_hat, self.n_sa, self.config.m, self.config.r_max)  # eq. 3


class BEBAgent(PlanningAgent):
    """BEB: empirical reward plus beta / (1 + n0 + n(s,a))."""

    def __init__(self, config: BEBConfig, n_runs: int, n_states: int, n_actions: int) -> None:
        super().__init__(config, n_runs, n_states, n_actions)
        self.Q = np.full_like(self.Q, (config.r_max + config.beta) / (1.0 - config.gamma))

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
