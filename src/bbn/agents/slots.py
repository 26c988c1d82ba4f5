"""Agents for successor-slot worlds (`bbn.world.slots.SlotWorld`): BBN's cost under bounded branching.

Agents keep the one count model of every agent (`bbn.agents.base.CountModel`) in slot layout,
``n_sas (R, S, A, K)``, ``p_hat (R, S, A, K)``, and ``Q (R, S, A)``: memory O(R S A K), and one
Bellman sweep costs O(R S A K).

Agents for slot worlds (`SLOT_AGENTS`) carry the names of their dense twins, so that in
the one run loop (`bbn.engine.runner.run_experiment` with ``world=`` a `SlotWorld`) an agent
draws exactly the random numbers its dense twin draws on ``world.to_dense()``:

- ``"bbn"`` -> `SparseBBNAgent`: the equations of `bbn.agents.bbn.BBNAgent` (eq. 5 index,
  eq. 7 entropy on slot counts, Q = cr_i + cr_e + gamma sum_k p_hat V[succ]), one
  synchronous backup per step.  Same actions as the dense agent up to float rounding.
- ``"zeta-rmax"`` -> `SparseZetaRMaxAgent`: eq. 4 with zeta of `bbn.agents.equations.zeta_from_counts`
  on slot counts, planning by warm-started value iteration to `vi_tol` (the planner of the
  replication Re23).  One deliberate difference from the dense agent: the leave-one-out
  prior of zeta (`prior` per outcome) is spread over the K slots of the pair, not over all
  S states (the dense agent's prior mass S * prior = 100 pseudo-counts at S = 10,000 would
  swamp the data; over the slots it is K * prior = 0.05 at every size).
"""

from __future__ import annotations

from typing import Any, Callable, ClassVar, cast

import numpy as np

from ..world.mdp import TabularMDP
from ..world.slots import SlotWorld
from ..world.ties import max_last
from . import AgentSpec, make_agent
from .base import CountModel, check_run_lengths, per_run_fields, successor_table
from .bbn import BBNArrays, BBNConfig
from .equations import argmax_random, zeta_from_counts, zeta_rmax_reward
from .planning_config import ZetaRMaxConfig

__all__ = [
    "SlotModel",
    "SparseBBNAgent",
    "SparseZetaRMaxAgent",
    "SLOT_AGENTS",
    "make_slot_agent",
    "make_world_agent",
    "array_bytes",
    "check_slot_run",
]


# --- agents ------------------------------------------------------------------------------------


class SlotModel(CountModel):
    """The count model (`bbn.agents.base.CountModel`) in slot layout, built from the world's
    successor table, with the Bellman expectation over the slots.

    ``n_sas (R, S, A, K)``, ``n_sa (R, S, A)``, ``r_hat (R, S, A)``, ``p_hat (R, S, A, K)``
    (uniform over the pair's real slots before it is tried); rows are addressed by the flat
    pair index ``f = (run * S + s) * A + a``.
    """

    def __init__(self, n_runs: int, succ: np.ndarray, n_actions: int) -> None:
        succ = successor_table(succ)
        super().__init__(n_runs, succ.shape[0], n_actions, succ=succ)
        R, S, A, K = self.n_runs, self.n_states, self.n_actions, self.n_slots
        # the Bellman expectation sum_k p[r,s,a,k] V[r, succ[s,k]] as one sparse (R*S*A, R*S)
        # matrix-vector product; the column indices are fixed, the data are the model's slots
        idx = np.int32 if R * S < 2**31 else np.int64
        cols = (self._row0[:, None, None, None] + cast(np.ndarray, self.succ)[None, :, None, :]).astype(idx)
        self._cols = np.broadcast_to(cols, (R, S, A, K)).reshape(-1).copy()
        self._indptr = np.arange(0, R * S * A * K + 1, K, dtype=idx)
        self._matrices: dict[int, Any] = {}  # data address of a model array -> its sparse matrix

    def expectation(self, model: np.ndarray, V: np.ndarray) -> np.ndarray:
        """``sum_k model[r, s, a, k] * V[r, succ[s, k]]`` -> (R, S, A), in O(R S A K).

        The count model's `expectation` as one sparse (R*S*A, R*S) matrix-vector product whose
        data are `model`'s slots (shared, not copied: `model` must be one of the agent's own
        (R, S, A, K) arrays, updated in place).  Each output entry sums its own K products in
        slot order, so a run's numbers do not depend on the other runs of the batch."""
        key = model.__array_interface__["data"][0]
        M = self._matrices.get(key)
        if M is None:
            import scipy.sparse  # here, not at import: the dense run loop imports this module too

            R, S, A = self.n_runs, self.n_states, self.n_actions
            M = scipy.sparse.csr_array(
                (model.reshape(-1), self._cols, self._indptr), shape=(R * S * A, R * S), copy=False
            )
            if not np.shares_memory(M.data, model):  # scipy copied: the cache would go stale
                raise RuntimeError("scipy.sparse copied the model; bbn.world.slots needs a shared view")
            self._matrices[key] = M
        return (M @ V.reshape(-1)).reshape(self.n_runs, self.n_states, self.n_actions)

    @property
    def nbytes(self) -> int:
        """Bytes held by the agent's arrays (O(R S A K))."""
        return array_bytes(self)


