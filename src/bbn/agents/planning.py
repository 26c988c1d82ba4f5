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

from functools import cached_property
from typing import ClassVar

import numpy as np

from ..world.kernels import ulp_noise
from .base import CountModel, check_run_lengths, run_values
from .equations import (
    argmax_random,
    beb_reward,
    rmax_reward,
    zeta_eb_reward,
    zeta_rmax_reward,
)
from .planners import PolicyIteration, kernels, value_iteration
from .planning_config import BEBConfig, PlanningConfig, RMaxConfig, ZetaConfig, ZetaEBConfig

__all__ = [
    "PlanningAgent",
    "ZetaRMaxAgent",
    "ZetaEBAgent",
    "RMaxAgent",
    "BEBAgent",
    "EpsilonGreedyAgent",
]


class PlanningAgent(CountModel):
    """Greedy agent on ``Q = VI(r_plan, P_plan)``; subclasses define `planning_reward`.

    Every numeric field may hold one value per run (`bbn.agents.base.run_values`); the planners
    (`bbn.agents.planners`) take `gamma` and `vi_tol` per run too."""

    #: Fields a subclass cannot take per run (none here).
    SCALAR_ONLY: ClassVar[tuple[str, ...]] = ()

    def __init__(self, config: PlanningConfig, n_runs: int, n_states: int, n_actions: int) -> None:
        super().__init__(n_runs, n_states, n_actions)
        check_run_lengths(config, n_runs, unsupported=self.SCALAR_ONLY)
        self.config = config
        self._fields: dict[tuple[str, int], object] = {}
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
            self.Q = self.r_plan / (1.0 - self._field("gamma"))  # optimistic start: the self-loop value
        else:
            self.Q = np.full((R, S, A), self.start_value)
        self.policy = np.zeros((R, S), dtype=np.intp)  # warm start of policy iteration
        self.vi_sweeps = 0  # total sweeps / policy evaluations (for the benchmark's profile)

    def planning_reward(self) -> np.ndarray:
        raise NotImplementedError

    def _field(self, name: str, trailing: int = 2):
        """Config field `name` as the batched arrays use it: a scalar, or its per-run values shaped
        ``(R,) + (1,) * trailing`` (default: against (R, S, A))."""
        key = (name, trailing)
        if key not in self._fields:
            self._fields[key] = run_values(getattr(self.config, name), self.n_runs, trailing)
        return self._fields[key]

    def _start_value(self) -> float | np.ndarray:
        """Q of every pair before any data: R_max / (1 - gamma) (the bonus agents override it)."""
        return self._field("r_max") / (1.0 - self._field("gamma"))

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
        return argmax_random(self.Q[self._runs, s], u, self.config.tie_tol)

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
        self.policy, self.Q = planner.plan(
            self._p_plan_f, self.r_plan, self.policy, self.config.gamma, self.config.tie_tol
        )
        self.vi_sweeps += planner.evaluations - before

    def _plan_vi(self) -> None:
        """Value iteration warm-started from Q; each run stops on its own residual."""
        R, S, A = self.n_runs, self.n_states, self.n_actions
        self.Q, sweeps = value_iteration(
            self.p_plan.reshape(R, S * A, S), self.r_plan, self.Q, self.config.gamma, self.config.vi_tol
        )
        self.vi_sweeps += sweeps


class _ZetaAgent(PlanningAgent):
    has_internal_reward: ClassVar[bool] = True  # internal_reward records zeta of the visited pair
    config: ZetaConfig

    def __init__(self, config: ZetaConfig, n_runs: int, n_states: int, n_actions: int) -> None:
        R, S, A = n_runs, n_states, n_actions
        z0 = run_values(config.zeta_initial, R, 2)
        self.zeta = np.full((R, S, A), float(z0) if np.ndim(z0) == 0 else z0)
        # zeta the planning reward reads: zeta itself ("current"), or its value before the last visit
        self.zeta_plan = self.zeta if config.zeta_timing == "current" else self.zeta.copy()
        self._k = run_values(config.k, R)  # an int, or (R,) ints: run i's window is its first k_i slots
        width = int(np.max(self._k))
        self.recent = np.zeros((R * S * A, width), dtype=np.intp)  # ring buffer of the last k s'
        super().__init__(config, n_runs, n_states, n_actions)

    def _after_observe(self, f: np.ndarray, s_next: np.ndarray) -> None:
        """zeta of the visited pairs (`bbn.agents.equations.zeta_from_counts`, eq. 4's criterion) after
        their ring buffers of the last k next states took `s_next`: one compiled call for every run
        (`bbn.world.compiled.zeta_update`, the equation's operations in numpy's order)."""
        z = np.empty(self.n_runs)
        noise, pos = ulp_noise()
        kernels().zeta_update(
            self._n_sas_f,
            self.recent,
            np.ascontiguousarray(f, dtype=np.int64),
            np.ascontiguousarray(s_next, dtype=np.int64),
            self._n_sa_f,
            *self._zeta_params,
            z,
            noise,
            pos,
        )
        self.internal_reward = z  # the fresh zeta of the visited pair, whatever the timing
        if self.config.zeta_timing == "previous":  # Re23: plan with the zeta from before this visit, until the next one
            self.zeta_plan.reshape(-1)[f] = self.zeta.reshape(-1)[f]
        self.zeta.reshape(-1)[f] = z

    @cached_property
    def _zeta_params(self) -> tuple[np.ndarray, ...]:
        """(k, alpha, prior, initial, floor) of zeta, one value per run (writable C-contiguous copies)."""
        R = self.n_runs
        k = np.array(np.broadcast_to(np.asarray(self._k), (R,)), dtype=np.int64)
        floats = [
            np.array(np.broadcast_to(np.asarray(run_values(getattr(self.config, n), R), dtype=float), (R,)))
            for n in ("alpha", "prior", "zeta_initial", "zeta_floor")
        ]
        return (k, *floats)


