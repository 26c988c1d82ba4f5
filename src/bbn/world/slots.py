"""Successor-slot worlds: the grid world under bounded branching, stored without the S x S axis.

The paper (section 4) claims that when every pair (s, a) has a bounded number of
successors, BBN's cost is linear in the number of states.  The dense arrays of
`bbn.world.mdp.TabularMDP` and `bbn.agents` cannot show it: ``P (S, A, S)`` and the counts
``n_sas (R, S, A, S)`` are quadratic in memory (4 GB per run and array at S = 10,000)
and the synchronous Bellman backup is a dense matrix-vector product, quadratic in time.
This module stores the K <= 5 successors of each state instead.

Slot layout (every array, world and agent): state ``s`` has the successor table row
``succ[s] (K,)`` of the cells reachable in one move, and every next-state axis is a
*slot* axis ``k`` indexing that row: ``P[s, a, k]`` is the probability of reaching
``succ[s, k]``.  A row with fewer than K reachable cells is padded by repeating ``s``
itself with probability 0; the padding always comes after the real slot of the same
cell, so the first occurrence of a cell in ``succ[s]`` is its canonical slot.
The agents of this layout are in `bbn.agents.slots`; the timing helpers in `bbn.engine.scaling`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .gridworld import ACTIONS, GridConfig, intended_cell, reachable_cells
from .mdp import ROW_SUM_TOL, ArrayWorld, GridLayout, TabularMDP, check_rows, check_states

__all__ = [
    "SlotWorld",
    "first_occurrence",
    "grid_successors",
    "scaled_layout",
    "make_large_gridworld",
    "DENSE_MAX_STATES",
]


#: Largest world `SlotWorld.to_dense` builds by default (P alone is S * A * S * 8 bytes).
DENSE_MAX_STATES = 2500


# --- the world ---------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SlotWorld(ArrayWorld):
    """A finite MDP in successor-slot layout, state rewards collected on arrival.

    Parameters
    ----------
    succ : (S, K) int array (keyword-only); ``succ[s, k]`` is the state of slot ``k`` of state
        ``s``.  A repeated state in a row is padding: every occurrence after the first must
        have probability 0 under every action.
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

    succ: np.ndarray = field(kw_only=True)  # the fields of ArrayWorld, then the successor table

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
        check_rows(P)
        padding = ~np.broadcast_to(first_occurrence(succ)[:, None, :], P.shape)
        if np.any(P[padding] != 0):
            raise ValueError("`P` must be 0 on padding slots (a state repeated in a row of `succ`)")
        R = np.asarray(self.R, dtype=float)
        check_states(R, self.start, self.horizon, self.layout, S, "succ")
        self._freeze(succ=succ.astype(np.intp), P=P.copy(), R=R)

    @property
    def n_slots(self) -> int:
        """K, the width of the successor table (the bound on the branching factor)."""
        return self.succ.shape[1]

    def cumulative(self, P: np.ndarray | None = None) -> np.ndarray:
        """Cumulative slot probabilities of `P` (..., S, A, K) (default: the world's own) for the
        environment step.

        The run loop draws ``slot = #{k : cum[s, a, k] <= u}`` for ``u ~ U[0, 1)``.  Every slot
        from the last one with positive probability on is set to exactly 1.0, so a draw never
        lands on a zero-probability slot, even when rounding leaves the sum just below 1.
        """
        P = self.P if P is None else P
        cum = np.cumsum(P, axis=-1)
        K = self.n_slots
        last = K - 1 - np.argmax(P[..., ::-1] > 0, axis=-1)  # last slot with p > 0
        cum[np.arange(K) >= last[..., None]] = 1.0
        return cum

    def next_state(self, s: np.ndarray, k: np.ndarray) -> np.ndarray:
        """The state of slot `k` of `s`: ``succ[s, k]``."""
        return self.succ[s, k]

    def to_dense(self, max_states: int = DENSE_MAX_STATES) -> TabularMDP:
        """The same world as a dense `TabularMDP` (``P[s, a, succ[s, k]] = P_slot[s, a, k]``).

        Raises ValueError above `max_states` states (the dense P is S * A * S * 8 bytes).
        """
        S, A = self.n_states, self.n_actions
        if S > max_states:
            raise ValueError(
                f"`max_states`: a dense copy of {S} states needs {S * A * S * 8 / 1e9:.1f} GB; "
                f"raise max_states (now {max_states}) to build it anyway"
            )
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
        P = np.where(first_occurrence(succ)[:, None, :], P, 0.0)  # padding slots hold 0
        outside = np.abs(P.sum(axis=2) - mdp.P.sum(axis=2)).max()
        if outside > ROW_SUM_TOL:
            raise ValueError(f"`succ` misses reachable states (probability {outside:.3g} outside the table)")
        return cls(succ=succ, P=P, R=mdp.R, start=mdp.start, horizon=mdp.horizon, layout=mdp.layout)


def first_occurrence(succ: np.ndarray) -> np.ndarray:
    """(S, K) bool: True where ``succ[s, k]`` is the first occurrence of that state in its row."""
    K = succ.shape[1]
    same = succ[:, :, None] == succ[:, None, :]  # (S, K, K)
    earlier = np.tril(np.ones((K, K), dtype=bool), k=-1)  # [k, j]: j < k
    return ~(same & earlier).any(axis=2)


def grid_successors(shape: tuple[int, int], n_slots: int = len(ACTIONS)) -> np.ndarray:
    """(S, K) successor table of a grid: the sorted reachable cells (`bbn.world.gridworld.reachable_cells`),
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
    """Draw a rows x cols grid world in slot layout, by the rules of `bbn.world.gridworld.make_gridworld`.

    Layout: `scaled_layout` of `base` (rewards `base.goal_reward` on the goal,
    `base.penalty` on gray cells).  Transitions: for each (s, a), in the order of
    `bbn.world.gridworld`, a Dirichlet(alpha) over the reachable cells (``alpha = base.alpha_noisy``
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