def array_bytes(obj: Any) -> int:
    """Bytes of the numpy arrays `obj` holds as attributes (owners only, views not counted twice)."""
    return sum(v.nbytes for v in vars(obj).values() if isinstance(v, np.ndarray) and v.base is None)


class SparseBBNAgent(BBNArrays, SlotModel):
    """BBN (eq. 5, 7) in slot layout: `bbn.agents.bbn.BBNArrays` (the arrays, act, update and
    Bellman backup of `bbn.agents.bbn.BBNAgent`) over the slot count model.

    ``Q(s,a) = cr_i(s,a) + cr_e(s,a) + gamma * sum_k p_hat(s,a,k) V(succ[s,k])`` with
    ``V = max_a' Q_{t-1}``; UCB index of eq. 5; internal reward the change of the entropy
    (eq. 7) of the slot counts (the entropy of a distribution does not depend on how its
    support is indexed).  `config.backup`: 'sync' (one sweep over all pairs per step,
    O(R S A K)), 'converge', 'visited'.

    Built as ``SparseBBNAgent(config, n_runs, succ, n_actions)`` with ``succ`` the world's
    successor table.
    """

    has_internal_reward: ClassVar[bool] = True

    def __init__(self, config: BBNConfig, n_runs: int, succ: np.ndarray, n_actions: int) -> None:
        if type(config) is not BBNConfig:
            raise TypeError(
                f"`config` must be a BBNConfig (the slot BBN implements eq. 5 and 7 only); got {type(config).__name__}"
            )
        super().__init__(n_runs, succ, n_actions)
        self._init_bbn(config, self.n_runs, self.n_states, self.n_actions)