class ZetaRMaxAgent(_ZetaAgent):
    """zeta-R-Max, eq. (4): R_max while the learning progress zeta(s,a) >= m."""

    def planning_reward(self) -> np.ndarray:
        return zeta_rmax_reward(self.r_hat, self.zeta_plan, self._field("m"), self._field("r_max"))  # eq. 4


class ZetaEBAgent(_ZetaAgent):
    """zeta-EB: empirical reward plus beta / (1 + 1/sqrt(zeta))."""

    def __init__(self, config: ZetaEBConfig, n_runs: int, n_states: int, n_actions: int) -> None:
        super().__init__(config, n_runs, n_states, n_actions)
        self.Q = np.full_like(self.Q, self.start_value)  # Re23's start

    def _start_value(self) -> float:
        return (self._field("r_max") + self._field("beta")) / (1.0 - self._field("gamma"))

    def planning_reward(self) -> np.ndarray:
        return zeta_eb_reward(self.r_hat, self.zeta_plan, self._field("beta"))


class RMaxAgent(PlanningAgent):
    """R-Max, eq. (3): R_max until n(s,a) >= m."""

    def __init__(self, config: RMaxConfig, n_runs: int, n_states: int, n_actions: int) -> None:
        if isinstance(config.m, tuple) or isinstance(config.m_noisy, tuple):  # per run: (R, S, 1)
            m = np.broadcast_to(run_values(config.m, n_runs, 2), (n_runs, n_states, 1)).astype(float)
            if config.m_noisy is not None:
                if max(config.noisy_cells, default=-1) >= n_states:
                    raise ValueError(f"`noisy_cells` {config.noisy_cells} do not fit a world of {n_states} states")
                m[:, list(config.noisy_cells)] = run_values(config.m_noisy, n_runs, 2)
            self._m: float | np.ndarray = m
        else:
            self._m = config.m if config.m_noisy is None else config.m_of_state(n_states)  # (S, 1) per state
        super().__init__(config, n_runs, n_states, n_actions)

    def planning_reward(self) -> np.ndarray:
        return rmax_reward(self.r_hat, self.n_sa, self._m, self._field("r_max"))  # eq. 3


class BEBAgent(PlanningAgent):
    """BEB: empirical reward plus beta / (1 + n0 + n(s,a))."""

    config: BEBConfig

    def __init__(self, config: BEBConfig, n_runs: int, n_states: int, n_actions: int) -> None:
        super().__init__(config, n_runs, n_states, n_actions)
        self.Q = np.full_like(self.Q, self.start_value)
        self.rngs: list[np.random.Generator] | None = None  # one per run (`set_rngs`), for model="posterior-draw"
        self._prior_f: np.ndarray | None = None  # (R*S*A, S) Dirichlet prior n0 * base
        if config.prior_shape == "uniform":
            n0 = run_values(config.prior_count, n_runs, 1) / n_states  # a scalar, or (R, 1) per run
            shape = (n_runs * n_states * n_actions, n_states)
            self._prior_f = (
                np.full(shape, n0)
                if np.ndim(n0) == 0
                else np.broadcast_to(n0, (n_runs, n_states * n_actions * n_states)).reshape(shape).copy()
            )

    @property
    def needs_rngs(self) -> bool:  # type: ignore[override]  # per config; the run loop only reads it
        """Whether the run loop must call `set_rngs` (posterior draws need gamma variates)."""
        return self.config.model == "posterior-draw"

    @property
    def needs_true_model(self) -> bool:  # type: ignore[override]  # per config; the run loop only reads it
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
        self._prior_f = (self._field("prior_count", 3) * P).reshape(R * S * A, S)

    def _start_value(self) -> float:
        return (self._field("r_max") + self._field("beta")) / (1.0 - self._field("gamma"))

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
        return beb_reward(self.r_hat, self.n_sa, self._field("beta"), self._field("prior_count"))


class EpsilonGreedyAgent(PlanningAgent):
    """Model-based epsilon-greedy: greedy in Q of the learned model (untried pairs
    optimistic at R_max), a uniformly random action with probability epsilon."""

    @property
    def n_uniforms(self) -> int:
        """A for the action draw, one for the coin."""
        return self.n_actions + 1

    def planning_reward(self) -> np.ndarray:
        return np.where(self.n_sa > 0, self.r_hat, self._field("r_max"))

    def act(self, s: np.ndarray, u: np.ndarray, t: int) -> np.ndarray:
        A = self.n_actions
        greedy = argmax_random(self.Q[self._runs, s], u[:, :A], self.config.tie_tol)
        random_action = np.argmax(u[:, :A], axis=1)  # uniform over actions
        return np.where(u[:, A] < self._field("epsilon", 0), random_action, greedy)
