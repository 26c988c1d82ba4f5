"""The stochastic grid world of Lopes et al. (2012), as used by the BBN paper.

Layout (paper/sources.md: the Lopes12 figure as reconstructed by its replication Re23):
a 5x5 grid, cells numbered row-major from the top-left corner, five actions
``up, down, left, right, stay``.  Start 0, goal 14 (reward +1), gray penalty cells
6, 7, 8, 12 (reward -1 in the BBN paper), noisy cells 1, 3, 11, 13 (Dirichlet
alpha = 1.0; every other cell alpha = 0.1).

For each pair (s, a) a Dirichlet(alpha, ..., alpha) vector is drawn over the cells
reachable from s in one move (the in-grid neighbours and s itself, 3 to 5 cells);
its largest entry is then swapped onto the intended cell (at a wall: s itself), so
the intended move is always the most likely outcome.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .mdp import GridLayout, TabularMDP, value_iteration

__all__ = [
    "ACTIONS",
    "MOVES",
    "GridConfig",
    "reachable_cells",
    "intended_cell",
    "make_gridworld",
    "follows_path",
    "to_relative",
    "from_relative",
]

#: Action names, in index order.
ACTIONS = ("up", "down", "left", "right", "stay")
#: (d_row, d_col) of each action; also the order of the "relative move" frame.
MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1), (0, 0))


@dataclass(frozen=True)
class GridConfig:
    """Parameters of the generated grid world (defaults: the BBN paper / paper/sources.md)."""

    shape: tuple[int, int] = (5, 5)
    """(rows, cols) of the grid."""
    start: int = 0
    """Start cell I (top-left)."""
    goal: tuple[int, ...] = (14,)
    """Goal cells G (reward `goal_reward` on arrival)."""
    gray: tuple[int, ...] = (6, 7, 8, 12)
    """Penalty cells (reward `penalty` on arrival)."""
    noisy: tuple[int, ...] = (1, 3, 11, 13)
    """Cells whose outgoing transitions use `alpha_noisy`."""
    red: tuple[int, ...] | None = None
    """Cells the change schedules modify; ``None`` means the gray cells (see paper/interpretation.md)."""
    goal_reward: float = 1.0
    """Reward on arriving at a goal cell."""
    penalty: float = -1.0
    """Reward on arriving at a gray cell (-1 in BBN, -0.1 in Lopes12)."""
    alpha_noisy: float = 1.0
    """Dirichlet concentration for noisy cells (1.0: uniform over the simplex)."""
    alpha_low: float = 0.1
    """Dirichlet concentration for all other cells."""
    horizon: int = 30
    """Episode length in steps."""
    require_path: bool = True
    """Resample until the optimal policy (under `gamma`) follows `path`."""
    path: tuple[int, ...] = (0, 5, 10, 15, 16, 17, 18, 19, 14)
    """The optimal path drawn in the Lopes12 figure (down x3, right x4, up)."""
    gamma: float = 0.95
    """Discount used for the `require_path` check."""
    max_draws: int = 100_000
    """Give up after this many draws when `require_path` is on."""

    def __post_init__(self) -> None:
        S = self.shape[0] * self.shape[1]
        for name in ("goal", "gray", "noisy", "path"):
            cells = getattr(self, name)
            if any(not 0 <= c < S for c in cells):
                raise ValueError(f"`{name}` cells must be in [0, {S}); got {cells}")
        if self.red is not None and any(not 0 <= c < S for c in self.red):
            raise ValueError(f"`red` cells must be in [0, {S}); got {self.red}")
        if self.alpha_noisy <= 0 or self.alpha_low <= 0:
            raise ValueError("`alpha_noisy` and `alpha_low` must be positive")
        if not 0.0 < self.gamma < 1.0:
            raise ValueError(f"`gamma` must be in (0, 1); got {self.gamma}")

    @property
    def red_cells(self) -> tuple[int, ...]:
        return self.gray if self.red is None else self.red

    @property
    def layout(self) -> GridLayout:
        return GridLayout(self.shape, self.goal, self.gray, self.noisy, self.red_cells)


def intended_cell(s: int, a: int, shape: tuple[int, int]) -> int:
    """The cell action `a` moves to from `s` (itself when the move leaves the grid)."""
    rows, cols = shape
    r, c = divmod(s, cols)
    dr, dc = MOVES[a]
    if 0 <= r + dr < rows and 0 <= c + dc < cols:
        return (r + dr) * cols + (c + dc)
    return s


def reachable_cells(s: int, shape: tuple[int, int]) -> list[int]:
    """Sorted cells reachable from `s` in one move (in-grid neighbours and `s`)."""
    return sorted({intended_cell(s, a, shape) for a in range(len(MOVES))})


@functools.lru_cache(maxsize=16)
def _moves(shape: tuple[int, int]) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """Per cell s: its reachable cells (sorted) and, per action, the index among them of the
    intended cell."""
    S = shape[0] * shape[1]
    out = []
    for s in range(S):
        cells = reachable_cells(s, shape)
        out.append((np.array(cells), np.array([cells.index(intended_cell(s, a, shape)) for a in range(len(MOVES))])))
    return tuple(out)


def _draw_transitions(cfg: GridConfig, rng: np.random.Generator) -> np.ndarray:
    """Each pair's next-cell distribution: a Dirichlet draw over the reachable cells, its largest
    entry swapped onto the intended cell.  One draw of A rows per cell (the same random stream as A
    draws of one row)."""
    S, A = cfg.shape[0] * cfg.shape[1], len(ACTIONS)
    P = np.zeros((S, A, S))
    noisy = set(cfg.noisy)
    rows = np.arange(A)
    for s, (cells, target) in enumerate(_moves(cfg.shape)):
        alpha = cfg.alpha_noisy if s in noisy else cfg.alpha_low
        p = rng.dirichlet(np.full(len(cells), alpha), size=A)
        top = np.argmax(p, axis=1)
        at_target = p[rows, target]
        p[rows, target] = p[rows, top]  # the intended move is the most likely
        p[rows, top] = at_target
        P[s][:, cells] = p
    return P


def follows_path(Q: np.ndarray, path: tuple[int, ...], shape: tuple[int, int], margin: float = 1e-9) -> bool:
    """True when, in every cell of `path` but the last, the action moving to the next
    cell is the unique optimal action of `Q` (by more than `margin`)."""
    for s, nxt in zip(path[:-1], path[1:]):
        moves = [a for a in range(len(MOVES)) if intended_cell(s, a, shape) == nxt and nxt != s]
        if not moves:
            raise ValueError(f"`path` is not a sequence of moves: {s} -> {nxt}")
        a = moves[0]
        others = np.delete(Q[s], a)
        if not Q[s, a] > others.max() + margin:
            return False
    return True


def make_gridworld(
    seed: int | np.random.SeedSequence | np.random.Generator, cfg: GridConfig = GridConfig()
) -> tuple[TabularMDP, int]:
    """Draw a grid world.

    Returns
    -------
    mdp : the world (``layout`` filled in).
    n_draws : how many worlds were drawn (1 unless `cfg.require_path` rejected some).

    >>> mdp, n = make_gridworld(0)
    >>> mdp.P.shape, mdp.R[14], mdp.R[6], n >= 1
    ((25, 5, 25), np.float64(1.0), np.float64(-1.0), True)
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    S = cfg.shape[0] * cfg.shape[1]
    R = np.zeros(S)
    R[list(cfg.gray)] = cfg.penalty
    R[list(cfg.goal)] = cfg.goal_reward
    for n_draws in range(1, cfg.max_draws + 1):
        P = _draw_transitions(cfg, rng)
        if not cfg.require_path:
            break
        Q, _ = value_iteration(P @ R, P, cfg.gamma, tol=1e-10)
        if follows_path(Q, cfg.path, cfg.shape):
            break
    else:
        raise RuntimeError(f"no world with the required optimal path in {cfg.max_draws} draws (`max_draws`)")
    mdp = TabularMDP(P=P, R=R, start=cfg.start, horizon=cfg.horizon, layout=cfg.layout)
    return mdp, n_draws


# --- the frame of relative moves -------------------------------------------------------------
# A distribution P[s, a, :] over cells reachable from s is, equivalently, a distribution over
# the moves of MOVES (up, down, left, right, stay).  Moving a distribution from one cell to
# another "in the frame of relative moves" keeps the probability of each *move*.


def to_relative(P_s: np.ndarray, s: int, shape: tuple[int, int]) -> np.ndarray:
    """(A, A, S) rows of cell `s` -> (A, n_moves) probabilities of each relative move.

    Raises ValueError when `s` is on the border (some moves leave the grid), where
    the frame is not defined.
    """
    targets = [intended_cell(s, m, shape) for m in range(len(MOVES))]
    if len(set(targets)) != len(MOVES):
        raise ValueError(f"`red` cell {s} is on the border; relative-move swaps need interior cells")
    return P_s[:, targets]


def from_relative(rel: np.ndarray, s: int, shape: tuple[int, int], S: int) -> np.ndarray:
    """Inverse of `to_relative`: (A, n_moves) -> (A, S) rows for cell `s`."""
    out = np.zeros((rel.shape[0], S))
    targets = [intended_cell(s, m, shape) for m in range(len(MOVES))]
    out[:, targets] = rel
    return out
