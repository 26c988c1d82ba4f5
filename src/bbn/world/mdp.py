"""Tabular MDPs as arrays, exact planning and evaluation.

A world is ``P[s, a, s']`` (shape ``(S, A, S)``), a reward ``R[s']`` collected on
*arrival* in ``s'`` (the convention of the Lopes et al. replication; the expected
reward of a pair is therefore ``r_sa = P @ R``), a start state and an episode
horizon.  Everything here is a pure function of arrays; planners accept any
number of leading batch axes (for example a run axis).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np

from ..io import atomic_write_npz
from . import kernels
from .planners import PolicyIteration
from .ties import TIE_TOL, argmax_first, max_last

__all__ = [
    "ROW_SUM_TOL",
    "GridLayout",
    "ArrayWorld",
    "TabularMDP",
    "check_rows",
    "check_states",
    "expected_reward",
    "value_iteration",
    "policy_evaluation",
    "policy_iteration",
    "greedy_policy",
    "save_world",
    "save_worlds",
    "load_world",
]

#: Tolerance on ``|sum_s' P[s, a, s'] - 1|`` accepted at construction.
ROW_SUM_TOL = 1e-8


@dataclass(frozen=True)
class GridLayout:
    """Plotting and schedule metadata of a grid world (row-major cells).

    Attributes
    ----------
    shape : (rows, cols) of the grid.
    goal, gray, noisy, red : cell indices (``red`` are the cells a change schedule
        may modify; the BBN paper marks them with red dots in its lost Fig. 1a).
    """

    shape: tuple[int, int]
    goal: tuple[int, ...] = ()
    gray: tuple[int, ...] = ()
    noisy: tuple[int, ...] = ()
    red: tuple[int, ...] = ()

    @property
    def n_states(self) -> int:
        return self.shape[0] * self.shape[1]


@dataclass(frozen=True, eq=False)
class ArrayWorld:
    """What a world holds in either layout (dense `TabularMDP`, slot `bbn.world.slots.SlotWorld`):
    read-only arrays ``P (S, A, K)`` (K = S dense) and ``R (S,)``, integer `start` and `horizon`,
    an optional grid `layout`.  A subclass validates them in ``__post_init__`` and stores them
    with `_freeze`; it offers the run loop ``cumulative(P)`` (the sampler's cumulative sums) and
    ``next_state(s, k)`` (the state of next-state index ``k``)."""

    P: np.ndarray
    R: np.ndarray
    start: int = 0
    horizon: int = 30
    layout: GridLayout | None = field(default=None)

    def _freeze(self, **arrays: np.ndarray) -> None:
        """Store the validated `arrays` read-only, and `start`, `horizon` as ints (frozen dataclass)."""
        for name, value in arrays.items():
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "start", int(self.start))
        object.__setattr__(self, "horizon", int(self.horizon))

    @property
    def n_states(self) -> int:
        return self.P.shape[0]

    @property
    def n_actions(self) -> int:
        return self.P.shape[1]


@dataclass(frozen=True, eq=False)
class TabularMDP(ArrayWorld):
    """A finite MDP with state rewards collected on arrival.

    Parameters
    ----------
    P : (S, A, S) array, ``P[s, a, s']`` = probability of reaching ``s'`` from ``s``
        under ``a``; non-negative, finite, rows summing to 1 within `ROW_SUM_TOL`.
    R : (S,) array, reward received on arrival in a state.
    start : initial state of every episode.
    horizon : episode length in steps; after it the agent is put back on `start`.
    layout : optional grid metadata for plots and change schedules.
    """

    def __post_init__(self) -> None:
        for name in ("P", "R"):
            kind = np.asarray(getattr(self, name)).dtype.kind
            if kind not in "biuf":  # complex (its imaginary part would be dropped), strings, objects
                raise ValueError(f"`{name}` must be a real array; got dtype {np.asarray(getattr(self, name)).dtype}")
        for name in ("start", "horizon"):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
                raise ValueError(f"`{name}` must be an integer; got {v!r}")
        P = np.asarray(self.P, dtype=float)
        R = np.asarray(self.R, dtype=float)
        if P.ndim != 3 or P.shape[0] != P.shape[2] or P.shape[1] < 1:
            raise ValueError(f"`P` must have shape (S, A, S); got {P.shape}")
        check_rows(P)
        S = P.shape[0]
        check_states(R, self.start, self.horizon, self.layout, S, "P")
        self._freeze(P=P.copy(), R=R)  # rows kept exactly as given (the sampler never reads past the last cell)

    def cumulative(self, P: np.ndarray | None = None) -> np.ndarray:
        """Cumulative next-state probabilities of `P` (..., S, A, S) (default: the world's own)
        for the environment step: the run loop draws ``s' = #{j : cum[s, a, j] <= u}`` for
        ``u ~ U[0, 1)``; the last cell is set to exactly 1.0, so no draw falls past it."""
        cum = np.cumsum(self.P if P is None else P, axis=-1)
        cum[..., -1] = 1.0
        return cum

    def next_state(self, s: np.ndarray, k: np.ndarray) -> np.ndarray:
        """The state of next-state index `k` from `s`: `k` itself (dense layout)."""
        return k

    @property
    def r_sa(self) -> np.ndarray:
        """(S, A) expected reward of each pair, ``sum_s' P[s, a, s'] R[s']``."""
        return expected_reward(self.P, self.R)


def check_rows(P: np.ndarray) -> None:
    """`P` (..., n) holds distributions over its last axis: finite, non-negative, rows summing
    to 1 within `ROW_SUM_TOL` (ValueError naming `P`)."""
    if not np.all(np.isfinite(P)):
        raise ValueError("`P` must be finite (found NaN or inf)")
    if np.any(P < 0):
        raise ValueError("`P` must be non-negative")
    worst = float(np.max(np.abs(P.sum(axis=-1) - 1.0)))
    if worst > ROW_SUM_TOL:
        raise ValueError(f"`P` rows must sum to 1 (worst deviation {worst:.3g} > {ROW_SUM_TOL})")


def check_states(R: np.ndarray, start: int, horizon: int, layout: "GridLayout | None", S: int, by: str) -> None:
    """One reward per state, a start state, a positive horizon and a layout of S cells
    (ValueError naming the field; `by` names the array that fixed S)."""
    if R.shape != (S,):
        raise ValueError(f"`R` must have shape ({S},) (one reward per state); got {R.shape}")
    if not np.all(np.isfinite(R)):
        raise ValueError("`R` must be finite")
    if not (0 <= int(start) < S) or int(start) != start:
        raise ValueError(f"`start` must be a state index in [0, {S}); got {start}")
    if int(horizon) != horizon or horizon < 1:
        raise ValueError(f"`horizon` must be a positive integer; got {horizon}")
    if layout is not None and layout.n_states != S:
        raise ValueError(f"`layout` has {layout.n_states} cells but `{by}` has {S} states")


def expected_reward(P: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Expected arrival reward ``r[..., s, a] = sum_s' P[..., s, a, s'] R[..., s']``.

    >>> P = np.array([[[0.5, 0.5]], [[0.0, 1.0]]]); R = np.array([0.0, 1.0])
    >>> expected_reward(P, R)
    array([[0.5],
           [1. ]])
    """
    R = np.asarray(R, dtype=float)
    return np.einsum("...sat,...t->...sa", P, R)


def value_iteration(
    r_sa: np.ndarray,
    P: np.ndarray,
    gamma: float,
    *,
    tol: float = 1e-10,
    max_iter: int = 100_000,
    Q0: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Optimal action values by value iteration, batched over leading axes.

    Iterates ``Q <- r_sa + gamma * P @ max_a Q`` until the sup-norm change of every
    batch element is below `tol`.  Each batch element stops on its own residual,
    so its result does not depend on what it is batched with.  It runs in the planners'
    compiled kernel (`bbn.world.compiled.value_iteration`): the one implementation of value
    iteration (`max_iter` is kept for callers; with gamma < 1 the iteration always converges).

    Parameters
    ----------
    r_sa : (..., S, A) rewards.
    P : (..., S, A, S) transition probabilities.
    gamma : discount in [0, 1).
    tol : sup-norm change at which an element is converged.
    Q0 : optional warm start of shape (..., S, A).

    Returns
    -------
    Q : (..., S, A) and V : (..., S) with ``V = Q.max(-1)``.
    """
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"`gamma` must be in [0, 1); got {gamma}")
    r_sa = np.asarray(r_sa, dtype=float)
    batch = r_sa.shape[:-2]
    S, A = r_sa.shape[-2:]
    n = int(np.prod(batch))
    Pf = np.require(np.broadcast_to(P, batch + (S, A, S)), np.float64, ("C", "W")).reshape(n, S * A, S)
    Q = (
        np.zeros((n, S, A))
        if Q0 is None
        else np.array(np.broadcast_to(Q0, batch + (S, A)), dtype=float).reshape(n, S, A)
    )
    noise, pos = kernels.ulp_noise()
    kernels.compiled().value_iteration(
        Pf,
        np.require(r_sa, np.float64, ("C", "W")).reshape(n, S, A),
        Q,
        np.full(n, float(gamma)),
        np.full(n, float(tol)),
        noise,
        pos,
        np.empty((S, A)),
    )  # the planners' kernel: each element stops on its own residual
    Q_out: np.ndarray = Q.reshape(batch + (S, A))
    return Q_out, max_last(Q_out)


def policy_evaluation(r_sa: np.ndarray, P: np.ndarray, policy: np.ndarray, gamma: float) -> np.ndarray:
    """Exact value of a deterministic policy: solve ``(I - gamma P_pi) V = r_pi``.

    Parameters
    ----------
    r_sa : (..., S, A); P : (..., S, A, S); policy : (..., S) integer actions.

    Returns
    -------
    V : (..., S).
    """
    r_sa, P, policy = np.asarray(r_sa, dtype=float), np.asarray(P, dtype=float), np.asarray(policy)
    batch = np.broadcast_shapes(r_sa.shape[:-2], P.shape[:-3], policy.shape[:-1])
    S, A = r_sa.shape[-2:]
    n = int(np.prod(batch))
    V = np.empty((n, S))
    noise, pos = kernels.ulp_noise()
    status = kernels.compiled().policy_evaluation(
        np.require(np.broadcast_to(P, batch + (S, A, S)), np.float64, ("C", "W")).reshape(n, S * A, S),
        np.require(np.broadcast_to(r_sa, batch + (S, A)), np.float64, ("C", "W")).reshape(n, S, A),
        np.array(np.broadcast_to(policy, batch + (S,)), dtype=np.int64).reshape(n, S),
        np.full(n, float(gamma)),
        V,
        noise,
        pos,
    )  # the planners' kernel: LU with partial pivoting, one system after the other
    if status:
        raise np.linalg.LinAlgError("Singular matrix")
    return V.reshape(batch + (S,))


def policy_iteration(
    r_sa: np.ndarray,
    P: np.ndarray,
    gamma: float,
    *,
    policy0: np.ndarray | None = None,
    max_iter: int = 1000,
    tie_tol: float = TIE_TOL,
) -> tuple[np.ndarray, np.ndarray]:
    """Optimal deterministic policy and its exact value by Howard's policy iteration.

    Each improvement keeps the current action unless another is better by more than
    ``max(tie_tol, 1e-12) * (1 + |Q|)`` (no cycling between tied actions), and then takes the
    lowest action index tied with the best (`bbn.world.ties.argmax_first`), so that rounding in
    the last bits chooses nothing.  Only the batch
    elements whose policy may still improve are evaluated again (an element's numbers
    never depend on its batch), so a large batch pays for its slowest element only on
    that element.  Warm-started from `policy0`, it usually stops after one or two
    evaluations.  It runs in the planners' compiled kernel (`bbn.world.planners.PolicyIteration`):
    the one implementation of policy iteration.

    Returns
    -------
    policy : (..., S) and V : (..., S).
    """
    S, A = r_sa.shape[-2:]
    batch = np.broadcast_shapes(r_sa.shape[:-2], P.shape[:-3])
    n = int(np.prod(batch))
    r_f = np.require(np.broadcast_to(r_sa, batch + (S, A)), np.float64, ("C", "W")).reshape(n, S, A)
    P_f = np.require(np.broadcast_to(P, batch + (S, A, S)), np.float64, ("C", "W")).reshape(n * S * A, S)
    pi0 = (
        np.zeros((n, S), dtype=np.intp)
        if policy0 is None
        else np.array(np.broadcast_to(policy0, batch + (S,)), dtype=np.intp).reshape(n, S)
    )
    planner = PolicyIteration(n, S, A)  # the planners' kernel, with a fresh cache
    planner.max_iter = max_iter
    pi, _ = planner.plan(P_f, r_f, pi0, gamma, tie_tol)
    return pi.reshape(batch + (S,)), planner.values.reshape(batch + (S,))


def greedy_policy(Q: np.ndarray, tie_tol: float = TIE_TOL) -> np.ndarray:
    """Deterministic greedy policy, lowest action index among the tied ones (for evaluation only)."""
    return argmax_first(Q, tie_tol)


def _layout_arrays(mdp: TabularMDP) -> dict[str, np.ndarray]:
    if mdp.layout is None:
        return {}
    L = mdp.layout
    return {
        "grid_shape": np.array(L.shape),
        "goal": np.array(L.goal, dtype=int),
        "gray": np.array(L.gray, dtype=int),
        "noisy": np.array(L.noisy, dtype=int),
        "red": np.array(L.red, dtype=int),
    }


def world_arrays(mdp: TabularMDP, **extra: np.ndarray) -> dict[str, Any]:  # arrays and NumPy scalars
    """The arrays of a world file (``P``, ``R``, ``start``, ``horizon``, the layout, `extra`)."""
    return {
        "P": mdp.P,
        "R": mdp.R,
        "start": np.int64(mdp.start),
        "horizon": np.int64(mdp.horizon),
        **_layout_arrays(mdp),
        **extra,
    }


def worlds_arrays(mdps: list[TabularMDP], runs: np.ndarray) -> dict[str, Any]:  # arrays and NumPy scalars
    """The arrays of a file of several runs' worlds: ``P`` (n, S, A, S), ``R`` (n, S), ``runs`` (n,)
    and the shared ``start``, ``horizon`` and layout (read one back with ``load_world(path, run=i)``)."""
    first = mdps[0]
    return {
        "P": np.stack([m.P for m in mdps]),
        "R": np.stack([m.R for m in mdps]),
        "runs": np.asarray(runs, dtype=np.int64),
        "start": np.int64(first.start),
        "horizon": np.int64(first.horizon),
        **_layout_arrays(first),
    }


def save_world(mdp: TabularMDP, path: str | Path, **extra: np.ndarray) -> None:
    """Write `mdp` as ``.npz`` (`world_arrays`) atomically."""
    atomic_write_npz(Path(path), **world_arrays(mdp, **extra))


def save_worlds(mdps: list[TabularMDP], runs: np.ndarray, path: str | Path) -> None:
    """Write the worlds of several runs as one ``.npz`` (`worlds_arrays`) atomically."""
    atomic_write_npz(Path(path), **worlds_arrays(mdps, runs))


def load_world(path: str | Path, run: int | None = None) -> TabularMDP:
    """Read a world written by `save_world` (or by hand: ``P`` required, ``R`` (S,) state rewards,
    optional ``start`` (default 0), ``horizon`` (default 30) and the layout arrays
    ``grid_shape``, ``goal``, ``gray``, ``noisy``, ``red`` written by `save_world`).

    A file of `save_worlds` (one world per run, ``P`` of shape (n, S, A, S)) needs `run`: the
    world of that run index is returned.

    Raises ``ValueError`` naming the file and the problem for anything malformed.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"`--world` file not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {k: f[k] for k in f.files}
    except Exception as exc:  # zipfile.BadZipFile, OSError, ValueError ...
        raise ValueError(f"`--world` {path} is not a readable .npz file ({type(exc).__name__})") from None
    if "P" not in arrays:
        raise ValueError(f"`--world` {path} lacks the array `P`")
    P = arrays["P"]
    if P.ndim == 4 and "runs" in arrays:  # one world per run (save_worlds)
        runs = [int(r) for r in arrays["runs"]]
        if run is None or run not in runs:
            raise ValueError(
                f"`--world` {path} holds one world per run (runs {runs[0]}..{runs[-1]}); pick one with "
                f"bbn.world.mdp.load_world(path, run=i) or write it with `python -m bbn world --seed N --run i`"
            )
        i = runs.index(run)
        P, arrays["R"] = P[i], arrays["R"][i]
    elif run is not None:
        raise ValueError(f"`run`: {path} holds a single world (no per-run worlds)")
    if P.ndim != 3 or P.shape[0] != P.shape[2]:
        raise ValueError(f"`--world` {path}: `P` must have shape (S, A, S); got {P.shape}")
    R = arrays.get("R", np.zeros(P.shape[0]))
    scalars = {}
    for name, default in (("start", 0), ("horizon", 30)):
        v = np.asarray(arrays.get(name, default))
        if v.ndim != 0 or v.dtype.kind not in "iu":  # 1.5 would be truncated, an array is not a state
            raise ValueError(
                f"`--world` {path}: `{name}` must be an integer scalar; got "
                f"{v.tolist() if v.size <= 4 else f'an array of shape {v.shape}'} ({v.dtype})"
            )
        scalars[name] = int(v)
    start, horizon = scalars["start"], scalars["horizon"]
    layout = None
    if "grid_shape" in arrays:
        for k in ("grid_shape", "goal", "gray", "noisy", "red"):
            v = np.asarray(arrays.get(k, np.zeros(0, dtype=int)))
            if v.ndim != 1 or (v.size and v.dtype.kind not in "iu"):
                raise ValueError(f"`--world` {path}: `{k}` must be a 1-d array of integers; got {v.dtype} {v.shape}")
        cells = {k: tuple(int(c) for c in arrays.get(k, ())) for k in ("goal", "gray", "noisy", "red")}
        layout = GridLayout(cast(tuple[int, int], tuple(int(x) for x in arrays["grid_shape"])), **cells)
    try:
        return TabularMDP(P=P, R=R, start=start, horizon=horizon, layout=layout)
    except ValueError as exc:
        raise ValueError(f"`--world` {path}: {exc}") from None