class SparseZetaRMaxAgent(SlotModel):
    """zeta-R-Max (eq. 4) in slot layout, planning by warm-started value iteration.

    After every step: zeta of the visited pair (`bbn.agents.equations.zeta_from_counts` on its slot
    counts and on the slot counts of its last k samples), the planning reward of eq. 4
    (R_max while zeta >= m), then value iteration ``Q <- r_plan + gamma sum_k p_plan V[succ]``
    from the previous Q until the sup-norm change of the run is below `vi_tol` (Re23's
    planner).  An untried pair is a self-loop (value r_plan / (1 - gamma)), as in
    `bbn.agents.planning`.  A sweep is O(R S A K); the number of sweeps per step is not
    bounded by a constant (it depends on how far a change of the model propagates), so the
    cost per step may grow faster than S.  Exact planning (policy iteration) would need a
    sparse linear solve per run and step, superlinear in S, and is not offered
    (``planner='policy-iteration'`` raises ValueError).
    """

    has_internal_reward: ClassVar[bool] = True  # internal_reward records zeta of the visited pair

    def __init__(self, config: ZetaRMaxConfig, n_runs: int, succ: np.ndarray, n_actions: int) -> None:
        if type(config) is not ZetaRMaxConfig:
            raise TypeError(f"`config` must be a ZetaRMaxConfig; got {type(config).__name__}")
        if config.planner != "value-iteration":
            raise ValueError(
                "`planner`: the slot zeta-R-Max plans by value iteration only; "
                "use make_config('zeta-rmax', planner='value-iteration')"
            )
        super().__init__(n_runs, succ, n_actions)
        self.config = config
        R, S, A, K = self.n_runs, self.n_states, self.n_actions, self.n_slots
        is_self = cast(np.ndarray, self.succ) == np.arange(S)[:, None]
        if not is_self.any(axis=1).all():
            raise ValueError("`succ`: every state must be one of its own successors (untried pairs are self-loops)")
        self.zeta = np.full((R, S, A), float(config.zeta_initial))
        self.recent = np.zeros((R * S * A, config.k), dtype=np.int8 if K < 128 else np.intp)  # last k slots
        self.p_plan = np.zeros((R, S, A, K))
        self.p_plan[:, np.arange(S), :, np.argmax(is_self, axis=1)] = 1.0  # self-loop until tried
        self._p_plan_f = self.p_plan.reshape(R * S * A, K)
        self._slots = np.arange(K)
        self.r_plan = self.planning_reward()
        self.Q = self.r_plan / (1.0 - config.gamma)  # optimistic start: the self-loop value
        self.vi_sweeps = 0  # sweeps of the batch (as bbn.agents.planning counts them)
        self.run_sweeps = 0  # sweeps summed over runs (the work done)
        self._run_matrices: list[Any] | None = None

    def planning_reward(self) -> np.ndarray:
        return zeta_rmax_reward(self.r_hat, self.zeta, self.config.m, self.config.r_max)  # eq. 4

    def act(self, s: np.ndarray, u: np.ndarray, t: int) -> np.ndarray:
        return argmax_random(self.Q[self._runs, s], u, self.config.tie_tol)

    def update(self, s: np.ndarray, a: np.ndarray, r: np.ndarray, s_next: np.ndarray, t: int) -> None:
        cfg = self.config
        f = self.observe(s, a, r, s_next)
        slot = self.last_slot
        self._p_plan_f[f] = self._p_hat_f[f]
        n = self._n_sa_f[f]
        self.recent[f, (n.astype(np.intp) - 1) % cfg.k] = slot
        window = self.recent[f]  # (R, k): exactly the last k slots once n >= k
        recent_counts = (window[:, :, None] == self._slots).sum(axis=1)
        z = zeta_from_counts(
            self._n_sas_f[f],
            recent_counts,
            k=cfg.k,
            alpha=cfg.alpha,
            prior=cfg.prior,
            initial=cfg.zeta_initial,
            floor=cfg.zeta_floor,
        )
        self.zeta.reshape(-1)[f] = z
        self.internal_reward = z
        self.r_plan = self.planning_reward()
        self._plan_vi()

    def _plan_vi(self) -> None:
        """Value iteration warm-started from Q; each run stops on its own residual.

        The first sweep updates every run in one batched product; the runs still above
        tolerance then iterate one at a time, so a converged run costs nothing more (the
        batched loop of `bbn.agents.planning` sweeps every run until the slowest converges).
        A row's sum is the same whichever way it is computed: the numbers are identical."""
        g, tol = self.config.gamma, self.config.vi_tol
        S, A = self.n_states, self.n_actions
        Q = self.r_plan + g * self.expectation(self.p_plan, max_last(self.Q))
        residual = np.abs(Q - self.Q).reshape(self.n_runs, -1).max(axis=1)
        self.run_sweeps += self.n_runs
        most = 0
        for r in np.flatnonzero(residual >= tol):
            M, q, extra = self._run_matrix(r), Q[r], 0
            while True:
                q_new = self.r_plan[r] + g * (M @ max_last(q)).reshape(S, A)
                extra += 1
                done = np.abs(q_new - q).max() < tol
                q = q_new
                if done:
                    break
            Q[r] = q
            self.run_sweeps += extra
            most = max(most, extra)
        self.vi_sweeps += 1 + most
        self.Q = Q

    def _run_matrix(self, r: int | np.integer):
        """The (S*A, S) sparse matrix of run `r`'s planning model (shares `p_plan[r]`)."""
        if self._run_matrices is None:
            import scipy.sparse

            S, A, K = self.n_states, self.n_actions, self.n_slots
            cols = np.broadcast_to(cast(np.ndarray, self.succ)[:, None, :], (S, A, K)).reshape(-1).astype(np.int32)
            indptr = np.arange(0, S * A * K + 1, K, dtype=np.int32)
            self._run_matrices = []
            for i in range(self.n_runs):
                M = scipy.sparse.csr_array((self.p_plan[i].reshape(-1), cols, indptr), shape=(S * A, S))
                M.data = self.p_plan[i].reshape(-1)  # the constructor copies a small view of a big array
                if not np.shares_memory(M.data, self.p_plan):
                    raise RuntimeError("scipy.sparse copied the model; bbn.world.slots needs a shared view")
                self._run_matrices.append(M)
        return self._run_matrices[r]


