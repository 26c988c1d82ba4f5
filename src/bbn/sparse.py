"""Successor-slot worlds and agents: BBN's cost under bounded branching.

The paper (section 4) claims that when every pair (s, a) has a bounded number of
successors, BBN's cost is linear in the number of states.  The dense arrays of
`bbn.mdp.TabularMDP` and `bbn.agents` cannot show it: ``P (S, A, S)`` and the counts
``n_sas (R, S, A, S)`` are quadratic in memory (4 GB per run and array at S = 10,000)
and the synchronous Bellman backup is a dense matrix-vector product, quadratic in time.
This module stores the K <= 5 successors of each state instead.

Slot layout (every array, world and agent): state ``s`` has the successor table row
``succ[s] (K,)`` of the cells reachable in one move, and every next-state axis is a
*slot* axis ``k`` indexing that row: ``P[s, a, k]`` is the probability of reaching
``succ[s, k]``.  A row with fewer than K reachable cells is padded by repeating ``s``
itself with probability 0; the padding always comes after the real slot of the same
cell, so the first occurrence of a cell in ``succ[s]`` is its canonical slot.
Agents keep ``n_sak (R, S, A, K)``, ``p_hat (R, S, A, K)`` and ``Q (R, S, A)``: memory
O(R S A K), and one Bellman sweep costs O(R S A K).

Agents for slot worlds (`SLOT_AGENTS`) carry the names of their dense twins, so that in
the one run loop (`bbn.runner.run_experiment` with ``world=`` a `SlotWorld`) an agent
draws exactly the random numbers its dense twin draws on ``world.to_dense()``:

- ``"bbn"`` -> `SparseBBNAgent`: the equations of `bbn.agents.bbn.BBNAgent` (eq. 5 index,
  eq. 7 entropy on slot counts, Q = cr_i + cr_e + gamma sum_k p_hat V[succ]), one
  synchronous backup per step.  Same actions as the dense agent up to float rounding.
- ``"zeta-rmax"`` -> `SparseZetaRMaxAgent`: eq. 4 with zeta of `bbn.equations.zeta_from_counts`
  on slot counts, planning by warm-started value iteration to `vi_tol` (the planner of the
  replication Re23).  One deliberate difference from the dense agent: the leave-one-out
  prior of zeta (`prior` per outcome) is spread over the K slots of the pair, not over all
  S states (the dense agent's prior mass S * prior = 100 pseudo-counts at S = 10,000 would
  swamp the data; over the slots it is K * prior = 0.05 at every size).

Timing helpers for ``notebooks/07_scaling.ipynb``: `time_per_agent_step` (through the
one run loop), `scaling_sweep` (every series of `Series` at every size) and `loglog_slope`
(OLS slope of log time on log S with a Student-t interval).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, ClassVar, Sequence

import numpy as np

from .agents import AgentSpec
from .agents.bbn import INDICES, BBNConfig
from .agents.planning import ZetaRMaxConfig
from .equations import argmax_random, entropy_from_counts, zeta_from_counts, zeta_rmax_reward
from .gridworld import ACTIONS, GridConfig, intended_cell, reachable_cells
from .mdp import ROW_SUM_TOL, GridLayout, TabularMDP

__all__ = [
    "SlotWorld",
    "grid_successors",
    "scaled_layout",
    "make_large_gridworld",
    "SparseBBNAgent",
    "SparseZetaRMaxAgent",
    "SLOT_AGENTS",
    "make_slot_agent",
    "array_bytes",
    "check_slot_run",
    "time_per_agent_step",
    "StepRule",
    "Series",
    "ScalingTimings",
    "scaling_sweep",
    "LogLogFit",
    "loglog_slope",
]

#: Largest world `SlotWorld.to_dense` builds by default (P alone is S * A * S * 8 bytes).
DENSE_MAX_STATES = 2500


# --- the world ---------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SlotWorld:
    """A finite MDP in successor-slot layout, state rewards collected on arrival.

    Parameters
    ----------
    succ : (S, K) int array; ``succ[s, k]`` is the state of slot ``k`` of state ``s``.  A
        repeated state in a row is padding: every occurrence after the first must have
        probability 0 under every action.
    P : (S, A, K) array; ``P[s, a, k]`` = probability of reaching ``succ[s, k]`` from ``s``
        under ``a``; non-negative, finite, rows summing to 1 within `ROW_SUM_TOL`.
    R : (S,) array, reward received on arrival in a state.
    start : initial state of every episode.
    horizon : episode length in steps; after it the agent is put back on `start`.
    layout : optional grid metadata (shape, goal, gray, noisy cells).

    >>> w = make_large_gridworld(10, 10, seed=0)
    >>> w.succ.shape, w.P.shape, w.n_states, w.n_slots
    ((100, 5), (100, 5, 5), 100, 5)
    >>> w.succ[0].tolist()   # corner: itself, right, down, then padding (itself again, p = 0)
    [0, 1, 10, 0, 0]
    >>> w.P[0, :, 3:].max()
    np.float64(0.0)
    """

    succ: np.ndarray
    P: np.ndarray
    R: np.ndarray
    start: int = 0
    horizon: int = 30
    layout: GridLayout | None = field(default=None)

    def __post_init__(self) -> None:
        succ = np.asarray(self.succ)
        if succ.ndim != 2 or succ.shape[1] < 1 or not np.issubdtype(succ.dtype, np.integer):
            raise ValueError(f"`succ` must be an (S, K) integer array; got shape {succ.shape}, dtype {succ.dtype}")
        S, K = succ.shape
        if succ.min() < 0 or succ.max() >= S:
            raise ValueError(f"`succ` entries must be states in [0, {S})")
        P = np.asarray(self.P, dtype=float)
        if P.ndim != 3 or P.shape[0] != S or P.shape[2] != K or P.shape[1] < 1:
            raise ValueError(f"`P` must have shape (S, A, K) = ({S}, A, {K}); got {P.shape}")
        if not np.all(np.isfinite(P)):
            raise ValueError("`P` must be finite (found NaN or inf)")
        if np.any(P < 0):
            raise ValueError("`P` must be non-negative")
        worst = float(np.max(np.abs(P.sum(axis=2) - 1.0)))
        if worst > ROW_SUM_TOL:
            raise ValueError(f"`P` rows must sum to 1 (worst deviation {worst:.3g} > {ROW_SUM_TOL})")
        padding = ~np.broadcast_to(_first_occurrence(succ)[:, None, :], P.shape)
        if np.any(P[padding] != 0):
            raise ValueError("`P` must be 0 on padding slots (a state repeated in a row of `succ`)")
        R = np.asarray(self.R, dtype=float)
        if R.shape != (S,):
            raise ValueError(f"`R` must have shape ({S},) (one reward per state); got {R.shape}")
        if not np.all(np.isfinite(R)):
            raise ValueError("`R` must be finite")
        if not (0 <= int(self.start) < S) or int(self.start) != self.start:
            raise ValueError(f"`start` must be a state index in [0, {S}); got {self.start}")
        if int(self.horizon) != self.horizon or self.horizon < 1:
            raise ValueError(f"`horizon` must be a positive integer; got {self.horizon}")
        if self.layout is not None and self.layout.n_states != S:
            raise ValueError(f"`layout` has {self.layout.n_states} cells but `succ` has {S} states")
        succ = succ.astype(np.intp)
        P = P.copy()
        for a in (succ, P, R):
            a.setflags(write=False)
        object.__setattr__(self, "succ", succ)
        object.__setattr__(self, "P", P)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "start", int(self.start))
        object.__setattr__(self, "horizon", int(self.horizon))

    @property
    def n_states(self) -> int:
        return self.succ.shape[0]

    @property
    def n_actions(self) -> int:
        return self.P.shape[1]

    @property
    def n_slots(self) -> int:
        """K, the width of the successor table (the bound on the branching factor)."""
        return self.succ.shape[1]

    def cumulative(self) -> np.ndarray:
        """(S, A, K) cumulative slot probabilities for the environment step.

        The run loop draws ``slot = #{k : cum[s, a, k] <= u}`` for ``u ~ U[0, 1)``.  Every slot
        from the last one with positive probability on is set to exactly 1.0, so a draw never
        lands on a zero-probability slot, even when rounding leaves the sum just below 1.
        """
        cum = np.cumsum(self.P, axis=-1)
        K = self.n_slots
        last = K - 1 - np.argmax(self.P[..., ::-1] > 0, axis=-1)  # last slot with p > 0
        cum[np.arange(K) >= last[..., None]] = 1.0
        return cum

    def to_dense(self, max_states: int = DENSE_MAX_STATES) -> TabularMDP:
        """The same world as a dense `TabularMDP` (``P[s, a, succ[s, k]] = P_slot[s, a, k]``).

        Raises ValueError above `max_states` states (the dense P is S * A * S * 8 bytes).
        """
        S, A = self.n_states, self.n_actions
        if S > max_states:
            raise ValueError(f"`max_states`: a dense copy of {S} states needs {S * A * S * 8 / 1e9:.1f} GB; "
                             f"raise max_states (now {max_states}) to build it anyway")
        P = np.zeros((S, A, S))
        s_idx, a_idx = np.arange(S)[:, None], np.arange(A)[None, :]
        for k in range(self.n_slots):  # padding slots add an exact 0.0
            P[s_idx, a_idx, self.succ[:, k][:, None]] += self.P[:, :, k]
        return TabularMDP(P=P, R=self.R, start=self.start, horizon=self.horizon, layout=self.layout)

    @classmethod
    def from_dense(cls, mdp: TabularMDP, succ: np.ndarray | None = None) -> "SlotWorld":
        """The slot form of a dense world, with `succ` (default: `grid_successors` of its layout).

        Raises ValueError when `mdp` puts probability on a state outside the successor table.
        """
        if succ is None:
            if mdp.layout is None:
                raise ValueError("`succ` must be given for a world without a grid layout")
            succ = grid_successors(mdp.layout.shape)
        succ = np.asarray(succ, dtype=np.intp)
        S = mdp.n_states
        if succ.shape[0] != S:
            raise ValueError(f"`succ` has {succ.shape[0]} rows but the world has {S} states")
        A = mdp.n_actions
        P = mdp.P[np.arange(S)[:, None, None], np.arange(A)[None, :, None], succ[:, None, :]]  # (S, A, K)
        P = np.where(_first_occurrence(succ)[:, None, :], P, 0.0)  # padding slots hold 0
        outside = np.abs(P.sum(axis=2) - mdp.P.sum(axis=2)).max()
        if outside > ROW_SUM_TOL:
            raise ValueError(f"`succ` misses reachable states (probability {outside:.3g} outside the table)")
        return cls(succ=succ, P=P, R=mdp.R, start=mdp.start, horizon=mdp.horizon, layout=mdp.layout)


def _first_occurrence(succ: np.ndarray) -> np.ndarray:
    """(S, K) bool: True where ``succ[s, k]`` is the first occurrence of that state in its row."""
    K = succ.shape[1]
    same = succ[:, :, None] == succ[:, None, :]  # (S, K, K)
    earlier = np.tril(np.ones((K, K), dtype=bool), k=-1)  # [k, j]: j < k
    return ~(same & earlier).any(axis=2)


def grid_successors(shape: tuple[int, int], n_slots: int = len(ACTIONS)) -> np.ndarray:
    """(S, K) successor table of a grid: the sorted reachable cells (`bbn.gridworld.reachable_cells`),
    padded with the cell itself.

    >>> grid_successors((2, 3))[4].tolist()   # bottom middle: up, left, itself, right; padding
    [1, 3, 4, 5, 4]
    """
    S = shape[0] * shape[1]
    succ = np.empty((S, n_slots), dtype=np.intp)
    for s in range(S):
        cells = reachable_cells(s, shape)
        if len(cells) > n_slots:
            raise ValueError(f"`n_slots` = {n_slots} is below the {len(cells)} cells reachable from {s}")
        succ[s] = cells + [s] * (n_slots - len(cells))
    return succ


def scaled_layout(rows: int, cols: int, base: GridConfig = GridConfig()) -> tuple[GridLayout, int]:
    """The layout of `base` (default: the paper's 5x5 world) stretched to a rows x cols grid.

    A cell ``(r, c)`` is gray (noisy) when its image ``(r * br // rows, c * bc // cols)`` in
    the ``br x bc`` base grid is gray (noisy): the penalty and noise blocks keep their place
    and their share of the grid (4/25 each for the default base, exactly when rows and cols
    are multiples of 5).  The goal and the start are single cells at the same relative
    position, ``round(g * (rows - 1) / (br - 1))`` per axis (the goal stays on the right edge,
    middle row).  At ``rows, cols = base.shape`` this is `base`'s layout.

    Returns
    -------
    layout : goal, gray and noisy cells (``red`` = gray, as `GridConfig`).
    start : the start cell.

    >>> layout, start = scaled_layout(5, 5)
    >>> layout.goal, layout.gray, layout.noisy, start
    ((14,), (6, 7, 8, 12), (1, 3, 11, 13), 0)
    >>> scaled_layout(10, 10)[0].goal
    (59,)
    """
    br, bc = base.shape
    if rows < br or cols < bc:
        raise ValueError(f"`rows`, `cols` must be at least the base shape {base.shape}; got ({rows}, {cols})")
    r, c = np.divmod(np.arange(rows * cols), cols)
    image = (r * br // rows) * bc + (c * bc // cols)

    def point(cell: int) -> int:
        gr, gc = divmod(cell, bc)
        return int(np.floor(gr * (rows - 1) / (br - 1) + 0.5)) * cols + int(np.floor(gc * (cols - 1) / (bc - 1) + 0.5))

    gray = tuple(int(x) for x in np.flatnonzero(np.isin(image, base.gray)))
    noisy = tuple(int(x) for x in np.flatnonzero(np.isin(image, base.noisy)))
    goal = tuple(point(g) for g in base.goal)
    return GridLayout((rows, cols), goal=goal, gray=gray, noisy=noisy, red=gray), point(base.start)


def make_large_gridworld(
    rows: int,
    cols: int,
    seed: int | np.random.SeedSequence | np.random.Generator,
    *,
    base: GridConfig = GridConfig(),
) -> SlotWorld:
    """Draw a rows x cols grid world in slot layout, by the rules of `bbn.gridworld.make_gridworld`.

    Layout: `scaled_layout` of `base` (rewards `base.goal_reward` on the goal,
    `base.penalty` on gray cells).  Transitions: for each (s, a), in the order of
    `bbn.gridworld`, a Dirichlet(alpha) over the reachable cells (``alpha = base.alpha_noisy``
    on noisy cells, `base.alpha_low` elsewhere) whose largest entry is swapped onto the
    intended cell.  No resampling for an optimal path (`base.require_path` is ignored).
    With ``rows, cols = base.shape`` and the same seed, ``to_dense().P`` equals
    ``make_gridworld(seed, replace(base, require_path=False))[0].P`` exactly.
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    layout, start = scaled_layout(rows, cols, base)
    shape = (rows, cols)
    S, A = rows * cols, len(ACTIONS)
    succ = grid_successors(shape)
    noisy = np.zeros(S, dtype=bool)
    noisy[list(layout.noisy)] = True
    P = np.zeros((S, A, succ.shape[1]))
    for s in range(S):
        cells = reachable_cells(s, shape)
        alpha = np.full(len(cells), base.alpha_noisy if noisy[s] else base.alpha_low)
        for a in range(A):
            p = rng.dirichlet(alpha)
            target = cells.index(intended_cell(s, a, shape))
            top = int(np.argmax(p))
            p[[target, top]] = p[[top, target]]  # the intended move is the most likely
            P[s, a, : len(cells)] = p
    R = np.zeros(S)
    R[list(layout.gray)] = base.penalty
    R[list(layout.goal)] = base.goal_reward
    return SlotWorld(succ=succ, P=P, R=R, start=start, horizon=base.horizon, layout=layout)


# --- agents ------------------------------------------------------------------------------------


def _max_actions(Q: np.ndarray) -> np.ndarray:
    """``Q.max(axis=-1)`` for a short action axis (an elementwise maximum per action is
    ~10x faster than numpy's reduction over 5 entries; max is exact, so the values are equal)."""
    out = Q[..., 0].copy()
    for a in range(1, Q.shape[-1]):
        np.maximum(out, Q[..., a], out=out)
    return out


class _SlotModel:
    """Batched empirical model in slot layout (the slot form of `bbn.agents.base.CountModel`).

    ``n_sak (R, S, A, K)`` counts arrivals in each slot, ``n_sa (R, S, A)``, ``r_hat (R, S, A)``
    the mean arrival reward (0 before), ``p_hat (R, S, A, K)`` = ``n_sak / n_sa`` once tried and,
    before, uniform over the pair's real (non-padding) slots.  Rows are addressed by the flat
    pair index ``f = (run * S + s) * A + a``.
    """

    n_uniforms: ClassVar[int | None] = None
    has_internal_reward: ClassVar[bool] = False

    def __init__(self, n_runs: int, succ: np.ndarray, n_actions: int) -> None:
        if np.ndim(succ) != 2:
            raise TypeError("`succ` must be the (S, K) successor table of a bbn.sparse.SlotWorld "
                            "(slot agents run on slot worlds; dense worlds use bbn.agents)")
        succ = np.asarray(succ, dtype=np.intp)
        R, (S, K), A = int(n_runs), succ.shape, int(n_actions)
        self.n_runs, self.n_states, self.n_actions, self.n_slots = R, S, A, K
        self.succ = succ
        first = _first_occurrence(succ)
        self.n_sak = np.zeros((R, S, A, K))
        self.n_sa = np.zeros((R, S, A))
        self.sum_r = np.zeros((R, S, A))
        uniform = first / first.sum(axis=1, keepdims=True)  # (S, K)
        self.p_hat = np.broadcast_to(uniform[None, :, None, :], (R, S, A, K)).copy()
        self.r_hat = np.zeros((R, S, A))
        self.internal_reward = np.zeros(R)
        self._row0 = np.arange(R) * S
        self._runs = np.arange(R)
        self._n_sak_f = self.n_sak.reshape(R * S * A, K)
        self._n_sa_f = self.n_sa.reshape(-1)
        self._sum_r_f = self.sum_r.reshape(-1)
        self._p_hat_f = self.p_hat.reshape(R * S * A, K)
        self._r_hat_f = self.r_hat.reshape(-1)
        self.changed_rows = np.zeros(R, dtype=np.intp)
        # the Bellman expectation sum_k p[r,s,a,k] V[r, succ[s,k]] as one sparse (R*S*A, R*S)
        # matrix-vector product; the column indices are fixed, the data are the model's slots
        idx = np.int32 if R * S < 2**31 else np.int64
        cols = (self._row0[:, None, None, None] + succ[None, :, None, :]).astype(idx)
        self._cols = np.broadcast_to(cols, (R, S, A, K)).reshape(-1).copy()
        self._indptr = np.arange(0, R * S * A * K + 1, K, dtype=idx)
        self._matrices: dict[int, Any] = {}  # data address of a model array -> its sparse matrix

    def slot_of(self, s: np.ndarray, s_next: np.ndarray) -> np.ndarray:
        """The canonical (first) slot of ``s_next`` in ``succ[s]``, per run (R,)."""
        return np.argmax(self.succ[s] == s_next[:, None], axis=1)

    def pair_index(self, s: np.ndarray, a: np.ndarray) -> np.ndarray:
        return (self._row0 + s) * self.n_actions + a

    def observe(self, s: np.ndarray, a: np.ndarray, r: np.ndarray, s_next: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Count one transition per run; returns the flat pair index ``f`` and the slot (R,)."""
        f = self.pair_index(s, a)
        slot = self.slot_of(s, s_next)
        self._n_sak_f[f, slot] += 1.0
        n = self._n_sa_f[f] + 1.0
        self._n_sa_f[f] = n
        self._sum_r_f[f] += r
        self._p_hat_f[f] = self._n_sak_f[f] / n[:, None]
        self._r_hat_f[f] = self._sum_r_f[f] / n
        self.changed_rows = f
        return f, slot

    def learned_model(self) -> tuple[np.ndarray, np.ndarray]:
        """``(p_hat (R, S, A, K), r_hat (R, S, A))`` in slot layout (views)."""
        return self.p_hat, self.r_hat

    def expectation(self, model: np.ndarray, V: np.ndarray) -> np.ndarray:
        """``sum_k model[r, s, a, k] * V[r, succ[s, k]]`` -> (R, S, A), in O(R S A K).

        One sparse (R*S*A, R*S) matrix-vector product whose data are `model`'s slots (shared,
        not copied: `model` must be one of the agent's own (R, S, A, K) arrays, updated in
        place).  Each output entry sums its own K products in slot order, so a run's numbers
        do not depend on the other runs of the batch."""
        key = model.__array_interface__["data"][0]
        M = self._matrices.get(key)
        if M is None:
            import scipy.sparse  # here, not at import: the dense run loop imports this module too

            R, S, A = self.n_runs, self.n_states, self.n_actions
            M = scipy.sparse.csr_array((model.reshape(-1), self._cols, self._indptr), shape=(R * S * A, R * S),
                                       copy=False)
            if not np.shares_memory(M.data, model):  # scipy copied: the cache would go stale
                raise RuntimeError("scipy.sparse copied the model; bbn.sparse needs a shared view")
            self._matrices[key] = M
        return (M @ V.reshape(-1)).reshape(self.n_runs, self.n_states, self.n_actions)

    @property
    def nbytes(self) -> int:
        """Bytes held by the agent's arrays (O(R S A K))."""
        return array_bytes(self)


def array_bytes(obj: Any) -> int:
    """Bytes of the numpy arrays `obj` holds as attributes (owners only, views not counted twice)."""
    return sum(v.nbytes for v in vars(obj).values() if isinstance(v, np.ndarray) and v.base is None)


class SparseBBNAgent(_SlotModel):
    """BBN (eq. 5, 7) in slot layout; the equations of `bbn.agents.bbn.BBNAgent`.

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
            raise TypeError(f"`config` must be a BBNConfig (the slot BBN implements eq. 5 and 7 only); "
                            f"got {type(config).__name__}")
        super().__init__(n_runs, succ, n_actions)
        self.config = config
        R, S, A = self.n_runs, self.n_states, self.n_actions
        self.entropy = np.zeros((R, S, A))  # Entropy_t(s, a) of eq. 7
        self.sum_ri = np.zeros((R, S, A))  # sum of the internal rewards
        self.base = np.full((R, S, A), float(config.q_untried))  # cr_i + cr_e (q_untried if untried)
        self.tried = np.zeros((R, S, A))  # 1.0 once tried: masks the Bellman term
        self.Q = np.full((R, S, A), float(config.q_untried))
        self._index = INDICES[config.index]
        self._entropy_f = self.entropy.reshape(-1)
        self._sum_ri_f = self.sum_ri.reshape(-1)
        self._base_f = self.base.reshape(-1)
        self._tried_f = self.tried.reshape(-1)

    def act(self, s: np.ndarray, u: np.ndarray, t: int) -> np.ndarray:
        i = self._runs
        n_sa = self.n_sa[i, s]
        index = self._index(self.Q[i, s], n_sa.sum(axis=1), n_sa, self.config.C)  # eq. 5
        return argmax_random(index, u)

    def update(self, s: np.ndarray, a: np.ndarray, r: np.ndarray, s_next: np.ndarray, t: int) -> None:
        f, _ = self.observe(s, a, r, s_next)
        h_new = entropy_from_counts(self._n_sak_f[f])  # eq. 7 on the slot counts
        r_i = h_new - self._entropy_f[f]  # r^(i) = Entropy_t - Entropy_{t-1}
        self._entropy_f[f] = h_new
        self.internal_reward = r_i
        self._sum_ri_f[f] += r_i
        cr_i = self._sum_ri_f[f] / self._n_sa_f[f] if self.config.internal == "mean" else self._sum_ri_f[f]
        cr_e = self._r_hat_f[f] if self.config.external == "mean" else self._sum_r_f[f]
        self._base_f[f] = cr_i + cr_e  # eq. 5: cr_i + cr_e
        self._tried_f[f] = 1.0
        self._backup(f, s)

    def _backup(self, f: np.ndarray, s: np.ndarray) -> None:
        g = self.config.gamma
        if self.config.backup == "visited":
            V = _max_actions(self.Q)  # V_t(s') = max_a' Q_{t-1}(s', a')
            pv = np.einsum("rk,rk->r", self._p_hat_f[f], V[self._runs[:, None], self.succ[s]])
            self.Q.reshape(-1)[f] = self._base_f[f] + g * pv
            return
        active = np.ones(self.n_runs, dtype=bool)
        for _ in range(1 if self.config.backup == "sync" else 100_000):
            V = _max_actions(self.Q)  # V_t(s') = max_a' Q_{t-1}(s', a')
            Q_new = self.base + g * self.expectation(self.p_hat, V) * self.tried
            if self.config.backup == "sync":
                self.Q = Q_new
                return
            residual = np.abs(Q_new - self.Q).reshape(self.n_runs, -1).max(axis=1)  # per run
            self.Q = np.where(active[:, None, None], Q_new, self.Q)
            active &= residual >= self.config.converge_tol
            if not active.any():
                return


class SparseZetaRMaxAgent(_SlotModel):
    """zeta-R-Max (eq. 4) in slot layout, planning by warm-started value iteration.

    After every step: zeta of the visited pair (`bbn.equations.zeta_from_counts` on its slot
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
            raise ValueError("`planner`: the slot zeta-R-Max plans by value iteration only; "
                             "use make_config('zeta-rmax', planner='value-iteration')")
        super().__init__(n_runs, succ, n_actions)
        self.config = config
        R, S, A, K = self.n_runs, self.n_states, self.n_actions, self.n_slots
        is_self = self.succ == np.arange(S)[:, None]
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
        return argmax_random(self.Q[self._runs, s], u)

    def update(self, s: np.ndarray, a: np.ndarray, r: np.ndarray, s_next: np.ndarray, t: int) -> None:
        cfg = self.config
        f, slot = self.observe(s, a, r, s_next)
        self._p_plan_f[f] = self._p_hat_f[f]
        n = self._n_sa_f[f]
        self.recent[f, (n.astype(np.intp) - 1) % cfg.k] = slot
        window = self.recent[f]  # (R, k): exactly the last k slots once n >= k
        recent_counts = (window[:, :, None] == self._slots).sum(axis=1)
        z = zeta_from_counts(self._n_sak_f[f], recent_counts, k=cfg.k, alpha=cfg.alpha, prior=cfg.prior,
                             initial=cfg.zeta_initial, floor=cfg.zeta_floor)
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
        Q = self.r_plan + g * self.expectation(self.p_plan, _max_actions(self.Q))
        residual = np.abs(Q - self.Q).reshape(self.n_runs, -1).max(axis=1)
        self.run_sweeps += self.n_runs
        most = 0
        for r in np.flatnonzero(residual >= tol):
            M, q, extra = self._run_matrix(r), Q[r], 0
            while True:
                q_new = self.r_plan[r] + g * (M @ _max_actions(q)).reshape(S, A)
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

    def _run_matrix(self, r: int):
        """The (S*A, S) sparse matrix of run `r`'s planning model (shares `p_plan[r]`)."""
        if self._run_matrices is None:
            import scipy.sparse

            S, A, K = self.n_states, self.n_actions, self.n_slots
            cols = np.broadcast_to(self.succ[:, None, :], (S, A, K)).reshape(-1).astype(np.int32)
            indptr = np.arange(0, S * A * K + 1, K, dtype=np.int32)
            self._run_matrices = []
            for i in range(self.n_runs):
                M = scipy.sparse.csr_array((self.p_plan[i].reshape(-1), cols, indptr), shape=(S * A, S))
                M.data = self.p_plan[i].reshape(-1)  # the constructor copies a small view of a big array
                if not np.shares_memory(M.data, self.p_plan):
                    raise RuntimeError("scipy.sparse copied the model; bbn.sparse needs a shared view")
                self._run_matrices.append(M)
        return self._run_matrices[r]


#: Slot-world implementations, under the names of their dense twins (same configs, same random
#: streams in the run loop).  The defaults are those of `bbn.agents.REGISTRY`, except the
#: planner of zeta-R-Max (value iteration: see `SparseZetaRMaxAgent`).
SLOT_AGENTS: dict[str, AgentSpec] = {
    "bbn": AgentSpec(BBNConfig, SparseBBNAgent, "BBN, eq. 5 and 7, slot layout"),
    "zeta-rmax": AgentSpec(ZetaRMaxConfig, SparseZetaRMaxAgent, "zeta-R-Max, eq. 4, slot layout, value iteration",
                           defaults=(("planner", "value-iteration"),)),
}


def make_slot_agent(name: str, config: Any, n_runs: int, world: SlotWorld):
    """Build the slot implementation of agent `name` for `world` (its slot defaults when `config` is None)."""
    if name not in SLOT_AGENTS:
        raise ValueError(f"`agent` {name!r} has no slot-world implementation (bbn.sparse.SLOT_AGENTS: "
                         f"{', '.join(SLOT_AGENTS)}); run it on a dense world")
    spec = SLOT_AGENTS[name]
    cfg = spec.config() if config is None else config
    return spec.agent_cls(cfg, n_runs, world.succ, world.n_actions)


def check_slot_run(world: SlotWorld, *, n_changes: int, world_per_run: bool, measure: bool) -> None:
    """What `bbn.runner.run_experiment` does not support on a slot world: ValueError naming the option."""
    if measure:
        raise ValueError("`measure`: the transition and policy value errors are computed on dense worlds only; "
                         "pass measure=False for a bbn.sparse.SlotWorld")
    if n_changes:
        raise ValueError("`schedule`: a bbn.sparse.SlotWorld is stationary; use schedules.Stationary()")
    if world_per_run:
        raise ValueError("`world_per_run` cannot be combined with a given slot world")


# --- timing ------------------------------------------------------------------------------------


def time_per_agent_step(
    agent: str,
    world: SlotWorld | TabularMDP,
    n_runs: int,
    n_steps: int,
    repeats: int = 3,
    *,
    config: Any = None,
    seed: int = 0,
    record: dict[str, Any] | None = None,
) -> np.ndarray:
    """Wall time per agent-step (seconds) of `agent` on `world`, one value per repeat.

    An agent-step is one run advancing one step (action, world step, update and planning),
    timed through the one run loop (`bbn.runner.run_experiment`, ``measure=False``).  Each
    repeat times a run of `n_steps` steps and one of 1 step, and divides the difference by
    ``n_runs * (n_steps - 1)``: the set-up (agent arrays, random streams and, on dense worlds,
    the runner's exact V* of the true world) is not counted.  The representation follows
    the world: dense agents on a `TabularMDP`, `SLOT_AGENTS` on a `SlotWorld`.  When `record`
    is a dict, ``record["agent"]`` receives the agent of the last long run (for diagnostics).
    """
    from .runner import run_experiment  # the runner imports this module

    if int(n_steps) != n_steps or n_steps < 2:
        raise ValueError(f"`n_steps` must be an integer >= 2; got {n_steps}")
    if int(repeats) != repeats or repeats < 1:
        raise ValueError(f"`repeats` must be a positive integer; got {repeats}")

    def wall(steps: int) -> float:
        t0 = time.perf_counter()
        res = run_experiment([(agent, config)], n_runs=n_runs, n_steps=steps, seed=seed, world=world,
                             progress=False, measure=False, keep_agents=record is not None)
        elapsed = time.perf_counter() - t0
        if record is not None and steps == n_steps:
            record["agent"] = res.meta["final"][0][0]
        return elapsed

    out = np.empty(repeats)
    for j in range(repeats):
        out[j] = (wall(n_steps) - wall(1)) / (n_runs * (n_steps - 1))
    return out


@dataclass(frozen=True)
class StepRule:
    """Steps per timing: ``clip(work / (n_runs * S**power), min_steps, max_steps)``.

    For an agent whose cost per step does not change over a run (BBN: one sweep per step),
    fewer steps at large S measure the same quantity in less time; an agent whose cost
    depends on how far it has learned (zeta-R-Max: sweeps per step) needs the same number of
    steps at every size (``min_steps == max_steps``).
    """

    min_steps: int
    """Fewest steps of a timing (>= 2)."""
    max_steps: int
    """Most steps of a timing."""
    work: float = float("inf")
    """Budget of ``n_runs * steps * S**power`` per timing (inf: always `max_steps`)."""
    power: float = 1.0
    """Exponent of S in the budget (1 for slot agents, 2 for dense ones)."""

    def __post_init__(self) -> None:
        if not 2 <= self.min_steps <= self.max_steps:
            raise ValueError(f"`min_steps` must be in [2, max_steps]; got {self.min_steps}, {self.max_steps}")

    def steps(self, n_states: int, n_runs: int) -> int:
        if not np.isfinite(self.work):
            return int(self.max_steps)
        return int(np.clip(round(self.work / (n_runs * float(n_states) ** self.power)), self.min_steps, self.max_steps))


@dataclass(frozen=True)
class Series:
    """One line of the scaling figure: an agent in one representation."""

    label: str
    """Display and file key, e.g. ``"bbn (slot)"``."""
    agent: str
    """Agent name (`SLOT_AGENTS` for slot worlds, `bbn.agents.REGISTRY` for dense ones)."""
    dense: bool
    """Run on ``world.to_dense()`` with the dense agent instead of the slot world."""
    max_states: tuple[tuple[int, int], ...]
    """(n_runs, largest S timed) pairs; sizes above are skipped (NaN)."""
    steps: StepRule
    """Steps per timing."""

    def largest(self, n_runs: int) -> int:
        return dict(self.max_states).get(n_runs, 0)


@dataclass
class ScalingTimings:
    """Raw timings of `scaling_sweep` (seconds per agent-step) and what was run.

    ``times (series, runs, sizes, repeats)``, NaN where a size was skipped; ``steps``,
    ``sweeps_per_step`` (value-iteration sweeps per run and step of zeta-R-Max, NaN otherwise),
    ``states_visited`` (states with a tried action, mean over runs) and ``agent_bytes`` (bytes of
    the agent's arrays, `array_bytes`) are ``(series, runs, sizes)`` and describe the last repeat.
    """

    series: list[str]
    runs: np.ndarray
    sides: np.ndarray
    n_states: np.ndarray
    times: np.ndarray
    steps: np.ndarray
    sweeps_per_step: np.ndarray
    states_visited: np.ndarray
    agent_bytes: np.ndarray
    wall_time_s: float

    def arrays(self) -> dict[str, np.ndarray]:
        return {"series": np.array(self.series), "runs": self.runs, "sides": self.sides, "n_states": self.n_states,
                "times": self.times, "steps": self.steps, "sweeps_per_step": self.sweeps_per_step,
                "states_visited": self.states_visited, "agent_bytes": self.agent_bytes}


def scaling_sweep(
    sides: Sequence[int],
    series: Sequence[Series],
    runs: Sequence[int],
    repeats: int,
    *,
    world_seed: int = 0,
    seed: int = 0,
    progress: bool = False,
) -> ScalingTimings:
    """Time every series on square `make_large_gridworld` grids of each side (one world per size,
    drawn from `world_seed`), with `time_per_agent_step` for each entry of `runs`."""
    shape = (len(series), len(runs), len(sides))
    times = np.full(shape + (repeats,), np.nan)
    steps = np.zeros(shape, dtype=int)
    sweeps = np.full(shape, np.nan)
    visited = np.full(shape, np.nan)
    nbytes = np.zeros(shape, dtype=np.int64)
    t0 = time.perf_counter()
    for j, side in enumerate(sides):
        world = make_large_gridworld(side, side, seed=world_seed)
        S = world.n_states
        needs_dense = any(x.dense and S <= x.largest(n) for x in series for n in runs)
        dense = world.to_dense(max_states=S) if needs_dense else None
        for i, x in enumerate(series):
            for r, n_runs in enumerate(runs):
                if S > x.largest(n_runs):
                    continue
                steps[i, r, j] = x.steps.steps(S, n_runs)
                rec: dict[str, Any] = {}
                times[i, r, j] = time_per_agent_step(x.agent, dense if x.dense else world, n_runs, steps[i, r, j],
                                                     repeats, seed=seed, record=rec)
                agent = rec["agent"]
                if hasattr(agent, "run_sweeps"):
                    sweeps[i, r, j] = agent.run_sweeps / (n_runs * steps[i, r, j])
                visited[i, r, j] = (agent.n_sa.sum(axis=2) > 0).sum() / n_runs
                nbytes[i, r, j] = array_bytes(agent)
                if progress:
                    print(f"{x.label:<20} {n_runs:>3} runs  S = {S:>6}: {1e6 * np.median(times[i, r, j]):9.1f} us "
                          f"per agent-step ({steps[i, r, j]} steps)", flush=True)
                del agent, rec
        del world, dense
    return ScalingTimings(list(x.label for x in series), np.asarray(runs), np.asarray(sides),
                          np.asarray(sides) ** 2, times, steps, sweeps, visited, nbytes, time.perf_counter() - t0)


@dataclass(frozen=True)
class LogLogFit:
    """OLS fit ``log t = intercept + slope * log S`` (natural logs) with a t interval on the slope."""

    slope: float
    stderr: float
    low: float
    high: float
    intercept: float
    n_points: int
    confidence: float

    def predict(self, n_states: np.ndarray) -> np.ndarray:
        """Fitted time at `n_states`."""
        return np.exp(self.intercept) * np.asarray(n_states, dtype=float) ** self.slope

    def __str__(self) -> str:
        return (f"slope {self.slope:.2f} [{self.low:.2f}, {self.high:.2f}] "
                f"({100 * self.confidence:.0f}% CI, {self.n_points} points)")


def loglog_slope(n_states: Sequence[float], times: np.ndarray, *, confidence: float = 0.95) -> LogLogFit:
    """Slope of log time against log S, with a Student-t interval (`n - 2` degrees of freedom).

    Parameters
    ----------
    n_states : (n_sizes,) number of states of each size.
    times : (n_sizes, repeats) timings; every finite entry is one point of the regression
        (NaN entries, e.g. sizes not measured, are left out).

    The interval is ``slope +/- t_{(1 + confidence)/2, n-2} * stderr`` with the standard error
    of `scipy.stats.linregress`: it assumes a power law with independent log-normal noise;
    curvature of the true cost (a constant per-step overhead at small S) widens it.

    >>> fit = loglog_slope([10, 100, 1000], np.array([[1e-5, 1.1e-5], [1e-4, 0.9e-4], [1e-3, 1.05e-3]]))
    >>> round(fit.slope, 1), fit.low < 1 < fit.high
    (1.0, True)
    """
    import scipy.stats  # here, not at import: the run loop imports this module and needs no stats

    if not 0 < confidence < 1:
        raise ValueError(f"`confidence` must be in (0, 1); got {confidence}")
    S = np.asarray(n_states, dtype=float)
    times = np.asarray(times, dtype=float)
    if times.ndim == 1:
        times = times[:, None]
    if times.shape[0] != S.shape[0]:
        raise ValueError(f"`times` must have one row per size ({S.shape[0]}); got shape {times.shape}")
    x = np.broadcast_to(np.log(S)[:, None], times.shape)
    ok = np.isfinite(times) & (times > 0)
    if ok.sum() < 3 or np.unique(x[ok]).size < 2:
        raise ValueError("`times`: need at least 3 positive timings over at least 2 sizes")
    res = scipy.stats.linregress(x[ok], np.log(times[ok]))
    n = int(ok.sum())
    half = scipy.stats.t.ppf(0.5 + confidence / 2, n - 2) * res.stderr
    return LogLogFit(float(res.slope), float(res.stderr), float(res.slope - half), float(res.slope + half),
                     float(res.intercept), n, confidence)