#: Slot-world implementations, under the names of their dense twins (same configs, same random
#: streams in the run loop).  The defaults are those of `bbn.agents.REGISTRY`, except the
#: planner of zeta-R-Max (value iteration: see `SparseZetaRMaxAgent`).
SLOT_AGENTS: dict[str, AgentSpec] = {
    "bbn": AgentSpec(BBNConfig, SparseBBNAgent, "BBN, eq. 5 and 7, slot layout"),
    "zeta-rmax": AgentSpec(
        ZetaRMaxConfig,
        SparseZetaRMaxAgent,
        "zeta-R-Max, eq. 4, slot layout, value iteration",
        defaults=(("planner", "value-iteration"),),
    ),
}


def make_slot_agent(name: str, config: Any, n_runs: int, world: SlotWorld):
    """Build the slot implementation of agent `name` for `world` (its slot defaults when `config` is None)."""
    if name not in SLOT_AGENTS:
        raise ValueError(
            f"`agent` {name!r} has no slot-world implementation (bbn.agents.slots.SLOT_AGENTS: "
            f"{', '.join(SLOT_AGENTS)}); run it on a dense world"
        )
    spec = SLOT_AGENTS[name]
    cfg = spec.config() if config is None else config
    # the slot BBN shares the dense BBN's arrays (per-run values included); the others take scalars
    check_run_lengths(cfg, n_runs, unsupported=() if isinstance(cfg, BBNConfig) else tuple(per_run_fields(cfg)))
    # a registered agent takes its config first, unlike the protocol's constructor
    return cast(Callable[..., Any], spec.agent_cls)(cfg, n_runs, world.succ, world.n_actions)


def make_world_agent(name: str, config: Any, n_runs: int, world: TabularMDP | SlotWorld):
    """Agent `name` for `world` in the world's layout: the slot implementation (`make_slot_agent`)
    on a `SlotWorld`, the registered dense agent (`bbn.agents.make_agent`) on a `TabularMDP`."""
    if isinstance(world, SlotWorld):
        return make_slot_agent(name, config, n_runs, world)
    return make_agent(name, config, n_runs, world.n_states, world.n_actions)


def check_slot_run(world: SlotWorld, *, n_changes: int, world_per_run: bool, measure: bool) -> None:
    """What `bbn.engine.runner.run_experiment` does not support on a slot world: ValueError naming the option."""
    if measure:
        raise ValueError(
            "`measure`: the transition and policy value errors are computed on dense worlds only; "
            "pass measure=False for a bbn.world.slots.SlotWorld"
        )
    if n_changes:
        raise ValueError("`schedule`: a bbn.world.slots.SlotWorld is stationary; use schedules.Stationary()")
    if world_per_run:
        raise ValueError("`world_per_run` cannot be combined with a given slot world")
